"""``hil sweep-m``: the study's Fig. 10, minimum time-to-line-crossing against the MPC weight M."""

from __future__ import annotations

import argparse
import csv
import math
import shlex
import sys
from pathlib import Path

from controllers.mpc_paper import MpcPaperTuning
from hil.errors import ConfigError
from hil.runs.engine import SilCase, add_dask_argument, parse_dask, run_sil_cases
from hil.runs.folder import add_out_arguments, prepare_out, write_text
from hil.runs.plot import pyplot
from hil.runs.report import metrics_table
from hil.runs.runfolder import check_out_dir
from hil.scenario import load_scenario

DEFAULT_VALUES = "0,0.01,0.1,1,10"


def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "sweep-m",
        parents=[common],
        help="sweep the weighted MPC's parameter M (the study's Fig. 10)",
        description="Run mpc-paper once per value of M in eq. (34) and write DIR/sweep_m.csv, "
        "DIR/sweep_m.md and DIR/sweep_m.png (minimum time-to-line-crossing against M).",
    )
    p.add_argument("--scenario", default="paper-0.9-0.3", help="built-in name or TOML file (default: paper-0.9-0.3)")
    p.add_argument("--values", default=DEFAULT_VALUES, help=f"comma-separated M >= 0 (default: {DEFAULT_VALUES})")
    add_out_arguments(p, out_help="folder to write")
    add_dask_argument(p)
    p.set_defaults(func=run)


def parse_values(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError("--values", "values", "comma-separated numbers >= 0", text) from None
    if not values or any(not (v >= 0 and math.isfinite(v)) for v in values):
        raise ConfigError("--values", "values", "comma-separated numbers >= 0", text)
    return values


def sweep(scenario, values: list[float], dask: str | None = None) -> dict[float, dict]:
    """The metrics of one mpc-paper run per M, on the dask engine (``--dask``; default local).
    With the study's brakes (eq. 20): Fig. 10 is about rejecting the split's braking moment,
    which the rig's brakes do not leave (controllers/braking.py)."""
    cases = [SilCase(f"M={m:g}", scenario, "mpc-paper", {"tuning": MpcPaperTuning(weight_m=m), "study_brakes": True})
             for m in values]  # fmt: skip
    results = run_sil_cases(cases, dask=dask)
    return {m: results[f"M={m:g}"].metrics for m in values}


def run(args: argparse.Namespace) -> int:
    values = parse_values(args.values)
    parse_dask(args.dask)
    check_out_dir(args.out)
    scenario = load_scenario(args.scenario)
    prepare_out(args, "hil sweep-m " + shlex.join(sys.argv[2:]))
    rows = sweep(scenario, values, args.dask)
    out = Path(args.out)
    keys = ("min_tlc_s", "max_abs_lateral_m", "rms_lateral_m", "max_abs_heading_deg", "max_abs_yaw_moment_Nm", "left_runway")
    with open(out / "sweep_m.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["M", *keys])
        for m, met in rows.items():
            w.writerow([m, *(met[k] for k in keys)])
    table = metrics_table({f"{m:g}": met for m, met in rows.items()}, first_header="M")
    write_text(f"# {scenario.name}: mpc-paper, minimum TLC against M\n\n{table}", out / "sweep_m.md")
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    xs = list(range(len(values)))
    ax.plot(xs, [rows[m]["min_tlc_s"] or 0.0 for m in values], "o-")
    ax.set_xticks(xs, [f"{m:g}" for m in values])
    ax.set(xlabel="M (eq. 34)", ylabel="minimum TLC [s]", title=f"{scenario.name}: mpc-paper, Fig. 10")
    ax.grid(alpha=0.3)
    fig.savefig(out / "sweep_m.png", dpi=100)
    plt.close(fig)
    best = max(values, key=lambda m: rows[m]["min_tlc_s"] or 0.0)
    print(table, end="")
    print(f"largest minimum TLC at M = {best:g}; files in {out}")
    return 0
