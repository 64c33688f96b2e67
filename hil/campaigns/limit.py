"""The envelope against the physical limit: ``hil sweep CAMPAIGN --oracle``.

One more case a point, run by ``hil oracle``'s solver instead of a controller (its id from the
point's physics and the iteration limit alone, so a campaign's oracle answers are reused
whatever its controllers, and the same command resumes); beside the campaign's tables, each
controller row gets the point's verdict and its gap to the oracle's least max |y|, and
summary.md a section: the points by verdict, each controller's gap (median, 90th percentile,
worst), ``mpc`` against ``MPC_WITHIN``, and a reason for every point no controller keeps.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math

import numpy as np

from hil.artefacts.tables import markdown_table, point_cells
from hil.config.campaign import Campaign, Case

ORACLE = "oracle"  # the controller name of the oracle's cases
MAX_ITER = 150  # IPOPT's limit a point: the straight stops solve in 4-26 iterations, the hard ones are not_converged either way
VERDICTS = ("keepable", "not_keepable", "not_converged")
MPC_ABS_M, MPC_REL, MPC_SHARE = 0.3, 0.25, 0.9  # issue 21: mpc within max(0.3 m, 25 %) of the oracle on 90 % of the points


def with_oracle(campaign: Campaign, max_iter: int = MAX_ITER) -> Campaign:
    """``campaign`` with one oracle case for each of its points."""
    points: dict[tuple, Case] = {}
    for c in campaign.cases:
        if (c.point, c.sample) not in points:
            digest = hashlib.sha256(f"{c.physics}|{ORACLE}|max_iter={max_iter}".encode()).hexdigest()[:16]
            points[(c.point, c.sample)] = dataclasses.replace(c, case_id=digest, controller=ORACLE, options=(("max_iter", max_iter),))
    return dataclasses.replace(campaign, cases=campaign.cases + tuple(points.values()))


def run_oracle_case(case: Case) -> dict:
    """On a worker: the oracle's answer at the case's point, its metrics (as a controller's)."""
    from hil.oracle.problem import OracleOptions
    from hil.oracle.witness import solve_and_witness

    result, _ = solve_and_witness(case.scenario, OracleOptions(**dict(case.options)))
    return result.metrics


def split(rows) -> tuple[list[dict], dict[tuple, dict]]:
    """The controllers' rows, and the oracle's row by point."""
    oracle = {(r["point"], r["sample"]): r for r in rows if r["controller"] == ORACLE}
    return [r for r in rows if r["controller"] != ORACLE], oracle


def verdict(row: dict | None) -> str:
    if row is None:
        return "not run"
    return (row.get("oracle_verdict") or "error") if row["status"] == "ok" else "error"


def annotate(rows: list[dict], oracle: dict[tuple, dict]) -> None:
    """Each controller row gets its point's ``oracle_verdict`` and, where the oracle keeps the
    runway, ``oracle_gap_m``: its max |y| less the oracle's."""
    for r in rows:
        o = oracle.get((r["point"], r["sample"]))
        r["oracle_verdict"] = verdict(o)
        keep = o is not None and r["oracle_verdict"] == "keepable" and r["status"] == "ok"
        r["oracle_gap_m"] = r["max_abs_lateral_m"] - o["max_abs_lateral_m"] if keep else None


def within(gap_m: float, oracle_m: float) -> bool:
    return gap_m <= max(MPC_ABS_M, MPC_REL * oracle_m)


def section(campaign: Campaign, rows: list[dict], oracle: dict[tuple, dict], keys: list[str], *, max_listed: int = 40) -> list[str]:
    """summary.md's section on the limit (``rows`` annotated)."""
    ctrls = campaign.controllers
    by_point: dict[tuple, list[dict]] = {}
    for r in rows:
        by_point.setdefault((r["point"], r["sample"]), []).append(r)
    lines = ["", f"## The envelope against the limit (`hil sweep --oracle`, {len(oracle)} of {len(by_point)} points solved)", ""]
    table = []
    for v in (*VERDICTS, "error", "not run"):
        pts = [k for k in by_point if verdict(oracle.get(k)) == v]
        if pts:
            kept = [sum(r["controller"] == c and r["status"] == "ok" and not r["left_runway"] for k in pts for r in by_point[k])
                    for c in ctrls]  # fmt: skip
            table.append([f"`{v}`", len(pts), *kept])
    lines += markdown_table(("oracle's verdict", "points", *(f"kept by {c}" for c in ctrls)), table).splitlines()
    lines += ["", "Gap to the oracle's least max |y| where it keeps the runway (controller's max |y| less the oracle's):", ""]
    gaps = []
    for c in ctrls:
        g = [r["oracle_gap_m"] for r in rows if r["controller"] == c and r["oracle_gap_m"] is not None]
        gaps.append([c, len(g), *(("-",) * 3 if not g else (f"{np.median(g):.3f}", f"{np.percentile(g, 90):.3f}", f"{max(g):.3f}"))])
    lines += markdown_table(("controller", "points", "median [m]", "90th percentile [m]", "worst [m]"), gaps).splitlines()
    if "mpc" in ctrls:
        lines += [""] + _mpc_lines(rows, oracle, keys, max_listed)
    lines += [""] + _unkept_lines(by_point, oracle, keys, max_listed)
    return lines


def _mpc_lines(rows, oracle, keys, max_listed) -> list[str]:
    mine = [r for r in rows if r["controller"] == "mpc" and r["oracle_gap_m"] is not None]
    lost = [r for r in mine if r["left_runway"]]
    far = [r for r in mine if not r["left_runway"] and not within(r["oracle_gap_m"], oracle[(r["point"], r["sample"])]["max_abs_lateral_m"])]
    ok = len(mine) - len(lost) - len(far)
    share = ok / len(mine) if mine else math.nan
    lines = [f"`mpc` to the limit, over the {len(mine)} point{'' if len(mine) == 1 else 's'} the oracle keeps:",
             f"- keeps the runway wherever the oracle does: lost at {len(lost)} point{'' if len(lost) == 1 else 's'} (target 0);",
             f"- max |y| within max({MPC_ABS_M:g} m, {MPC_REL:.0%}) of the oracle's: {ok} of {len(mine)} ({share:.1%}; "
             f"target {MPC_SHARE:.0%}).", ""]  # fmt: skip
    listed = [("lost", r) for r in lost] + [("far", r) for r in far]
    if listed:
        table = [[why, *point_cells(r, keys), f"{r['max_abs_lateral_m']:.2f}", f"{oracle[(r['point'], r['sample'])]['max_abs_lateral_m']:.3f}",
                  r.get("end_reason", "")] for why, r in listed[:max_listed]]  # fmt: skip
        lines += markdown_table(("", *(f"`{k}`" for k in keys), "mpc max abs y [m]", "oracle [m]", "mpc's end"), table).splitlines()
    return lines


def _unkept_lines(by_point, oracle, keys, max_listed) -> list[str]:
    unkept = [(k, v) for k, v in by_point.items() if all(r["left_runway"] or r["status"] != "ok" for r in v)]
    lines = [f"Points no controller keeps ({len(unkept)}), each with its reason:", ""]
    reason = {"keepable": "a controller's failure: the oracle keeps it", "not_keepable": "not keepable (the oracle)",
              "not_converged": "unknown: the oracle did not converge", "error": "unknown: the oracle's case failed",
              "not run": "unknown: no oracle case"}  # fmt: skip
    table = []
    for k, v in unkept[:max_listed]:
        o = oracle.get(k)
        said = verdict(o)
        detail = "" if o is None or o["status"] != "ok" else f" ({o.get('oracle_status')}, max |y| {o['max_abs_lateral_m']:.2f} m)"
        table.append([*point_cells(v[0], keys), reason[said] + detail])
    if table:
        lines += markdown_table((*(f"`{k}`" for k in keys), "reason"), table).splitlines()
    else:
        lines.append("None: at every point at least one controller keeps the runway.")
    if len(unkept) > max_listed:
        lines.append(f"\n... and {len(unkept) - max_listed} more.")
    return lines


