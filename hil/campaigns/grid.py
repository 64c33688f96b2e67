"""Run a campaign's SIL cases on the dask engine (``hil.campaigns.engine``), resumably; then its
table, plots and summary.

Resume: each finished case is written atomically to ``DIR/cases/<case_id>.json`` as it
completes, by this (client) process, so killing the campaign loses at most the running cases;
cases whose file is already there are not submitted again. A case whose ``run_sil`` raises is
recorded with ``status = "error"`` and its error, and the campaign goes on.
"""

from __future__ import annotations

import csv
import json
import math
import traceback
from dataclasses import dataclass
from pathlib import Path

from hil.artefacts.folder import replace_with, write_json, write_text
from hil.artefacts.tables import markdown_table, point_cells
from hil.campaigns.engine import run_on_dask
from hil.config.campaign import Campaign, Case
from hil.errors import ConfigError
from plant.jit import code_fingerprint

CASES = "cases"
STATE = "campaign.json"  # the campaign's fingerprint and cases; its presence makes a campaign folder
# Metrics that measure this machine, not the closed loop: equal runs differ in them.
TIMING_METRICS = ("wall_time_s", "realtime_factor", "solve_time_p50_us", "solve_time_p99_us", "solve_time_max_us")


@dataclass(frozen=True)
class SweepReport:
    total: int
    ran: int  # submitted and finished in this invocation
    reused: int  # already in DIR/cases
    errors: int  # cases whose run raised (this invocation's and reused ones)
    rows: tuple[dict, ...]


def run_case(case: Case) -> dict:
    """On a worker: the case's closed loop, as a JSON-ready record. Never raises for a failing
    run: the error is the result, so one bad case cannot stop an envelope of hundreds."""
    from hil.sil.loop import run_sil

    record = {"case_id": case.case_id, "controller": case.controller, "point": case.point, "sample": case.sample,
              "params": dict(case.params)}  # fmt: skip
    try:
        if case.controller == "oracle":  # hil sweep --oracle (hil.campaigns.limit)
            from hil.campaigns.limit import run_oracle_case

            metrics = run_oracle_case(case)
        else:
            metrics = run_sil(case.scenario, case.controller).metrics
        record.update(status="ok", error=None, metrics=_plain(metrics))
    except Exception as exc:  # noqa: BLE001 - recorded with its traceback's last line
        tb = traceback.format_exception_only(type(exc), exc)[-1].strip()
        record.update(status="error", error=tb, metrics={})
    return record


def _plain(metrics: dict) -> dict:
    # numpy scalars and non-finite floats are not JSON; None keeps "no value" distinct from 0
    out = {}
    for k, v in metrics.items():
        if hasattr(v, "item"):
            v = v.item()
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        out[k] = v
    return out


def _describe(case: Case, record: dict) -> tuple[str, bool]:
    if record["status"] != "ok":
        return f"{case.case_id} {case.controller}: {record['error']}", True
    m = record["metrics"]
    y = "-" if m.get("max_abs_lateral_m") is None else f"{m['max_abs_lateral_m']:.2f}"
    said = f"{m['oracle_verdict']} ({m.get('oracle_status')}), " if "oracle_verdict" in m else ""
    return f"{case.case_id} {case.controller}: {said}{m.get('end_reason')}, max |y| {y} m", False


def open_campaign_folder(out: Path, campaign: Campaign, *, force: bool, command: str) -> bool:
    """Make ``out`` this campaign's folder; True when it resumes one. A campaign folder (it has
    ``campaign.json``) is resumed if its fingerprint matches, refused with one line if not (with
    ``--force`` its cases are dropped); any other folder goes through ``folder.prepare``."""
    from hil.artefacts.folder import lock, new_run_id, prepare

    state = out / STATE
    run_id = new_run_id()
    out.mkdir(parents=True, exist_ok=True)
    lock(out, run_id=run_id, command=command)  # before its state is read: a running campaign may be writing it
    if state.exists():
        try:
            old = json.loads(state.read_text())
        except ValueError:
            old = {}
        same = old.get("fingerprint") == campaign.fingerprint
        if same and old.get("code") == code_fingerprint():
            return True
        if not force:
            # the same campaign run by other plant or controller code: resuming would mix two
            # versions' results in one table
            held = (f"{out} (holds this campaign's cases from other plant/controller code: {old.get('code')}, now "
                    f"{code_fingerprint()})") if same else f"{out} (holds a different campaign)"  # fmt: skip
            raise ConfigError("--out", "out", f"a folder of the same campaign and code to resume ({campaign.source}), "
                              "a new one, or --force to start this campaign over in it", held)  # fmt: skip
        import shutil

        shutil.rmtree(out / CASES, ignore_errors=True)
        state.unlink()
    prepare(out, run_id=run_id, command=command, force=force)
    return False


def run_campaign(campaign: Campaign, out: Path, *, dask: str | None, quiet: bool = False) -> SweepReport:
    cases_dir = out / CASES
    cases_dir.mkdir(parents=True, exist_ok=True)
    write_json({"fingerprint": campaign.fingerprint, "code": code_fingerprint(), "source": campaign.source,
                "cases": [c.case_id for c in campaign.cases]}, out / STATE)  # fmt: skip
    done: dict[str, dict] = {}
    for c in campaign.cases:
        f = cases_dir / f"{c.case_id}.json"
        if f.exists():
            try:
                done[c.case_id] = json.loads(f.read_text())
            except ValueError:
                pass  # cannot be half-written (atomic), but a hand-edited file is simply run again
    todo = [c for c in campaign.cases if c.case_id not in done]
    reused = len(done)
    errors = sum(r["status"] != "ok" for r in done.values())

    def keep(case: Case, record: dict) -> None:  # on disk the moment it is back: a kill loses only running cases
        write_json(record, cases_dir / f"{case.case_id}.json")
        done[case.case_id] = record

    records = run_on_dask(run_case, todo, dask=dask, describe=_describe, key=lambda c: f"case-{c.case_id}",
                          on_result=keep, quiet=quiet, reused=reused, failed=errors)  # fmt: skip
    errors += sum(r["status"] != "ok" for r in records)
    rows = tuple(_row(campaign, c, done[c.case_id]) for c in campaign.cases)
    return SweepReport(len(campaign.cases), len(todo), reused, errors, rows)


def _row(campaign: Campaign, case: Case, record: dict) -> dict:
    row = {"case_id": case.case_id, "controller": case.controller, "point": case.point, "sample": case.sample}
    row.update(dict(case.params))
    row.update(dict(campaign.fixed))
    metrics = dict(record.get("metrics", {}))
    # the run's own status (completed, controller_error) beside the case's (ok: it ran; error: it raised)
    row["run_status"] = metrics.pop("status", None)
    # a table cell holds a scalar: a per-name count (commands_limited) as its JSON text
    row.update({k: json.dumps(v, sort_keys=True) if isinstance(v, dict) else v for k, v in metrics.items()})
    row["status"] = record["status"]
    row["error"] = record["error"]
    row["controller"] = case.controller  # the metrics carry it too; the case's name is the one
    return row


def columns(rows) -> list[str]:
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    return cols


def write_table(rows, out: Path) -> tuple[Path, Path]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = columns(rows)
    data = {c: [r.get(c) for r in rows] for c in cols}
    # a column that is all None (no failures: "error") is typed string, not null, for readers
    table = pa.table({c: pa.array(v, type=pa.string() if all(x is None for x in v) else None) for c, v in data.items()})
    parquet = replace_with(out / "results.parquet", lambda p: pq.write_table(table, p))

    def write_csv(p: Path) -> None:
        with open(p, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            for r in rows:
                w.writerow(["" if r.get(c) is None else r.get(c) for c in cols])

    return parquet, replace_with(out / "results.csv", write_csv)


def outcome(row: dict) -> str:
    if row["status"] != "ok":
        return "error"
    return "left" if row.get("left_runway") else "kept"


def write_plots(campaign: Campaign, rows, out: Path) -> list[Path]:
    from hil.artefacts.plot import pyplot

    plt = pyplot()
    written = []
    ctrls = campaign.controllers
    keys = campaign.grid_keys
    if keys:
        # the map's axes: the grid's first two keys, each value it takes (a zipped axis, as the
        # envelope's mu pairs, maps its two keys; a cell no case has is left blank)
        gx = (keys[0], campaign.grid_values(keys[0]))
        gy = (keys[1], campaign.grid_values(keys[1])) if len(keys) > 1 else (None, (None,))
        for metric, label, fname in (("max_abs_lateral_m", "max |y| [m] (worst sample)", "max_abs_lateral.png"),
                                     ("left_runway", "runway exit share", "exit_share.png")):  # fmt: skip
            fig, axes = plt.subplots(1, len(ctrls), figsize=(4.2 * len(ctrls) + 1, 3.8), squeeze=False,
                                     constrained_layout=True)  # fmt: skip
            vmax = 1.0 if metric == "left_runway" else max(
                [r[metric] for r in rows if r.get(metric) is not None] or [1.0])
            for ax, ctrl in zip(axes[0], ctrls, strict=False):
                grid = [[_cell(rows, ctrl, gx[0], xv, gy[0], yv, metric) for xv in gx[1]] for yv in gy[1]]
                shown = [[math.nan if v is None else v for v in line] for line in grid]  # no case: blank
                im = ax.imshow(shown, origin="lower", aspect="auto", vmin=0.0, vmax=vmax,
                               cmap="Reds" if metric == "left_runway" else "viridis")  # fmt: skip
                ax.set_xticks(range(len(gx[1])), [f"{v:g}" if isinstance(v, float) else str(v) for v in gx[1]])
                ax.set_xlabel(gx[0])
                if gy[0] is not None:
                    ax.set_yticks(range(len(gy[1])), [f"{v:g}" if isinstance(v, float) else str(v) for v in gy[1]])
                    ax.set_ylabel(gy[0])
                else:
                    ax.set_yticks([])
                for j, line in enumerate(grid):
                    for i, v in enumerate(line):
                        ax.text(i, j, "-" if v is None else f"{v:.2g}", ha="center", va="center", fontsize=8,
                                color="w" if v is not None and v < 0.6 * vmax else "k")  # fmt: skip
                ax.set_title(ctrl)
            fig.colorbar(im, ax=axes[0].tolist(), label=label)
            fig.suptitle(f"{campaign.name}: {label}")
            written.append(replace_with(out / fname, lambda p, fig=fig: fig.savefig(p, dpi=90, format="png")))
            plt.close(fig)
    others = keys[2:] + campaign.mc_keys
    if others:
        fig, axes = plt.subplots(1, len(others), figsize=(4.5 * len(others), 3.5), squeeze=False,
                                 constrained_layout=True)  # fmt: skip
        for ax, key in zip(axes[0], others, strict=False):
            for ctrl in ctrls:
                xs, ys = _share_by(rows, ctrl, key, binned=key in campaign.mc_keys)
                ax.plot(xs, ys, marker="o", label=ctrl)
            ax.set_xlabel(key + (" (binned)" if key in campaign.mc_keys else ""))
            ax.set_ylabel("runway exit share")
            ax.set_ylim(-0.05, 1.05)
            ax.legend(fontsize=8)
        fig.suptitle(f"{campaign.name}: exit share against the other axes")
        written.append(replace_with(out / "exit_share_by_axis.png", lambda p: fig.savefig(p, dpi=90, format="png")))
        plt.close(fig)
    return written


def _cell(rows, ctrl, kx, xv, ky, yv, metric):
    sel = [r for r in rows if r["controller"] == ctrl and r.get(kx) == xv and (ky is None or r.get(ky) == yv)
           and r["status"] == "ok"]  # fmt: skip
    if not sel:
        return None
    if metric == "left_runway":
        return sum(bool(r["left_runway"]) for r in sel) / len(sel)
    return max(r[metric] for r in sel)


def _share_by(rows, ctrl, key, *, binned: bool):
    sel = [r for r in rows if r["controller"] == ctrl and r["status"] == "ok"]
    if not binned:
        values = sorted({r[key] for r in sel})
        return values, [sum(bool(r["left_runway"]) for r in sel if r[key] == v) / max(1, sum(r[key] == v for r in sel))
                        for v in values]  # fmt: skip
    vals = [r[key] for r in sel]
    if not vals:
        return [], []
    lo, hi = min(vals), max(vals)
    nb = max(1, min(8, len(vals) // 4))  # about four cases a bin at least, or the share is noise
    width = (hi - lo) / nb or 1.0
    xs, ys = [], []
    for b in range(nb):
        inside = [r for r in sel if min(int((r[key] - lo) / width), nb - 1) == b]
        if inside:
            xs.append(lo + (b + 0.5) * width)
            ys.append(sum(bool(r["left_runway"]) for r in inside) / len(inside))
    return xs, ys


def summary(campaign: Campaign, rows, *, max_listed: int = 40) -> str:
    n_points = len({(r["point"], r["sample"]) for r in rows})
    lines = [f"# Campaign {campaign.name}", "",
             f"Base `{campaign.base}`; {n_points} envelope points "
             f"({math.prod(len(v) for _, v in campaign.grid)} grid points x {max(campaign.samples, 1)} samples), "
             f"{len(campaign.controllers)} controllers, {len(rows)} cases.", ""]  # fmt: skip
    if campaign.grid:
        lines.append("Grid: " + "; ".join(f"`{k}` = {list(v)}" for k, v in campaign.grid) + ".")
    if campaign.distributions:
        lines.append(f"Monte-Carlo (seed {campaign.seed}): " + "; ".join(
            f"`{k}` {d.kind}({d.a:g}, {d.b:g})" for k, d in campaign.distributions) + ".")
    if campaign.fixed:
        lines.append("Fixed: " + "; ".join(f"`{k}` = {v}" for k, v in campaign.fixed) + ".")
    lines += ["", "## Ranking: share of the envelope on which the runway is kept", ""]
    stats = []
    for ctrl in campaign.controllers:
        mine = [r for r in rows if r["controller"] == ctrl]
        o = [outcome(r) for r in mine]
        ys = [r["max_abs_lateral_m"] for r in mine if r["status"] == "ok" and r.get("max_abs_lateral_m") is not None]
        stats.append((o.count("kept") / max(1, len(mine)), ctrl, o.count("kept"), o.count("left"), o.count("error"), len(mine),
                      max(ys) if ys else None))  # fmt: skip
    stats.sort(key=lambda s: (-s[0], s[6] if s[6] is not None else math.inf))
    ranking = [[rank, ctrl, f"{share:.1%} ({kept}/{n})", left, err, "-" if worst is None else f"{worst:.2f}"]
               for rank, (share, ctrl, kept, left, err, n, worst) in enumerate(stats, 1)]  # fmt: skip
    lines += markdown_table(("rank", "controller", "kept", "left the runway", "errors", "worst max abs y [m]"),
                            ranking).splitlines()  # fmt: skip
    by_point: dict[tuple, list[dict]] = {}
    for r in rows:
        by_point.setdefault((r["point"], r["sample"]), []).append(r)
    split = [(k, v) for k, v in by_point.items()
             if any(outcome(r) == "kept" for r in v) and any(outcome(r) != "kept" for r in v)]  # fmt: skip
    lines += ["", f"## Where a controller fails that another survives ({len(split)} of {n_points} points)", ""]
    if not split:
        lines.append("None: at every point the controllers all kept the runway, or all failed.")
    else:
        keys = campaign.grid_keys + campaign.mc_keys
        table = []
        for _, v in split[:max_listed]:
            fails = ", ".join(f"{r['controller']} ({_failed_how(r)})" for r in v if outcome(r) != "kept")
            kept = ", ".join(f"{r['controller']} ({r['max_abs_lateral_m']:.2f} m)" for r in v if outcome(r) == "kept")
            table.append([*point_cells(v[0], keys), fails, kept])
        lines += markdown_table([f"`{k}`" for k in keys] + ["fails", "survives"], table).splitlines()
        if len(split) > max_listed:
            lines.append(f"\n... and {len(split) - max_listed} more (results.csv has every case).")
    d = dominance(rows)
    if d is not None:
        lines += [""] + dominance_lines(d, campaign.grid_keys + campaign.mc_keys, max_listed=max_listed)
    errs = [r for r in rows if r["status"] != "ok"]
    if errs:
        lines += ["", f"## Errors ({len(errs)})", ""] + [f"- `{r['case_id']}` {r['controller']}: {r['error']}"
                                                         for r in errs[:max_listed]]  # fmt: skip
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Dominance:
    """Does ``controller`` keep the runway wherever any other does (rule 1), and, where all
    keep it, come within ``margin_m`` of the best other's max |y| on at least ``share`` of
    those points (rule 2)?"""

    controller: str
    margin_m: float
    share: float
    points: int  # envelope points where it and at least one other ran
    lost: tuple  # rule 1 broken: (point rows) where it left and another kept
    all_kept: int  # points where every controller kept the runway
    worse: tuple  # rule 2: (point rows) where all kept and it was more than margin_m worse

    @property
    def worse_share(self) -> float:
        return len(self.worse) / self.all_kept if self.all_kept else 0.0

    @property
    def broken(self) -> int:
        """Points that break a rule: every rule-1 loss, and the rule-2 excess over the share."""
        allowed = math.floor((1.0 - self.share) * self.all_kept + 1e-9)
        return len(self.lost) + max(0, len(self.worse) - allowed)


def dominance(rows, controller: str = "mpc", *, margin_m: float = 0.1, share: float = 0.95) -> Dominance | None:
    """The envelope check of ``controller`` against every other controller of the campaign;
    None when the campaign has no other controller or not this one."""
    by_point: dict[tuple, dict[str, dict]] = {}
    for r in rows:
        if r["status"] == "ok":
            by_point.setdefault((r["point"], r["sample"]), {})[r["controller"]] = r
    lost, worse, all_kept, points = [], [], 0, 0
    for group in by_point.values():
        mine, others = group.get(controller), [r for c, r in group.items() if c != controller]
        if mine is None or not others:
            continue
        points += 1
        if mine["left_runway"]:
            if any(not r["left_runway"] for r in others):
                lost.append(group)
        elif all(not r["left_runway"] for r in others):
            all_kept += 1
            best = min(r["max_abs_lateral_m"] for r in others)
            if mine["max_abs_lateral_m"] > best + margin_m:
                worse.append(group)
    if not points:
        return None
    return Dominance(controller, margin_m, share, points, tuple(lost), all_kept, tuple(worse))


def dominance_lines(d: Dominance, keys: list[str], *, max_listed: int = 40) -> list[str]:
    lines = [f"## `{d.controller}` against the others ({d.points} points)", "",
             f"- Rule 1, keeps the runway wherever another controller does: broken at {len(d.lost)} point{'' if len(d.lost) == 1 else 's'}.",
             f"- Rule 2, where all keep it, max |y| within {d.margin_m:g} m of the best other's on at least "
             f"{d.share:.0%}: {d.all_kept - len(d.worse)} of {d.all_kept} points ({1 - d.worse_share:.1%}).",
             f"- Points breaking either rule: **{d.broken}** (target 0).", ""]  # fmt: skip
    listed = [("rule 1", g) for g in d.lost] + [("rule 2", g) for g in d.worse]
    if listed:
        table = []
        for rule, g in listed[:max_listed]:
            others = ", ".join(f"{c} {_y_text(r)}" for c, r in g.items() if c != d.controller)
            table.append([rule, *point_cells(next(iter(g.values())), keys), _y_text(g[d.controller]), others])
        head = ["rule", *(f"`{k}`" for k in keys), f"{d.controller} max abs y", "the others"]
        lines += markdown_table(head, table).splitlines()
        if len(listed) > max_listed:
            lines.append(f"\n... and {len(listed) - max_listed} more.")
    return lines


def _y_text(row: dict) -> str:
    y = f"{row['max_abs_lateral_m']:.2f} m"
    return f"{y} (left)" if row["left_runway"] else y


def _failed_how(row: dict) -> str:
    return "error" if outcome(row) == "error" else f"{row['max_abs_lateral_m']:.1f} m"


def write_outputs(campaign: Campaign, report: SweepReport, out: Path) -> dict[str, Path]:
    from hil.campaigns import limit

    rows, oracle = limit.split(report.rows)  # the oracle's cases (--oracle) are no controller's
    extra = []
    if oracle:
        limit.annotate(rows, oracle)
        extra = limit.section(campaign, rows, oracle, campaign.grid_keys + campaign.mc_keys)
    parquet, csv_path = write_table(report.rows, out)
    plots = write_plots(campaign, rows, out)
    md = write_text(summary(campaign, rows) + "\n".join(extra) + ("\n" if extra else ""), out / "summary.md")
    return {"parquet": parquet, "csv": csv_path, "summary": md, **{p.stem: p for p in plots}}
