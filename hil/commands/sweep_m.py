"""``hil sweep-m``: the study's Fig. 10, minimum time-to-line-crossing against the MPC weight M."""

from __future__ import annotations

import argparse
import math
import shlex
from pathlib import Path

from hil.artefacts.folder import check_writable
from hil.campaigns.engine import parse_dask
from hil.campaigns.mweight import sweep, write_sweep
from hil.commands._args import add_dask_argument, add_out_arguments, prepare_out
from hil.config.scenario import load_scenario
from hil.errors import ConfigError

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


def run(args: argparse.Namespace) -> int:
    values = parse_values(args.values)
    parse_dask(args.dask)
    check_writable(args.out)
    scenario = load_scenario(args.scenario)
    prepare_out(args, shlex.join(["hil", *args.argv]))
    rows = sweep(scenario, values, args.dask)
    table = write_sweep(Path(args.out), scenario, rows)
    best = max(values, key=lambda m: rows[m]["min_tlc_s"] or 0.0)
    print(table, end="")
    print(f"largest minimum TLC at M = {best:g}; files in {args.out}")
    return 0
