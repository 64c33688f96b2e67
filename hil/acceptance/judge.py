"""A check's predicates against what its run gave: each a measured value, its limit and unit,
and whether it held."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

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

    def line(self) -> str:
        """'max_abs_lateral_m = 4.213 m, limit <= 3 m' (what a failure message says)."""
        if self.why:
            return f"{self.predicate}: {self.why}"
        if self.measured is None:
            return f"{self.predicate}: {'ok' if self.passed else 'not met'}"
        got = _show(self.measured)
        where = f" at t = {self.at_t_s:.2f} s" if self.at_t_s is not None else ""
        op = self.predicate.split()[1] if len(self.predicate.split()) > 1 else ""
        unit = f" {self.unit}" if self.unit else ""
        return f"{self.predicate.split()[0]} = {got}{unit}{where}, limit {op} {_show(self.limit)}{unit}"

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


def judge_bus(messages: tuple[str, ...], log_path, dbc, signal_map, mode: str) -> list[Judged]:
    """``hil check``'s judgement of each named message (``all``: every one the DBC has) on the
    run's bus.log. In lockstep the frames follow the plant's pace, not the clock: only their
    protection (CRC, DLC, counter, decode and range) is judged there."""
    import can

    from hil.bus.codec import load_codec
    from hil.bus.health import BusCheck, CheckConfig

    codec = load_codec(dbc, signal_map)
    with can.LogReader(str(log_path)) as reader:
        frames = list(reader)
    # the run from its first period on: before it, the nodes' start-up announcements, whose
    # counters lockstep restarts at period 0 (docs/nodes.md, start-up)
    first = codec.frame_id("WHEEL_SPEEDS")
    start = next((i for i, f in enumerate(frames) if f.arbitration_id == first), len(frames))
    frames = frames[start:]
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
    if p.op in ("<=", "<"):
        k = int(np.argmax(xs))
    elif p.op in (">=", ">"):
        k = int(np.argmin(xs))
    else:
        k = int(np.argmin(ok)) if not ok.all() else 0
    return Judged(p.text, bool(ok.all()), float(xs[k]), p.value, p.unit, at_t_s=float(ts[k]))
