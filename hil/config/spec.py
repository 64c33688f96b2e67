"""Test specs (``hil test SPEC.toml``): requirements, each with checks that run a scenario with a
controller and judge predicates on its metrics and its time series.

    name = "lateral acceptance"
    controller = "mpc"                       # every check's, unless it names its own
    [[requirement]]
    id = "REQ-12"
    text = "On 0.9/0.3 the aircraft stays within 3 m of the centre line"
      [[requirement.check]]
      scenario = "paper-0.9-0.3"             # a built-in or a file (relative to the spec)
      set = { "initial.lateral_offset_m" = 1.0 }   # dotted overrides, as a campaign's
      expect = ["max_abs_lateral_m <= 3.0", "left_runway == false"]
      over = ["abs(y_m) <= 1.0 for t_s >= 15"]     # every sample of a series, in a window
      modes = ["sil", "lockstep"]            # where it can run (default: all); elsewhere: skipped

A predicate is ``QUANTITY OP VALUE``: QUANTITY a metric's key (``expect``) or a time-series
column, optionally ``abs(...)`` (``over``); OP one of <= < >= > == !=; VALUE a number, true or
false. ``over`` predicates may end in ``for t_s >= A`` or ``for A <= t_s <= B``. Nothing is
evaluated as code. Every error is one line naming the file and key.
"""

from __future__ import annotations

import math
import operator
import re
from dataclasses import dataclass, field
from pathlib import Path

from hil.config.reader import BUILTIN_PREFIX, Reader, parse_toml, read_source
from hil.errors import ConfigError, Said

MODES = ("sil", "lockstep", "realtime")
CHECK_KEYS = ("scenario", "controller", "set", "expect", "over", "bus", "brakes", "modes", "study_brakes")
OPS = {"<=": operator.le, "<": operator.lt, ">=": operator.ge, ">": operator.gt, "==": operator.eq, "!=": operator.ne}
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_PRED = re.compile(rf"^\s*(abs\(\s*(?P<abs>\w+)\s*\)|(?P<name>\w+))\s*(?P<op><=|>=|==|!=|<|>)\s*(?P<value>{_NUMBER}|true|false)\s*"
                   rf"(?:for\s+(?:(?P<lo>{_NUMBER})\s*<=\s*)?t_s\s*(?P<wop><=|>=)\s*(?P<bound>{_NUMBER})\s*)?$")  # fmt: skip


@dataclass(frozen=True)
class Predicate:
    text: str
    quantity: str  # a metric key or a series column
    absolute: bool
    op: str
    value: float | bool
    window: tuple[float, float] = (-math.inf, math.inf)  # t_s range, both ends inclusive

    @property
    def unit(self) -> str:
        return unit_of(self.quantity)


@dataclass(frozen=True)
class Check:
    index: int  # its place in its requirement, from 1
    scenario: str
    controller: str
    overrides: dict
    expect: tuple[Predicate, ...]
    over: tuple[Predicate, ...]
    modes: tuple[str, ...] = MODES
    study_brakes: bool = False  # the study's eq. (20) brakes (SIL only: a built-in lateral controller's option)
    bus: tuple[str, ...] = ()  # messages hil check must find sound in the run's bus.log ("all"); bus modes only
    brakes: str = "internal"  # internal, or ecu: the emulated brake ECU in the loop (or a real one on --bus)


@dataclass(frozen=True)
class Requirement:
    id: str
    text: str
    checks: tuple[Check, ...]


@dataclass(frozen=True)
class Spec:
    name: str
    source: str
    requirements: tuple[Requirement, ...] = field(default_factory=tuple)


_UNITS = (("_mps2", "m/s^2"), ("_mps", "m/s"), ("_radps", "rad/s"), ("_degps", "deg/s"), ("_deg", "deg"), ("_rad", "rad"),
          ("_Nm", "N*m"), ("_N", "N"), ("_us", "us"), ("_ms", "ms"), ("_s", "s"), ("_m", "m"), ("_pct", "%"))  # fmt: skip


def unit_of(name: str) -> str:
    """The unit a rig name carries in its suffix ("" for none)."""
    return next((unit for suffix, unit in _UNITS if name.endswith(suffix)), "")


def parse_predicate(text, where: str, key: str, series: bool) -> Predicate:
    m = _PRED.match(text) if isinstance(text, str) else None
    expected = "QUANTITY OP VALUE, e.g. 'max_abs_lateral_m <= 3.0'" + (", optionally 'for t_s >= 15'" if series else "")
    if m is None or (m["wop"] and not series) or (m["abs"] and not series):
        raise ConfigError(where, key, expected, text)
    value = {"true": True, "false": False}.get(m["value"])
    value = float(m["value"]) if value is None else value
    window = (-math.inf, math.inf)
    if m["wop"]:
        bound = float(m["bound"])
        if m["lo"] is not None:
            if m["wop"] != "<=":
                raise ConfigError(where, key, "a window 'for A <= t_s <= B'", text)
            window = (float(m["lo"]), bound)
        else:
            window = (bound, math.inf) if m["wop"] == ">=" else (-math.inf, bound)
    return Predicate(text.strip(), m["abs"] or m["name"], bool(m["abs"]), m["op"], value, window)


def load_spec(name_or_path) -> Spec:
    """A built-in spec by name (``acceptance``: the rig's own claims) or a TOML file by path."""
    source, text = read_source(str(name_or_path), "specs", "test spec")
    base = None if source.startswith(BUILTIN_PREFIX) else Path(name_or_path).parent
    return parse_spec(parse_toml(source, text), source, base=base)


def parse_spec(data: dict, source: str, base: Path | None = None) -> Spec:
    from hil.config.scenario import builtin_names
    from hil.plugins import resolve

    r = Reader(source)
    known = {"name", "controller", "requirement"}
    for k in data:
        if k not in known:
            r.fail(k, f"one of {', '.join(sorted(known))}", Said("an unknown key"))
    default_ctrl = data.get("controller", "mpc")
    reqs = data.get("requirement")
    if not isinstance(reqs, list) or not reqs:
        r.fail("requirement", "at least one [[requirement]] table", reqs)
    out, seen = [], set()
    for i, req in enumerate(reqs):
        where = f"requirement[{i}]"
        if not isinstance(req, dict):
            r.fail(where, "a table", req)
        for k in req:
            if k not in ("id", "text", "check"):
                r.fail(f"{where}.{k}", "one of id, text, check", Said("an unknown key"))
        rid, rtext = req.get("id"), req.get("text", "")
        if not isinstance(rid, str) or not rid.strip() or rid in seen:
            r.fail(f"{where}.id", "a requirement id, each once", rid)
        seen.add(rid)
        checks_in = req.get("check")
        if not isinstance(checks_in, list) or not checks_in:
            r.fail(f"{rid}.check", "at least one [[requirement.check]] table", checks_in)
        checks = []
        for j, c in enumerate(checks_in, start=1):
            cw = f"{rid}.check[{j}]"
            if not isinstance(c, dict):
                r.fail(cw, "a table", c)
            for k in c:
                if k not in CHECK_KEYS:
                    r.fail(f"{cw}.{k}", f"one of {', '.join(CHECK_KEYS)}", Said("an unknown key"))
            sc = c.get("scenario")
            if not isinstance(sc, str):
                r.fail(f"{cw}.scenario", f"a built-in scenario ({', '.join(builtin_names())}) or a file", sc)
            if sc not in builtin_names() and base is not None and not Path(sc).is_absolute():
                sc = str((base / sc).resolve())
            ctrl = c.get("controller", default_ctrl)
            try:
                ctrl = resolve(ctrl, f"{source}: {cw}.controller").spec
            except ConfigError as exc:
                raise ConfigError(source, f"{cw}.controller", exc.expected, exc.got) from None
            overrides = c.get("set", {})
            if not isinstance(overrides, dict):
                r.fail(f"{cw}.set", "a table of dotted scenario keys", overrides)
            expect = [parse_predicate(p, source, f"{cw}.expect", series=False) for p in _strings(r, c, "expect", cw)]
            over = [parse_predicate(p, source, f"{cw}.over", series=True) for p in _strings(r, c, "over", cw)]
            bus = tuple(_strings(r, c, "bus", cw))
            if not expect and not over and not bus:
                r.fail(cw, "at least one predicate in expect, over or bus", Said("none"))
            brakes = c.get("brakes", "internal")
            if brakes not in ("internal", "ecu"):
                r.fail(f"{cw}.brakes", "internal or ecu", brakes)
            study = c.get("study_brakes", False)
            if not isinstance(study, bool) or study and ctrl not in ("lqr", "mpc-paper", "mpc"):
                r.fail(f"{cw}.study_brakes", "true or false (true for lqr, mpc-paper or mpc only)", study)
            allowed = ("sil",) if study else MODES[1:] if bus else MODES
            modes = tuple(_strings(r, c, "modes", cw)) or allowed
            for m in modes:
                if m not in allowed:
                    why = " (the study's brakes run in SIL only)" if study else " (bus predicates need a bus)" if bus else ""
                    r.fail(f"{cw}.modes", f"modes from {', '.join(allowed)}{why}", m)
            checks.append(Check(j, sc, ctrl, dict(overrides), tuple(expect), tuple(over), modes, study, bus, brakes))
        out.append(Requirement(rid, str(rtext), tuple(checks)))
    return Spec(str(data.get("name", Path(source).stem)), source, tuple(out))


def _strings(r: Reader, table: dict, key: str, where: str) -> list[str]:
    got = table.get(key, [])
    if not isinstance(got, list) or not all(isinstance(x, str) for x in got):
        r.fail(f"{where}.{key}", "an array of strings", got)
    return got
