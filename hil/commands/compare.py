"""``hil compare``: several controllers on one scenario, one figure and one table."""

from __future__ import annotations

import argparse
import math
import shlex
from pathlib import Path

from hil.artefacts.folder import check_writable, prepare, write_json, write_text
from hil.artefacts.plot import plot_runs
from hil.artefacts.tables import metrics_table
from hil.campaigns.engine import SilCase, parse_dask, run_sil_cases
from hil.commands._args import CONTROLLER_FORMS, add_dask_argument, add_out_arguments, controller_list, prepare_out
from hil.config.scenario import load_scenario
from hil.kernels.warm import ensure_warm
from hil.sil.outputs import write_run

DEFAULT = "none,pilot,lqr,mpc-paper,mpc"


def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "compare",
        parents=[common],
        help="run several controllers on one scenario and compare them",
        description="Run each controller's closed loop (in parallel on dask: --dask, by default a local "
        "cluster of one worker process per core), then write DIR/compare.png (the study's Fig. 11 "
        "panels, one line per controller), DIR/compare.md (a metrics table), DIR/metrics.json, "
        "and DIR/<controller>/ run folders.",
    )
    p.add_argument("--scenario", default="paper-0.9-0.3", help="built-in name or TOML file (default: paper-0.9-0.3)")
    p.add_argument("--controllers", default=DEFAULT, help=f"comma-separated, each {CONTROLLER_FORMS} (default: {DEFAULT})")
    p.add_argument("--study-brakes", action="store_true",
                   help="every controller on the study's eq. (20) brakes, as the study compared them (default: "
                        "none and pilot on them, lqr, mpc-paper and mpc on the rig's, which deliver Mt*)")  # fmt: skip
    p.add_argument("--oracle", metavar="DIR", default=None,
                   help="also the oracle's answer in DIR (hil oracle --out DIR on the same scenario): its line in every "
                        "panel, its row in the table and the recording, and each controller's gap to its max |y|")  # fmt: skip
    add_out_arguments(p, out_help="folder to write")
    add_dask_argument(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    specs = controller_list(args.controllers)
    parse_dask(args.dask)
    check_writable(args.out)
    scenario = load_scenario(args.scenario)
    oracle = oracle_run(args.oracle, scenario) if args.oracle else None
    ensure_warm()  # a first run on these sources compiles before it starts, and says so
    run_id = prepare_out(args, shlex.join(["hil", *args.argv]))
    study = {"study_brakes": True} if args.study_brakes else {}
    results = run_sil_cases([SilCase(s.name, scenario, s.spec, study if s.spec not in ("none", "pilot") and s.builtin else {},
                                     diagnostics=True) for s in specs], dask=args.dask)  # fmt: skip
    out = Path(args.out)
    for name, res in results.items():
        sub = prepare(out / name, run_id=run_id, command=f"part of hil compare {run_id}")
        write_run(res, sub, run_id=run_id, plot=False, record=False)  # one recording holds them all
    gaps = ""
    if oracle is not None:  # its folder stays where it is; here it is one more line and row
        gaps = oracle_gaps(oracle.metrics, {n: r.metrics for n, r in results.items()})
        results = {**results, "oracle": oracle}
    from hil.recording.runs import write_compare

    recording = write_compare(list(results.values()), out, recording_id=run_id)
    table = metrics_table({n: r.metrics for n, r in results.items()})
    write_text(f"# {scenario.name}\n\n{table}{gaps}", out / "compare.md")
    write_json({n: r.metrics for n, r in results.items()}, out / "metrics.json", run_id)
    plot_runs(
        [(n, r.series) for n, r in results.items()],
        runway_width_m=scenario.plant.runway.width_m,
        rudder_limit_deg=math.degrees(scenario.plant.aircraft.rudder.angle_limit_rad),
        title=f"{scenario.name}: {', '.join(s.name for s in specs)}",
        path=out / "compare.png",
    )
    print(f"{scenario.name}: {len(specs)} controllers -> {out}")
    print(table + gaps, end="")
    print(f"figure: {out / 'compare.png'}\ntable:  {out / 'compare.md'}\nrecording: {recording}")
    return 0


def oracle_run(folder: str, scenario):
    """The run folder ``hil oracle`` wrote in ``folder``, as a run of ``scenario``; ConfigError
    (``--oracle``) if it is none, or is another scenario's."""
    import json

    from hil.artefacts.folder import read_timeseries
    from hil.errors import ConfigError, Said
    from hil.sil.loop import RunResult

    path = Path(folder)
    try:
        metrics = json.loads((path / "metrics.json").read_text())
        series = read_timeseries(path / "timeseries.csv")
    except (OSError, ValueError) as exc:
        raise ConfigError("--oracle", "oracle", f"a hil oracle run folder ({path})", Said(str(exc).splitlines()[0])) from None
    if "oracle_verdict" not in metrics:
        raise ConfigError("--oracle", "oracle", f"a hil oracle run folder ({path})", Said("metrics.json has no oracle_verdict"))
    if metrics.get("scenario") != scenario.name:
        raise ConfigError("--oracle", "oracle", f"the oracle of scenario {scenario.name!r}", Said(f"{path} is {metrics.get('scenario')!r}'s"))
    return RunResult(scenario=scenario, controller="oracle", series=series, metrics=metrics, end_reason=metrics.get("end_reason", ""))


def oracle_gaps(oracle: dict, runs: dict) -> str:
    """Each controller's max |y| against the oracle's, as the lines under the table."""
    best = oracle["max_abs_lateral_m"]
    lines = [f"\nThe oracle: {oracle['oracle_verdict']} ({oracle['oracle_status']}), least max |y| {best:.3f} m. "
             "Each controller's max |y| beyond it:\n"]  # fmt: skip
    for name, m in runs.items():
        left = " (left the runway)" if m.get("left_runway") else ""
        lines.append(f"- {name}: {m['max_abs_lateral_m']:.3f} m, {m['max_abs_lateral_m'] - best:+.3f} m{left}")
    return "\n".join(lines) + "\n"
