"""``hil bench``: the rig's speed figures in one table, medians over repeated runs.

The machine is shared and noisy, so every figure is a median of ``--repeat`` runs, with the
spread shown, and every comparison is a ratio of two figures measured in the same invocation,
repeat by repeat (the SIL loops and JSBSim's rollout take turns inside each repeat; the two
campaign sizes alternate). What is measured, and how, is in ``hil.bench.measure`` and
``hil.bench.jsbsim``; this module repeats, tables and writes the JSON.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from pathlib import Path

from controllers.base import controller_names
from hil.commands._args import controller_list
from hil.config.scenario import load_scenario
from hil.errors import ConfigError

RIG_DURATION_S = 10.0  # the default table's real-time run: 1000 control periods, about 15 s of wall time


def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "bench",
        parents=[common],
        help="measure the SIL real-time factor against JSBSim's, per-step costs, the rig and campaign throughput",
        description="Print one table: each controller's SIL real-time factor on --scenario (median of "
        "--repeat runs) beside JSBSim's 737 rolling out from 72 m/s and the ratio; the recording's "
        "cost; the plant's cost per physics step; the controller's step percentiles; the codec's cost "
        "per frame; the rig in real time (one hil run --mode realtime: period jitter, sensor-to-command "
        "latency); campaign throughput on 1 and 2 local dask workers and the ratio. Progress on stderr.",
    )
    p.add_argument("--scenario", default="paper-0.9-0.3", help="scenario name or file (default: paper-0.9-0.3)")
    p.add_argument("--controllers", default="all",
                   help="comma-separated controllers (names, module:Class or file.py:Class), or all (default: all: the built-ins)")
    p.add_argument("--repeat", type=int, default=None, help="runs per figure (default: 5), or rig runs with --rig (default: 3)")
    p.add_argument("--json", metavar="FILE", default=None, help="also write every figure as JSON to FILE ('-': to stdout, instead of the table)")
    p.add_argument("--rig-duration", type=float, default=RIG_DURATION_S, metavar="S",
                   help=f"simulated seconds of the table's real-time rig run (default: {RIG_DURATION_S:g}; 0 leaves it out)")  # fmt: skip
    p.add_argument("--sweep-cases", type=int, default=40, metavar="N",
                   help="cases of the throughput campaign, half none and half lqr (default: 40)")
    p.add_argument("--sweep-repeat", type=int, default=None, metavar="N",
                   help="campaign runs per worker count (default: --repeat, at most 3; 0 leaves the campaign out)")
    p.add_argument("--rig", action="store_true",
                   help="instead: the rig in real time (hil run --mode realtime --duration 20, mpc, brake ECU) "
                        "--repeat times: deadline misses, message rates against the DBC, sensor-to-command latency")  # fmt: skip
    p.add_argument("--duration", type=float, default=20.0, help="with --rig: simulated seconds a run (default: 20)")
    p.add_argument("--restbus", action="store_true",
                   help="instead: the restbus node's send timing, period p50/p99/max per message, from --repeat real-time runs "
                        "of --duration on --signal-map (default: the example supplier map); docs/bench.md")  # fmt: skip
    p.add_argument("--signal-map", type=Path, default=None, metavar="FILE", help="with --restbus: a map with a [restbus]")
    p.add_argument("--bus", default="auto", help="with --restbus: the bus hil run opens (default: auto, udp_multicast where there is no vcan0)")
    p.add_argument("--docs", type=Path, default=None, metavar="FILE",
                   help="with --restbus: also write the table into FILE between its restbus-timing markers")
    p.add_argument("--live", action="store_true",
                   help="with --rig: each repeat twice, back to back, without and with hil run --live and a viewer "
                        "connected: both medians and the live view's cost")  # fmt: skip
    p.set_defaults(func=run)


def _whole(flag: str, value: int, least: int) -> None:
    if value < least:
        raise ConfigError(flag, flag.lstrip("-").replace("-", "_"), f"a whole number >= {least}", value)


def run(args: argparse.Namespace) -> int:
    if args.repeat is None:
        args.repeat = 3 if args.rig else 5
    _whole("--repeat", args.repeat, 1)
    if args.rig:
        return run_rig(args)
    if args.restbus:
        return run_restbus(args)
    names = controller_names() if args.controllers == "all" else [c.spec for c in controller_list(args.controllers)]
    sweep_repeat = min(args.repeat, 3) if args.sweep_repeat is None else args.sweep_repeat
    _whole("--sweep-repeat", sweep_repeat, 0)
    _whole("--sweep-cases", args.sweep_cases, 2)
    if args.rig_duration < 0:
        raise ConfigError("--rig-duration", "rig_duration", "seconds >= 0", args.rig_duration)
    scenario = load_scenario(args.scenario)
    from hil.bench.report import measure, say, table

    report = measure(args, scenario, names, sweep_repeat)
    if args.json == "-":
        print(json.dumps(report, indent=2))
        return 0
    print(table(report))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
        say(f"figures written to {args.json}")
    return 0


def run_rig(args: argparse.Namespace) -> int:
    """The real-time rig, ``--repeat`` whole runs; medians across runs, worst cases inside each."""
    from hil.bench.measure import rig_once
    from hil.bench.report import say

    runs, live_runs, bus = [], [], None
    keys = ("deadline_misses", "worst_rate_error_pct", "jitter_p50_ms", "jitter_p99_ms", "latency_p50_ms", "latency_p99_ms",
            "latency_max_ms", "wake_late_p99_9_us", "step_work_p99_9_us", "ctrl_solve_p99_us")  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="hil-bench-") as tmp:
        for i in range(args.repeat):
            for live, into in ((False, runs), (True, live_runs)) if args.live else ((False, runs),):
                r = rig_once(args.scenario, args.duration, Path(tmp) / f"run{i}{'-live' * live}", live=live)
                bus = r["bus"]
                into.append({k: r[k] for k in keys})
                say(f"[{i + 1}/{args.repeat}{' live' * live}] " + ", ".join(f"{k} {v:.3g}" for k, v in into[-1].items()))
    median = {k: statistics.median(r[k] for r in runs) for k in keys}
    report = {"scenario": load_scenario(args.scenario).name, "repeat": args.repeat, "duration_s": args.duration,
              "bus": bus, "median": median, "runs": runs}  # fmt: skip
    if args.live:
        report.update(median_live={k: statistics.median(r[k] for r in live_runs) for k in keys}, runs_live=live_runs)
    if args.json == "-":
        print(json.dumps(report, indent=2))
        return 0
    print(f"rig benchmark: realtime, mpc, brake ECU, {bus}, {args.duration:g} s simulated; median of {args.repeat} runs"
          + ("; without and with a live view, run by run" if args.live else ""))  # fmt: skip
    for k, v in median.items():
        print(f"  {k:24s} {v:10.3f}" + (f" {report['median_live'][k]:10.3f} (live)" if args.live else ""))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    return 0


def run_restbus(args: argparse.Namespace) -> int:
    """The restbus node's send timing: ``--repeat`` real-time runs, medians per message."""
    import datetime
    import shlex

    from hil.bench.report import say
    from hil.bench.restbus import cyclic_once, median, restbus_once, table, write_docs
    from hil.bus.codec import load_codec
    from hil.bus.dbc import shipped

    signal_map = args.signal_map or shipped("examples") / "supplier_ecu.toml"
    if not load_codec(None, signal_map).restbus_names():
        raise ConfigError("--signal-map", "restbus", "a map with a [restbus] that sends something", str(signal_map))
    runs, cyclic = [], []
    with tempfile.TemporaryDirectory(prefix="hil-bench-") as tmp:
        for i in range(args.repeat):  # the node and its baseline take turns, repeat by repeat
            runs.append(restbus_once(args.scenario, args.duration, Path(tmp) / f"run{i}", signal_map, args.bus))
            cyclic.append(cyclic_once(args.duration, signal_map, runs[-1]["bus"] or "udp_multicast"))
            say(f"[{i + 1}/{args.repeat}] p99 node / python-can: " + ", ".join(
                f"{n} {m.get('p99_ms', float('nan')):.2f} / {cyclic[-1]['messages'][n].get('p99_ms', float('nan')):.2f} ms"
                for n, m in runs[-1]["messages"].items()))  # fmt: skip
    command = "hil " + shlex.join(getattr(args, "argv", ["bench", "--restbus"]))
    report = {"scenario": load_scenario(args.scenario).name, "repeat": args.repeat, "duration_s": args.duration, "bus": runs[0]["bus"],
              "signal_map": Path(signal_map).name, "command": command, "date": datetime.date.today().isoformat(),
              "median": median(runs), "median_cyclic": median(cyclic), "runs": runs, "runs_cyclic": cyclic}  # fmt: skip
    if args.json == "-":
        print(json.dumps(report, indent=2))
        return 0
    text = table(report)
    print(text)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    if args.docs:
        write_docs(args.docs, text, report["command"])
        say(f"table written into {args.docs}")
    return 0
