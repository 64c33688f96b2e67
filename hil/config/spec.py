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

A check runs one of: a ``scenario`` (built-in or file), a ``fault`` case of ``hil faults`` (its
``expect`` on the case's row: passed, reaction_s, injected, ...; in the case's own mode) or a
``campaign`` (SIL; its ``expect`` must hold on every case of the check's controller). ``react``
holds reaction predicates on the run's bus.log (``hil.config.reaction``; real time only).

A predicate is ``QUANTITY OP VALUE``: QUANTITY a metric's key (``expect``) or a time-series
column, optionally ``abs(...)`` (``over``); OP one of <= < >= > == !=; VALUE a number, true or
false. ``over`` predicates may end in ``for t_s >= A`` or ``for A <= t_s <= B``. Nothing is
evaluated as code. Every error is one line naming the file and key.
"""

from __future__ import annotations

import difflib
import math
import operator
import re
from dataclasses import dataclass, field
from pathlib import Path

from hil.artefacts.names import (BUS_METRICS, BUS_SERIES_COLUMNS, CAMPAIGN_ROW_KEYS, FAULT_ROW_KEYS, ORACLE_METRICS, RUN_METRICS,
                                 SERIES_COLUMNS)  # fmt: skip
from hil.config.reaction import NUMBER as _NUMBER
from hil.config.reaction import Reaction, parse_reaction
from hil.config.reader import BUILTIN_PREFIX, Reader, parse_toml, read_source, with_dotted
from hil.errors import ConfigError, Said

MODES = ("sil", "lockstep", "realtime")
CHECK_KEYS = ("scenario", "fault", "campaign", "controller", "set", "expect", "over", "bus", "react", "dtc", "brakes", "modes",
              "study_brakes")  # fmt: skip
KINDS = ("scenario", "fault", "campaign")  # what a check runs: one of them
OPS = {"<=": operator.le, "<": operator.lt, ">=": operator.ge, ">": operator.gt, "==": operator.eq, "!=": operator.ne}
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
    brakes: str = "internal"  # internal, or ecu: the emulated brake ECU in the loop (or one on the bus: hil test --ecu)
    react: tuple[Reaction, ...] = ()  # reactions judged on the run's bus.log
    fault: str = ""  # a case of hil faults, run instead of the scenario
    campaign: str = ""  # a campaign (file or built-in), run instead of the scenario
    controller_name: str = ""  # what reports call the controller: a plugin's name, not its file
    dtc: tuple = ()  # DTC predicates (hil.config.dtc_rule), read from the brake ECU over UDS at the run's end

    @property
    def kind(self) -> str:
        return "fault" if self.fault else "campaign" if self.campaign else "scenario"

    @property
    def label(self) -> str:
        """What it runs, as reports name it."""
        what = self.fault or self.campaign or self.scenario
        return Path(what).stem if what.endswith(".toml") else what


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
    # a built-in spec's files sit beside it, in the package (hil/config/specs/scenarios/)
    base = Path(__file__).parent / "specs" if source.startswith(BUILTIN_PREFIX) else Path(name_or_path).parent
    return parse_spec(parse_toml(source, text), source, base=base)


def parse_spec(data: dict, source: str, base: Path | None = None) -> Spec:
    r = Reader(source)
    known = {"name", "controller", "requirement"}
    for k in data:
        if k not in known:
            r.fail(k, f"one of {', '.join(sorted(known))}", Said("an unknown key"))
    default_ctrl = data.get("controller", "mpc")
    if not isinstance(default_ctrl, str):
        r.fail("controller", "a controller's name, module:Class or path/to/file.py:Class", default_ctrl)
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
        checks = [_check(r, c, f"{rid}.check[{j}]", j, default_ctrl, source, base) for j, c in enumerate(checks_in, start=1)]
        out.append(Requirement(rid, str(rtext), tuple(checks)))
    return Spec(str(data.get("name", Path(source).stem)), source, tuple(out))


def _check(r: Reader, c, cw: str, j: int, default_ctrl: str, source: str, base: Path | None) -> Check:
    if not isinstance(c, dict):
        r.fail(cw, "a table", c)
    for k in c:
        if k not in CHECK_KEYS:
            r.fail(f"{cw}.{k}", f"one of {', '.join(CHECK_KEYS)}", Said("an unknown key"))
    kinds = [k for k in KINDS if k in c]
    if len(kinds) != 1:
        r.fail(cw, "one of scenario, fault or campaign: what the check runs", Said(" and ".join(kinds) or "none"))
    sc, fault, campaign = _what(r, c, cw, base)
    found = _controller(c.get("controller", default_ctrl), source, cw, base)
    ctrl = found.spec
    overrides = c.get("set", {})
    if not isinstance(overrides, dict) or (overrides and not sc):
        r.fail(f"{cw}.set", "a table of dotted scenario keys (a scenario check's)", overrides)
    if sc:
        _check_scenario(r, sc, overrides, cw, c["scenario"])
    expect, over, bus, react = _predicates(r, c, cw, source)
    dtc = _dtc_rules(r, c, cw, source)
    if not expect and not over and not bus and not react and not dtc:
        r.fail(cw, "at least one predicate in expect, over, bus, react or dtc", Said("none"))
    for key, present in (("over", over), ("bus", bus), ("react", react), ("dtc", dtc)):
        if campaign and present:
            r.fail(f"{cw}.{key}", "only expect in a campaign check (judged on each of its cases)", Said("a predicate"))
    brakes = c.get("brakes", "internal")
    if brakes not in ("internal", "ecu") or (brakes != "internal" and not sc):
        r.fail(f"{cw}.brakes", "internal or ecu (a scenario check's)", brakes)
    if dtc and (brakes != "ecu" or not sc):
        r.fail(f"{cw}.dtc", 'DTC predicates in a scenario check with brakes = "ecu" (the ECU they are read from)', Said("a predicate"))
    study = c.get("study_brakes", False)
    if not isinstance(study, bool) or study and (ctrl not in ("lqr", "mpc-paper", "mpc") or not sc):
        r.fail(f"{cw}.study_brakes", "true or false (true for lqr, mpc-paper or mpc only, in a scenario check)", study)
    loaded = _campaign(r, cw, campaign) if campaign else None
    if loaded is not None:
        runs = loaded.controllers
        if ctrl not in runs:
            r.fail(f"{cw}.controller", f"a controller the campaign runs ({', '.join(runs)})", ctrl)
    allowed, why = _allowed(study, bus + tuple(d.text for d in dtc if d.kind != "confirmed" or not d.trigger),
                            react + tuple(d for d in dtc if d.trigger), fault, campaign)
    if not allowed:
        r.fail(f"{cw}.react", "reactions in a check that runs in real time", Said(why.strip(" ()")))
    modes = tuple(_strings(r, c, "modes", cw)) or allowed
    for m in modes:
        if m not in allowed:
            r.fail(f"{cw}.modes", f"modes from {', '.join(allowed)}{why}", m)
    # the names last: what a run cannot judge (a misspelt metric) is the spec's error, not a failed check
    known = _metric_names(fault, loaded)
    for p in expect:
        _known(r, f"{cw}.expect", p.quantity, known, "a metric of what the check runs")
    for p in over:
        _known(r, f"{cw}.over", p.quantity, SERIES_COLUMNS + BUS_SERIES_COLUMNS, "a column of the run's time series")
    return Check(j, sc, ctrl, dict(overrides), tuple(expect), tuple(over), modes, study, bus, brakes, react, fault, campaign,
                 found.name, dtc)  # fmt: skip


def _controller(name: str, source: str, cw: str, base: Path | None):
    """The check's controller, resolved (a plugin's file from the spec's folder)."""
    from hil.plugins import resolve

    try:
        return resolve(_from_spec_folder(name, base), f"{source}: {cw}.controller")
    except ConfigError as exc:
        raise ConfigError(source, f"{cw}.controller", exc.expected, exc.got) from None


def _predicates(r: Reader, c: dict, cw: str, source: str) -> tuple[list, list, tuple[str, ...], tuple]:
    """(expect, over, bus, react) of a check, each parsed; the messages a bus or reaction check
    names must be the DBC's."""
    from hil.bus.codec import load_codec
    from hil.bus.dbc import DEFAULT_DBC

    expect = [parse_predicate(p, source, f"{cw}.expect", series=False) for p in _strings(r, c, "expect", cw)]
    over = [parse_predicate(p, source, f"{cw}.over", series=True) for p in _strings(r, c, "over", cw)]
    bus = tuple(_strings(r, c, "bus", cw))
    reacts = _strings(r, c, "react", cw)
    codec = load_codec(DEFAULT_DBC) if reacts or bus else None
    for m in bus:
        _known(r, f"{cw}.bus", m, ("all", *codec.message_names()), "all, or a message of the DBC")
    return expect, over, bus, tuple(parse_reaction(p, source, f"{cw}.react", codec) for p in reacts)


def _dtc_rules(r: Reader, c: dict, cw: str, source: str) -> tuple:
    """A check's DTC predicates, their codes the diagnostic description's, their triggers' names the DBC's."""
    texts = _strings(r, c, "dtc", cw)
    if not texts:
        return ()
    from hil.bus.codec import load_codec
    from hil.bus.dbc import DEFAULT_DBC
    from hil.config.dtc_rule import parse_dtc_rule
    from hil.diag.description import load_description

    known = tuple(d.code for d in load_description().dtcs)
    codec = load_codec(DEFAULT_DBC)
    return tuple(parse_dtc_rule(t, source, f"{cw}.dtc", codec, known) for t in texts)


def _what(r: Reader, c: dict, cw: str, base: Path | None) -> tuple[str, str, str]:
    """(scenario, fault, campaign): the one the check runs, the others empty."""
    from hil.campaigns.faultcases import case_names
    from hil.config.campaign import builtin_campaigns
    from hil.config.scenario import builtin_names

    def local(name: str, builtin: list[str]) -> str:
        return name if name in builtin or base is None or Path(name).is_absolute() else str((base / name).resolve())

    if "fault" in c:
        if c["fault"] not in case_names():
            r.fail(f"{cw}.fault", f"a case of hil faults ({', '.join(case_names())})", c["fault"])
        return "", c["fault"], ""
    if "campaign" in c:
        if not isinstance(c["campaign"], str):
            r.fail(f"{cw}.campaign", f"a built-in campaign ({', '.join(builtin_campaigns())}) or a file", c["campaign"])
        return "", "", local(c["campaign"], builtin_campaigns())
    if not isinstance(c["scenario"], str):
        r.fail(f"{cw}.scenario", f"a built-in scenario ({', '.join(builtin_names())}) or a file", c["scenario"])
    return local(c["scenario"], builtin_names()), "", ""


def _allowed(study: bool, bus, react, fault: str, campaign: str) -> tuple[tuple[str, ...], str]:
    """The modes a check can run in, and why not the others."""
    if fault:
        from hil.campaigns.faultcases import CASES

        mode = next(c.mode for c in CASES if c.name == fault)
        if react and mode != "realtime":
            return (), f" (reactions are wall-clock times; {fault} runs in {mode})"
        return (mode,), f" ({fault} runs in {mode})"
    if campaign or study:
        return ("sil",), " (a campaign runs in SIL)" if campaign else " (the study's brakes run in SIL only)"
    if react:
        return ("realtime",), " (reactions are wall-clock times: real time only)"
    return (MODES[1:], " (bus predicates need a bus)") if bus else (MODES, "")


def _strings(r: Reader, table: dict, key: str, where: str) -> list[str]:
    got = table.get(key, [])
    if not isinstance(got, list) or not all(isinstance(x, str) for x in got):
        r.fail(f"{where}.{key}", "an array of strings", got)
    return got


def _from_spec_folder(ctrl, base: Path | None):
    """A controller ``path/to/file.py:Class`` from the spec's folder, as a scenario or campaign
    file is; names and ``module:Class`` as they are."""
    if not isinstance(ctrl, str) or base is None:
        return ctrl
    path, sep, attr = ctrl.rpartition(":")
    if sep and path.endswith(".py") and not Path(path).is_absolute():
        return f"{(base / path).resolve()}:{attr}"
    return ctrl


def _check_scenario(r: Reader, scenario: str, overrides: dict, cw: str, written) -> None:
    """The check's scenario with its ``set`` applied, validated as the run will read it: a bad
    key or value is the spec's error, named by its ``set`` key, before anything is written."""
    from hil.config.scenario import builtin_names, parse_scenario

    try:
        doc = parse_toml(*read_source(scenario, "scenarios", "scenario"))
    except ConfigError as exc:
        if exc.key != "file":
            raise  # the scenario file's own mistake names the file
        r.fail(f"{cw}.scenario", f"a built-in scenario ({', '.join(builtin_names())}) or a scenario file (relative to the "
               "spec)", Said(f"{written!r}: {exc.got}"))  # fmt: skip
    for key, value in overrides.items():
        try:
            with_dotted(doc, {key: value})
        except (TypeError, AttributeError):
            r.fail(f'{cw}.set."{key}"', "a dotted key into the scenario's tables", Said("a value where a table would be"))
    try:
        parse_scenario(doc, f"{scenario} with {cw}.set")
    except ConfigError as exc:
        touched = [k for k in overrides if exc.key == k or exc.key.startswith(f"{k}.") or k.startswith(f"{exc.key}.")]
        if not touched:
            raise ConfigError(scenario, exc.key, exc.expected, exc.got) from None  # the scenario file's own mistake
        raise ConfigError(r.source, f'{cw}.set."{touched[0]}"', exc.expected, exc.got) from None


def _campaign(r: Reader, cw: str, campaign: str):
    from hil.config.campaign import builtin_campaigns, load_campaign

    if not Path(campaign).is_absolute() or Path(campaign).exists():
        return load_campaign(campaign)  # its own mistakes name its file
    r.fail(f"{cw}.campaign", f"a built-in campaign ({', '.join(builtin_campaigns())}) or a campaign file (relative to the "
           "spec)", Said(f"{campaign}: no such file"))  # fmt: skip


def _metric_names(fault: str, campaign) -> tuple[str, ...]:
    """What ``expect`` may name: a run's metrics, a fault case's row, or a campaign case's row."""
    if fault:
        return FAULT_ROW_KEYS
    if campaign is not None:
        c = campaign
        return RUN_METRICS + ORACLE_METRICS + CAMPAIGN_ROW_KEYS + tuple(c.grid_keys) + tuple(c.mc_keys) + tuple(dict(c.fixed))
    return RUN_METRICS + BUS_METRICS


def _known(r: Reader, key: str, name: str, known, what: str) -> None:
    if name in known:
        return
    near = difflib.get_close_matches(name, list(known), n=3, cutoff=0.5)
    hint = f" (did you mean {', '.join(near)}?)" if near else f" ({', '.join(known)})" if len(known) <= 12 else ""
    r.fail(key, f"{what}{hint}", Said(f"{name!r}, which no run has"))
