"""Scenarios: one TOML file says which runway, aircraft and start a run uses.

Axes (ISO 8855, as ``plant.params``): +x runs along the runway in the direction of travel, +y
points to the left of the centre line when looking along +x, and +z is up. A heading is
positive counter-clockwise seen from above, so a positive heading points the nose toward +y.
``surface.mu_left`` is the adhesion of the half with y > 0, a positive ``initial.lateral_offset_m``
puts the CG left of the centre line and a positive ``wind.crosswind_mps`` blows toward +y.

A file lists only what differs from the defaults; only ``surface.mu_left`` and
``surface.mu_right`` are required. Every rejection is a ``ConfigError`` whose one-line message
names the file and the dotted key, e.g.
``scenarios/x.toml: surface.mu_left: expected a number in [0.02, 1.2], got 'wet'``.

Builtin scenarios live in ``hil/scenarios/`` and load by their stem: ``load_scenario("paper-0.9-0.3")``.
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path, PurePath
from typing import Any, NoReturn

from hil.errors import ConfigError
from plant.params import AircraftParams, PlantConfig, Runway, SurfacePatch, overridable_fields, with_overrides
from plant.presets import PRESETS


@dataclass(frozen=True)
class Scenario:
    """A validated scenario; everything the plant needs sits in ``plant``."""

    name: str
    source: str  # the file path as given, or "builtin:<stem>"
    plant: PlantConfig
    target_decel_mps2: float  # what the braking controller is asked to hold
    control_period_s: float  # a whole multiple of plant.physics_dt_s
    max_time_s: float  # the run stops here if the aircraft has neither stopped nor left the runway


_BUILTIN_PREFIX = "builtin:"

# Keys of each table, in the order the error messages list them. [aircraft] is open-ended (any
# overridable field of the preset) and is checked on its own.
_TABLE_KEYS: dict[str, tuple[str, ...]] = {
    "runway": ("width_m", "length_m"),
    "surface": ("mu_left", "mu_right", "patch"),
    "initial": ("speed_mps", "lateral_offset_m", "heading_deg"),
    "braking": ("target_decel_mps2",),
    "wind": ("crosswind_mps",),
    "model": ("weathercock",),
    "sim": ("physics_dt_s", "control_period_s", "max_time_s"),
}
_TOP_KEYS = ("name", "runway", "surface", "initial", "braking", "wind", "aircraft", "model", "sim")
_PATCH_KEYS = ("x_start_m", "x_end_m", "mu_left", "mu_right")
_MU_RANGE = "[0.02, 1.2]"
_DEFAULT_PRESET = "a320"


class _Said(str):
    """Text for the "got" part of a message that is a description, so it must not be quoted."""

    def __repr__(self) -> str:
        return str(self)


_MISSING = _Said("nothing (the key is required)")


def builtin_names() -> list[str]:
    """Stems of the scenarios shipped in ``hil/scenarios/``, sorted."""
    folder = resources.files("hil") / "scenarios"
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_scenario(name_or_path: str) -> Scenario:
    """Load a builtin scenario by name, or a TOML file by path.

    Raises ConfigError for a file that cannot be read, is not TOML or does not validate.
    """
    names = builtin_names()
    if name_or_path in names:
        source = _BUILTIN_PREFIX + name_or_path
        text = (resources.files("hil") / "scenarios" / f"{name_or_path}.toml").read_text(encoding="utf-8")
    else:
        source = name_or_path
        try:
            text = Path(name_or_path).read_bytes().decode("utf-8")
        except OSError as e:
            expected = f"a path to a .toml file or a builtin scenario ({', '.join(names)})"
            reason = (e.strerror or type(e).__name__).lower()
            raise ConfigError(source, "file", expected, _Said(f"no readable file ({reason})")) from None
        except UnicodeDecodeError as e:
            raise ConfigError(source, "file", "UTF-8 text", _Said(f"byte {e.start} not UTF-8")) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise _syntax_error(source, text, e) from None
    return parse_scenario(data, source)


def _syntax_error(source: str, text: str, e: tomllib.TOMLDecodeError) -> ConfigError:
    # tomllib puts the position at the end of its message; moving it into the key slot and the
    # offending line into "got" keeps the message on one line and shows what to fix.
    msg = str(e)
    where = re.search(r"\(at line (\d+), column (\d+)\)$", msg)
    if where is None:  # "(at end of document)"
        reason = msg.rsplit(" (at ", 1)[0]
        return ConfigError(source, "end of file", f"valid TOML ({reason})", _Said("the end of the file"))
    line, column = int(where.group(1)), int(where.group(2))
    reason = msg[: where.start()].strip()
    lines = text.splitlines()
    got = lines[line - 1].strip() if line <= len(lines) else _Said("the end of the file")
    return ConfigError(source, f"line {line}", f"valid TOML ({reason}, column {column})", got)


def parse_scenario(data: dict, source: str) -> Scenario:
    """Validate a parsed TOML document; ``source`` only names it in error messages."""
    r = _Reader(source)
    top = r.table(data, "", _TOP_KEYS)
    tables = {name: r.table(top.get(name, {}), name, keys) for name, keys in _TABLE_KEYS.items()}

    name = top.get("name", _default_name(source))
    if not isinstance(name, str) or not name.strip():
        r.fail("name", "a non-empty string", name)

    rw, surf, init, sim = tables["runway"], tables["surface"], tables["initial"], tables["sim"]
    # 60 m: the widest runways in use; and the DBC's LateralPosition (+-32.767 m) must cover a
    # gear at the edge with room to see it leave
    width = r.number(rw, "runway.width_m", "(5, 60]", 24.0)
    length = r.number(rw, "runway.length_m", "(100, 10000]", 3000.0)
    runway = Runway(
        width_m=width,
        length_m=length,
        mu_left=r.number(surf, "surface.mu_left", _MU_RANGE),
        mu_right=r.number(surf, "surface.mu_right", _MU_RANGE),
        patches=_patches(r, surf.get("patch", [])),
    )

    speed = r.number(init, "initial.speed_mps", "(1, 120]", 72.0)
    lateral = r.number(init, "initial.lateral_offset_m", None, 0.0)
    if not abs(lateral) < width / 2:
        r.fail("initial.lateral_offset_m", f"a number with |value| < {width / 2:g} (half of runway.width_m)", lateral)
    heading_deg = r.number(init, "initial.heading_deg", "[-30, 30]", 0.0)

    decel = r.number(tables["braking"], "braking.target_decel_mps2", "(0, 6]", 2.0)

    crosswind = r.number(tables["wind"], "wind.crosswind_mps", "[-30, 30]", 0.0)
    weathercock = tables["model"].get("weathercock", False)
    if not isinstance(weathercock, bool):
        r.fail("model.weathercock", "true or false", weathercock)
    if crosswind != 0.0 and not weathercock:
        # Eq. (14) has no sideslip term, so without the fin model a crosswind would silently do nothing.
        r.fail(
            "wind.crosswind_mps",
            "0 (eq. (14) has no sideslip force, so crosswind needs model.weathercock = true)",
            crosswind,
        )

    dt = r.number(sim, "sim.physics_dt_s", "(0, 0.01]", 0.001)
    period = r.number(sim, "sim.control_period_s", "(0, 0.1]", 0.01)
    steps = round(period / dt)
    if steps < 1 or abs(period - steps * dt) > 1e-9 * period:
        r.fail("sim.control_period_s", f"a whole multiple of sim.physics_dt_s = {dt:g}, at most 0.1", period)
    max_time = r.number(sim, "sim.max_time_s", "(0, 600]", 80.0)

    plant = PlantConfig(
        aircraft=_aircraft(r, top.get("aircraft", {})),
        runway=runway,
        initial_speed_mps=speed,
        initial_lateral_m=lateral,
        initial_heading_rad=math.radians(heading_deg),
        crosswind_mps=crosswind,
        weathercock=weathercock,
        physics_dt_s=dt,
    )
    return Scenario(
        name=name,
        source=source,
        plant=plant,
        target_decel_mps2=decel,
        control_period_s=period,
        max_time_s=max_time,
    )


def _default_name(source: str) -> str:
    if source.startswith(_BUILTIN_PREFIX):
        return source[len(_BUILTIN_PREFIX) :]
    return PurePath(source).stem


def _patches(r: _Reader, raw: Any) -> tuple[SurfacePatch, ...]:
    if not isinstance(raw, list) or not all(isinstance(p, dict) for p in raw):
        r.fail("surface.patch", "an array of tables, written [[surface.patch]]", raw)
    patches = []
    for i, p in enumerate(raw):
        key = f"surface.patch[{i}]"
        r.table(p, key, _PATCH_KEYS, header="[[surface.patch]]")
        start = r.number(p, f"{key}.x_start_m", "[0, inf)")
        end = r.number(p, f"{key}.x_end_m", None)
        if not end > start:
            r.fail(f"{key}.x_end_m", f"a number greater than x_start_m = {start:g}", end)
        mu_left = r.number(p, f"{key}.mu_left", _MU_RANGE)
        mu_right = r.number(p, f"{key}.mu_right", _MU_RANGE)
        patches.append(SurfacePatch(start, end, mu_left, mu_right))

    # Runway.mu_at takes the first patch that contains x; with overlaps the file order would
    # silently decide which adhesion wins. Touching ends are fine: the stretches are half-open.
    by_start = sorted(range(len(patches)), key=lambda i: patches[i].x_start_m)
    for a, b in zip(by_start, by_start[1:]):
        pa, pb = patches[a], patches[b]
        if pb.x_start_m < pa.x_end_m:
            later, earlier = max(a, b), min(a, b)
            pl, pe = patches[later], patches[earlier]
            r.fail(
                f"surface.patch[{later}]",
                f"no overlap with surface.patch[{earlier}] (x {pe.x_start_m:g} to {pe.x_end_m:g} m)",
                _Said(f"x {pl.x_start_m:g} to {pl.x_end_m:g} m"),
            )
    return tuple(patches)


def _aircraft(r: _Reader, raw: Any) -> AircraftParams:
    if not isinstance(raw, dict):
        r.fail("aircraft", "a table", raw)
    preset = raw.get("preset", _DEFAULT_PRESET)
    if not isinstance(preset, str) or preset not in PRESETS:
        r.fail("aircraft.preset", "one of " + ", ".join(repr(p) for p in PRESETS), preset)
    allowed = list(overridable_fields())
    overrides = {}
    for key, value in raw.items():
        if key == "preset":
            continue
        if key not in allowed:
            close = difflib.get_close_matches(key, allowed, n=3)
            hints = (close + [f for f in allowed if f not in close])[:4]
            r.fail(
                f"aircraft.{key}",
                f"'preset' or a numeric field of the aircraft to override (e.g. {', '.join(hints)})",
                _Said("an unknown key"),
            )
        # a derivative such as C_Y_beta is negative by nature; every other field is a size
        signed = getattr(PRESETS[preset], key) < 0.0
        overrides[key] = r.number(raw, f"aircraft.{key}", "(-inf, 0)" if signed else "(0, inf)")
    return with_overrides(PRESETS[preset], overrides)


class _Reader:
    """Typed access to the parsed TOML; every failure becomes a ConfigError naming ``source``."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, expected: str, got: object) -> NoReturn:
        raise ConfigError(self.source, key, expected, _shown(got))

    def table(self, raw: Any, key: str, allowed: tuple[str, ...], header: str = "") -> dict:
        """``raw``, checked to be a table whose keys are all in ``allowed``."""
        header = header or (f"[{key}]" if key else "the top level")
        if not isinstance(raw, dict):
            self.fail(key, f"a table, written {header}", raw)
        prefix = f"{key}." if key else ""
        for k in raw:
            if k not in allowed:
                self.fail(prefix + k, f"a key of {header} (one of: {', '.join(allowed)})", _Said("an unknown key"))
        return raw

    def number(self, table: dict, key: str, interval: str | None, default: float | _Said = _MISSING) -> float:
        """The float at ``key``'s last part; ``interval`` is written as in maths, e.g. "(5, 100]"."""
        value = table.get(key.rsplit(".", 1)[-1], default)
        lo, hi, lo_open, hi_open = _parse_interval(interval)
        if interval is None:
            expected = "a number"
        elif hi == math.inf:
            expected = f"a number {'>' if lo_open else '>='} {lo:g}"
        else:
            expected = f"a number in {interval}"
        # bool is a subclass of int; `true` where a number belongs is a typo, not 1.
        if value is _MISSING or isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, expected, value)
        x = float(value)
        inside_lo = x > lo if lo_open else x >= lo
        inside_hi = x < hi if hi_open else x <= hi
        if not (math.isfinite(x) and inside_lo and inside_hi):
            self.fail(key, expected, value)
        return x


def _parse_interval(text: str | None) -> tuple[float, float, bool, bool]:
    if text is None:
        return -math.inf, math.inf, True, True
    m = re.fullmatch(r"([\[(])\s*([^,]+),\s*([^\])]+)([\])])", text)
    assert m is not None, text
    return float(m.group(2)), float(m.group(3)), m.group(1) == "(", m.group(4) == ")"


def _shown(got: object) -> object:
    """A parsed TOML value as the file wrote it, for the "got" part of a message."""
    if isinstance(got, bool):
        return _Said("true" if got else "false")
    if isinstance(got, dict):
        return _Said("a table")
    if isinstance(got, list):
        return _Said("an array")
    return got
