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
