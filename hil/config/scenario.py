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

Builtin scenarios live in ``hil/config/scenarios/`` and load by their stem: ``load_scenario("paper-0.9-0.3")``.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from pathlib import PurePath
from typing import Any

from hil.config.fault_plan import NO_FAULTS, Faults, parse_faults
from hil.config.reader import BUILTIN_PREFIX, Reader, builtins, dump_toml, parse_toml, read_source, with_dotted
from hil.errors import Said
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
    faults: Faults = NO_FAULTS  # [faults]: what the nodes inject into their sending (hil.config.fault_plan, hil.inject.injector)
    # the trade between direction and deceleration: braking is given up for a yaw moment only
    # down to this deceleration; 0 (the default) keeps the runway first, target_decel_mps2
    # keeps the deceleration first (controllers/braking.py)
    min_decel_mps2: float = 0.0



# Keys of each table, in the order the error messages list them. [aircraft] is open-ended (any
# overridable field of the preset) and is checked on its own.
_TABLE_KEYS: dict[str, tuple[str, ...]] = {
    "runway": ("width_m", "length_m"),
    "surface": ("mu_left", "mu_right", "patch"),
    "initial": ("speed_mps", "lateral_offset_m", "heading_deg"),
    "braking": ("target_decel_mps2", "min_decel_mps2"),
    "wind": ("crosswind_mps",),
    "model": ("weathercock",),
    "sim": ("physics_dt_s", "control_period_s", "max_time_s"),
}
_TOP_KEYS = ("name", "runway", "surface", "initial", "braking", "wind", "aircraft", "model", "sim", "faults")
_PATCH_KEYS = ("x_start_m", "x_end_m", "mu_left", "mu_right")
_DEFAULT_PRESET = "a320"

# What the model means, per key: every number outside is rejected with its file and key, before
# a run (a 1e12 kg aircraft "ran" and reported a lateral deviation of 4,900 km; a 1e-9 s step
# hung). Intervals as in maths; the reason beside each; docs/scenarios.md, "Scenario bounds", lists them.
BOUNDS: dict[str, str] = {
    "runway.width_m": "[15, 60]",  # ICAO's narrowest runway is 18 m; 60 m is the widest in use, and LateralPosition carries +-32.767 m
    "runway.length_m": "(100, 10000]",  # 10 km is nearly twice the longest runway (5.5 km); the stop takes v0^2 / 2a
    "surface.mu": "[0.02, 1.2]",  # 0.02 is wet ice; 1.2 is above any dry runway (eq. 13 scales the mu0 = 0.9 curve)
    "surface.patch.x_start_m": "[0, runway.length_m)",  # a patch starting past the runway's end never applies
    "initial.speed_mps": "(1, 120]",  # 1 m/s is the stop threshold; 120 m/s (233 kt) is above any transport's touchdown
    "initial.lateral_offset_m": "|y| + half_track_m < runway.width_m / 2",  # both main gears start on the runway
    "initial.heading_deg": "[-30, 30]",  # beyond 30 deg off the runway axis it is no landing roll
    "braking.target_decel_mps2": "(0, 6]",  # autobrake MAX asks about 3 m/s^2; mu 0.9 on the main gears allows about 8
    "braking.min_decel_mps2": "[0, braking.target_decel_mps2]",  # a floor on the deceleration given up for direction
    "wind.crosswind_mps": "[-30, 30]",  # 30 m/s (58 kt) is half again the strongest demonstrated crosswind (about 38 kt)
    # below 0.1 ms a run costs 10,000+ steps a simulated second; 2 ms already moves max |y| by 0.6 % against 1 ms (lqr, 0.9/0.3)
    "sim.physics_dt_s": "[0.0001, 0.002]",
    "sim.control_period_s": "[sim.physics_dt_s, 0.1]",  # a whole number of physics steps; 10 Hz is the slowest the controllers were designed for
    "sim.max_time_s": "[sim.control_period_s, 600]",  # at least one control period; 600 s stops from 120 m/s at 0.2 m/s^2
}
_MU_RANGE = BOUNDS["surface.mu"]

# The aircraft's numeric fields a scenario may override, bounded to the class the model describes:
# a transport aircraft on three gears, with the preset's tyres, brakes and rudder servo.
AIRCRAFT_BOUNDS: dict[str, str] = {
    "mass_kg": "[10000, 600000]",  # a 10 t regional aircraft to above the heaviest landing weight (An-225, 591 t)
    "yaw_inertia_kgm2": "[100000, 200000000]",  # 1e5 for a 10 t aircraft to 2e8, above an A380's
    "nose_to_cg_m": "[2, 40]",  # a: the wheelbase of the largest (A380, 32 m) less b, with room
    "main_to_cg_m": "[0.2, 5]",  # b: the main gears just behind the CG, as on every tricycle gear
    "half_track_m": "[1, 10]",  # c: half of a 2-20 m main-gear track (A380: 14.3 m)
    "cg_height_m": "[0.5, 8]",  # h: load transfer grows with it; 8 m is above an A380's CG
    "wing_area_m2": "[10, 1000]",  # an A380 has 845 m^2
    "wingspan_m": "[5, 90]",  # an An-225 spans 88.4 m
    "drag_coefficient": "[0.01, 0.5]",  # ground roll C_d: 0.07-0.14 in the presets, up to about 0.3 with spoilers
    "rudder_area_m2": "[1, 150]",  # an A380's vertical tail has about 122 m^2
    "rudder_arm_m": "[2, 50]",  # CG to fin aerodynamic centre, 13.6-16 m in the presets
    "rudder_coefficient_per_rad": "(0, 6.3]",  # on the rudder's own area: at most the thin-aerofoil lift slope, 2 pi /rad
    "fin_sideforce_per_rad": "[-3, 0)",  # C_Y_beta opposes sideslip; transports have -0.5 to -1.5 /rad on the wing area
    "weathercock_cn_per_rad": "(0, 1]",  # C_n_beta is stabilising; transports have 0.05-0.3 /rad
    "air_density_kgpm3": "[0.6, 1.5]",  # a 5,500 m airfield (about 0.7) to -40 C at sea level (1.5)
    "gravity_mps2": "[9.76, 9.84]",  # Earth's surface: 9.78 at the equator to 9.83 at the poles
}


def builtin_names() -> list[str]:
    """Stems of the scenarios shipped in ``hil/config/scenarios/``, sorted."""
    return builtins("scenarios")


def load_scenario(name_or_path: str) -> Scenario:
    """Load a builtin scenario by name, or a TOML file by path.

    Raises ConfigError for a file that cannot be read, is not TOML or does not validate.
    """
    source, text = read_source(name_or_path, "scenarios", "scenario")
    return parse_scenario(parse_toml(source, text), source)


def parse_scenario(data: dict, source: str) -> Scenario:
    """Validate a parsed TOML document; ``source`` only names it in error messages."""
    r = Reader(source)
    top = r.table(data, "", _TOP_KEYS)
    tables = {name: r.table(top.get(name, {}), name, keys) for name, keys in _TABLE_KEYS.items()}

    name = top.get("name", _default_name(source))
    if not isinstance(name, str) or not name.strip():
        r.fail("name", "a non-empty string", name)
    runway = _runway(r, tables["runway"], tables["surface"])
    aircraft = _aircraft(r, top.get("aircraft", {}))
    init = tables["initial"]
    speed = r.number(init, "initial.speed_mps", BOUNDS["initial.speed_mps"], 72.0)
    lateral = r.number(init, "initial.lateral_offset_m", None, 0.0)
    room = runway.width_m / 2 - aircraft.half_track_m  # the CG offset that puts a main gear on the edge
    if not abs(lateral) < room:
        r.fail("initial.lateral_offset_m", f"a number with |value| < {room:g} (runway.width_m / 2 less the aircraft's "
               f"half_track_m {aircraft.half_track_m:g}: both main gears on the runway)", lateral)  # fmt: skip
    heading_deg = r.number(init, "initial.heading_deg", BOUNDS["initial.heading_deg"], 0.0)
    decel = r.number(tables["braking"], "braking.target_decel_mps2", BOUNDS["braking.target_decel_mps2"], 2.0)
    min_decel = r.number(tables["braking"], "braking.min_decel_mps2", f"[0, {decel!r}]", 0.0)
    crosswind, weathercock = _wind(r, tables["wind"], tables["model"])
    dt, period, max_time = _sim(r, tables["sim"])
    plant = PlantConfig(
        aircraft=aircraft,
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
        min_decel_mps2=min_decel,
        faults=parse_faults(top["faults"], source) if "faults" in top else NO_FAULTS,
    )


def _runway(r: Reader, rw: dict, surf: dict) -> Runway:
    width = r.number(rw, "runway.width_m", BOUNDS["runway.width_m"], 24.0)
    length = r.number(rw, "runway.length_m", BOUNDS["runway.length_m"], 3000.0)
    return Runway(
        width_m=width,
        length_m=length,
        mu_left=r.number(surf, "surface.mu_left", _MU_RANGE),
        mu_right=r.number(surf, "surface.mu_right", _MU_RANGE),
        patches=_patches(r, surf.get("patch", []), length),
    )


def _wind(r: Reader, wind: dict, model: dict) -> tuple[float, bool]:
    """[wind] and [model]: the crosswind, and whether the fin's weathercock model is on."""
    crosswind = r.number(wind, "wind.crosswind_mps", BOUNDS["wind.crosswind_mps"], 0.0)
    weathercock = model.get("weathercock", False)
    if not isinstance(weathercock, bool):
        r.fail("model.weathercock", "true or false", weathercock)
    if crosswind != 0.0 and not weathercock:
        # Eq. (14) has no sideslip term, so without the fin model a crosswind would silently do nothing.
        r.fail("wind.crosswind_mps", "0 (eq. (14) has no sideslip force, so crosswind needs model.weathercock = true)", crosswind)
    return crosswind, weathercock


def _sim(r: Reader, sim: dict) -> tuple[float, float, float]:
    """[sim]: the physics step, the control period (a whole number of steps) and the longest run, s."""
    dt = r.number(sim, "sim.physics_dt_s", BOUNDS["sim.physics_dt_s"], 0.001)
    period = r.number(sim, "sim.control_period_s", "(0, 0.1]", 0.01)
    steps = round(period / dt)
    if steps < 1 or abs(period - steps * dt) > 1e-9 * period:
        r.fail("sim.control_period_s", f"a whole multiple of sim.physics_dt_s = {dt:g}, at most 0.1", period)
    return dt, period, r.number(sim, "sim.max_time_s", f"[{period!r}, 600]", 80.0)


def _default_name(source: str) -> str:
    if source.startswith(BUILTIN_PREFIX):
        return source[len(BUILTIN_PREFIX) :]
    return PurePath(source).stem


def _patches(r: Reader, raw: Any, runway_length_m: float) -> tuple[SurfacePatch, ...]:
    if not isinstance(raw, list) or not all(isinstance(p, dict) for p in raw):
        r.fail("surface.patch", "an array of tables, written [[surface.patch]]", raw)
    patches = []
    for i, p in enumerate(raw):
        key = f"surface.patch[{i}]"
        r.table(p, key, _PATCH_KEYS, header="[[surface.patch]]")
        start = r.number(p, f"{key}.x_start_m", f"[0, {runway_length_m!r})")
        end = r.number(p, f"{key}.x_end_m", None)
        if not end > start:
            r.fail(f"{key}.x_end_m", f"a number greater than x_start_m = {start:g}", end)
        mu_left = r.number(p, f"{key}.mu_left", _MU_RANGE)
        mu_right = r.number(p, f"{key}.mu_right", _MU_RANGE)
        patches.append(SurfacePatch(start, end, mu_left, mu_right))

    # Runway.mu_at takes the first patch that contains x; with overlaps the file order would
    # silently decide which adhesion wins. Touching ends are fine: the stretches are half-open.
    by_start = sorted(range(len(patches)), key=lambda i: patches[i].x_start_m)
    for a, b in zip(by_start, by_start[1:], strict=False):
        pa, pb = patches[a], patches[b]
        if pb.x_start_m < pa.x_end_m:
            later, earlier = max(a, b), min(a, b)
            pl, pe = patches[later], patches[earlier]
            r.fail(
                f"surface.patch[{later}]",
                f"no overlap with surface.patch[{earlier}] (x {pe.x_start_m:g} to {pe.x_end_m:g} m)",
                Said(f"x {pl.x_start_m:g} to {pl.x_end_m:g} m"),
            )
    return tuple(patches)


def _aircraft(r: Reader, raw: Any) -> AircraftParams:
    if not isinstance(raw, dict):
        r.fail("aircraft", "a table", raw)
    preset = raw.get("preset", _DEFAULT_PRESET)
    if not isinstance(preset, str) or preset not in PRESETS:
        r.fail("aircraft.preset", "one of " + ", ".join(repr(p) for p in PRESETS), preset)
    allowed = list(overridable_fields())
    overrides = {}
    for key in raw:
        if key == "preset":
            continue
        if key not in allowed:
            close = difflib.get_close_matches(key, allowed, n=3)
            hints = (close + [f for f in allowed if f not in close])[:4]
            r.fail(
                f"aircraft.{key}",
                f"'preset' or a numeric field of the aircraft to override (e.g. {', '.join(hints)})",
                Said("an unknown key"),
            )
        overrides[key] = r.number(raw, f"aircraft.{key}", AIRCRAFT_BOUNDS[key])
    aircraft = with_overrides(PRESETS[preset], overrides)
    if not aircraft.main_to_cg_m < aircraft.nose_to_cg_m:
        # eq. (2)-(4)'s static split: the nose gear carries b / (a + b) of the weight, less than half
        r.fail("aircraft.main_to_cg_m", f"a number < nose_to_cg_m = {aircraft.nose_to_cg_m:g} (the main gears carry "
               "most of the weight)", aircraft.main_to_cg_m)  # fmt: skip
    return aircraft


def varied(base: str | None, overrides: dict) -> dict:
    """A scenario document: the built-in or file ``base`` (None: only what ``overrides`` sets,
    the rest the defaults) with dotted keys set, as a campaign's ``set`` names them."""
    doc = parse_toml(*read_source(base, "scenarios", "scenario")) if base else {}
    return with_dotted(doc, overrides)


def varied_text(base: str | None, overrides: dict) -> str:
    """``varied`` as a TOML file's text, so every mode and process reads the very same scenario."""
    return dump_toml(varied(base, overrides))
