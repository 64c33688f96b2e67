"""A check's predicates against what its run gave: each a measured value, its limit and unit,
and whether it held."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from hil.bus.codec import frame_key
from hil.config.reaction import Condition, Reaction
from hil.config.spec import OPS, Predicate


@dataclass(frozen=True)
class Judged:
    predicate: str
    passed: bool
    measured: float | bool | None  # the metric, or the series' worst sample in the window
    limit: float | bool
    unit: str
    at_t_s: float | None = None  # where the worst sample was (a series)
    why: str = ""  # when it could not be judged
    quantity: str = ""  # what was measured, when it is not the predicate's first word (a reaction)
    op: str = ""  # its comparison, likewise
    case: str = ""  # the campaign case of the worst value

    def line(self) -> str:
        """'max_abs_lateral_m = 4.213 m, limit <= 3 m' (what a failure message says)."""
        if self.why:
            return f"{self.predicate}: {self.why}"
        if self.measured is None:
            return f"{self.predicate}: {'ok' if self.passed else 'not met'}"
        got = _show(self.measured)
        where = f" at t = {self.at_t_s:.2f} s" if self.at_t_s is not None else f" in case {self.case}" if self.case else ""
        words = self.predicate.split()
        op = self.op or (words[1] if len(words) > 1 else "")
        unit = f" {self.unit}" if self.unit else ""
        return f"{self.quantity or words[0]} = {got}{unit}{where}, limit {op} {_show(self.limit)}{unit}"

    def as_dict(self) -> dict:
        return asdict(self)


def _show(v) -> str:
    if isinstance(v, bool) or v is None:
        return str(v).lower()
    return f"{v:.6g}"


def judge_metric(p: Predicate, metrics: dict) -> Judged:
    if p.quantity not in metrics:
        return Judged(p.text, False, None, p.value, p.unit, why=f"no metric {p.quantity!r} in metrics.json")
    got = metrics[p.quantity]
    if got is None or (isinstance(got, float) and math.isnan(got)):
        return Judged(p.text, False, None, p.value, p.unit, why=f"{p.quantity} has no value in this run (e.g. no stop)")
    return Judged(p.text, bool(OPS[p.op](got, p.value)), got, p.value, p.unit)


def judge_bus(messages: tuple[str, ...], frames: list, codec, mode: str, log_path) -> list[Judged]:
    """``hil check``'s judgement of each named message (``all``: every one the DBC has) on the
    run's bus.log. In lockstep the frames follow the plant's pace, not the clock: only their
    protection (CRC, DLC, counter, decode and range) is judged there."""
    from hil.bus.health import BusCheck, CheckConfig

    if len(frames) < 2:
        return [Judged(f"{m} sound on the bus", False, None, True, "", why=f"{len(frames)} frames in {log_path}") for m in messages]
    names = tuple(codec.message_names()) if "all" in messages else messages
    check = BusCheck(codec, CheckConfig(duration_s=frames[-1].timestamp - frames[0].timestamp, messages=names))
    for f in frames:
        check.observe(f)
    out = []
    for m in check.report(str(log_path)).messages:
        problems = [p for p in m.problems if mode == "realtime" or "error" in p or p in ("missing", "1 frame only")]
        out.append(Judged(f"{m.name} sound on the bus", not problems, None, True, "", why="; ".join(problems)))
    return out


def run_frames(log_path, codec) -> list:
    """The frames of a run's bus.log from its first period on: before it, the nodes' start-up
    announcements, whose counters lockstep restarts at period 0 (docs/nodes.md, start-up)."""
    import can

    with can.LogReader(str(log_path)) as reader:
        frames = list(reader)
    first = codec.frame_id("WHEEL_SPEEDS")
    return frames[next((i for i, f in enumerate(frames) if frame_key(f) == first), len(frames)):]


def judge_reactions(reactions: tuple[Reaction, ...], run: list, codec) -> list[Judged]:
    """Each reaction's time on the bus (``run``: ``run_frames``): from its trigger (a message's last
    sound frame, or the first that meets a condition) to the first sound frame after it that
    meets the response."""
    frames = [(f.timestamp, codec.decode(f)) for f in run]
    sound = [(t, d) for t, d in frames if d.ok]
    out = []
    for r in reactions:
        shown = {"quantity": f"{r.response.text} after {r.trigger.text}", "op": "<=", "unit": r.unit}
        limit = round(r.limit_s * r.scale, 9)
        t0, why = _trigger(r.trigger, sound, codec, frames[-1][0] if frames else None)
        if t0 is None:
            out.append(Judged(r.text, False, None, limit, why=why, **shown))
            continue
        after = (t for t, d in sound if (t > t0 if r.trigger.stopping else t >= t0) and _meets(r.response, d))
        t1 = next(after, None)
        if t1 is None:
            out.append(Judged(r.text, False, None, limit, why=f"no {r.response.text} on the bus after {r.trigger.text}", **shown))
            continue
        took = round((t1 - t0) * r.scale, 3)
        out.append(Judged(r.text, took <= limit, took, limit, **shown))
    return out


def _meets(c: Condition, d) -> bool:
    return d.name == c.message and bool(OPS[c.op](d.values[c.signal], c.value))


def _trigger(c: Condition, sound: list, codec, log_end: float | None) -> tuple[float | None, str]:
    """When the trigger happened on the bus, or None and why it did not."""
    if not c.stopping:
        return next((t for t, d in sound if _meets(c, d)), None), f"{c.text} never on the bus in this run"
    times = [t for t, d in sound if d.name == c.message]
    if not times:
        return None, f"no sound {c.message} frame in this run"
    cycles = 3 * codec.cycle_time_s(c.message)
    if log_end is None or log_end - times[-1] < cycles:
        return None, f"{c.message} did not stop: its last frame is {log_end - times[-1]:.3f} s before the log's end"
    return times[-1], ""


def judge_rows(p: Predicate, rows: list[dict], label=lambda row: row["case_id"]) -> Judged:
    """A predicate on every case of a campaign: the worst case is what is shown, as ``label``
    names it."""
    if not rows:
        return Judged(p.text, False, None, p.value, p.unit, why="the campaign has no case of this controller")
    if any(p.quantity not in r for r in rows):
        return Judged(p.text, False, None, p.value, p.unit, why=f"no metric {p.quantity!r} in the campaign's rows")
    missing = [label(r) for r in rows if r[p.quantity] is None or isinstance(r[p.quantity], float) and math.isnan(r[p.quantity])]
    if missing:
        return Judged(p.text, False, None, p.value, p.unit, why=f"{p.quantity} has no value in {len(missing)} cases, e.g. {missing[0]}")
    values = np.asarray([r[p.quantity] for r in rows], dtype=float)
    ok = OPS[p.op](values, p.value)
    k = _worst(values, ok, p.op)
    got = bool(values[k]) if isinstance(p.value, bool) else float(values[k])
    return Judged(p.text, bool(ok.all()), got, p.value, p.unit, case=str(label(rows[k])))


def _worst(x: np.ndarray, ok: np.ndarray, op: str) -> int:
    if op in ("<=", "<"):
        return int(np.argmax(x))
    if op in (">=", ">"):
        return int(np.argmin(x))
    return int(np.argmin(ok)) if not ok.all() else 0


def judge_series(p: Predicate, series: dict) -> Judged:
    """Every sample of the column in the window must hold; the worst one is what is shown."""
    if p.quantity not in series:
        return Judged(p.text, False, None, p.value, p.unit, why=f"no time series {p.quantity!r}")
    t = np.asarray(series["t_s"], dtype=float)
    x = np.asarray(series[p.quantity], dtype=float)
    x = np.abs(x) if p.absolute else x
    inside = (t >= p.window[0]) & (t <= p.window[1])
    if not inside.any():
        return Judged(p.text, False, None, p.value, p.unit, why=f"the run has no sample in t_s {p.window}")
    xs, ts = x[inside], t[inside]
    ok = OPS[p.op](xs, p.value)
    k = _worst(xs, ok, p.op)
    return Judged(p.text, bool(ok.all()), float(xs[k]), p.value, p.unit, at_t_s=float(ts[k]))
