"""``hil bench``: SIL speed figures, medians over repeated runs.

The machine is shared and noisy, so every figure is a median of ``--repeat`` runs, with the
spread shown. The plant's own cost per physics step is measured apart from the controller by
re-running the recorded commands through a fresh plant (open loop, same trajectory).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from controllers.base import controller_names
from hil.commands.compare import parse_controllers
from hil.errors import ConfigError, HilError
from hil.scenario import load_scenario
from hil.runs.sil import run_sil
from plant.aircraft import AircraftPlant, PlantInputs


def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "bench",
        parents=[common],
        help="measure the SIL real-time factor and per-step costs",
        description="Run each controller's closed loop --repeat times on --scenario and print the "
        "median real-time factor (simulated seconds per wall second), the plant's cost per physics "
        "step and the controller's solve time percentiles.",
    )
    p.add_argument("--scenario", default="paper-0.9-0.3", help="scenario name or file (default: paper-0.9-0.3)")
    p.add_argument("--controllers", default="all", help="comma-separated controller names, or all (default: all)")
    p.add_argument("--repeat", type=int, default=None, help="runs per controller (default: 5), or rig runs with --rig (default: 3)")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.add_argument("--rig", action="store_true",
                   help="instead: the rig in real time (hil run --mode realtime --duration 20, mpc, brake ECU) "
                        "--repeat times: deadline misses, message rates against the DBC, sensor-to-command latency")  # fmt: skip
    p.add_argument("--duration", type=float, default=20.0, help="with --rig: simulated seconds a run (default: 20)")
    p.set_defaults(func=run)


def plant_step_cost_us(scenario, series) -> float:
    """Wall time per physics step of the plant alone, replaying the run's commands."""
    cfg = scenario.plant
    steps = round(scenario.control_period_s / cfg.physics_dt_s)
    plant = AircraftPlant(cfg, steps_per_call=steps)
    cmds = list(zip(series["rudder_cmd_deg"], series["brake_cmd_left_Nm"], series["brake_cmd_right_Nm"]))[:-1]
    inputs = [PlantInputs(rudder_cmd_rad=r * 0.017453292519943295, brake_cmd_left_Nm=bl, brake_cmd_right_Nm=brr) for r, bl, brr in cmds]
    t0 = time.perf_counter()
    t = 0.0
    for u in inputs:
        t = plant.step(t, u).t_s
    return (time.perf_counter() - t0) / max(len(inputs) * steps, 1) * 1e6


def run(args: argparse.Namespace) -> int:
    if args.repeat is None:
        args.repeat = 3 if args.rig else 5
    if args.rig:
        return run_rig(args)
    names = controller_names() if args.controllers == "all" else parse_controllers(args.controllers)
    if args.repeat < 1:
        raise ConfigError("--repeat", "repeat", "a whole number >= 1", args.repeat)
    scenario = load_scenario(args.scenario)
    report = {"scenario": scenario.name, "repeat": args.repeat, "controllers": {}}
    from hil.runs.recording.runs import write_sil

    write_sil(run_sil(scenario, "none", diagnostics=True), Path(tempfile.mkdtemp(prefix="hil-bench-")))  # rerun's import, once
    for name in names:
        rtf, rtf_loop, rtf_rec, file_ms, plant_us, p50, p99 = [], [], [], [], [], [], []
        for _ in range(args.repeat):
            res = run_sil(scenario, name)
            rtf.append(res.metrics["realtime_factor"])
            # the same loop recording everything (diagnostics each step, then the file),
            # interleaved with the plain one so both meet the same machine load
            with tempfile.TemporaryDirectory(prefix="hil-bench-") as tmp:
                t0 = time.perf_counter()
                rec = run_sil(scenario, name, diagnostics=True)
                t1 = time.perf_counter()
                write_sil(rec, Path(tmp))
                t2 = time.perf_counter()
                rtf_loop.append(rec.metrics["sim_time_s"] / (t1 - t0))
                rtf_rec.append(rec.metrics["sim_time_s"] / (t2 - t0))
                file_ms.append((t2 - t1) * 1e3)
            p50.append(res.metrics["solve_time_p50_us"])
            p99.append(res.metrics["solve_time_p99_us"])
            plant_us.append(plant_step_cost_us(scenario, res.series))
        report["controllers"][name] = {
            "realtime_factor_median": statistics.median(rtf),
            "realtime_factor_min": min(rtf),
            "realtime_factor_max": max(rtf),
            "realtime_factor_recorded_median": statistics.median(rtf_rec),
            # what recording adds inside the loop (the controller's diagnostics each step), and in
            # all (that, and writing the file at the end: a fixed cost of tens of ms a file)
            "recording_loop_cost_pct": (statistics.median(rtf) / statistics.median(rtf_loop) - 1.0) * 100.0,
            "recording_cost_pct": (statistics.median(rtf) / statistics.median(rtf_rec) - 1.0) * 100.0,
            "recording_file_ms_median": statistics.median(file_ms),
            "plant_us_per_physics_step_median": statistics.median(plant_us),
            "controller_solve_p50_us_median": statistics.median(p50),
            "controller_solve_p99_us_median": statistics.median(p99),
            "sim_time_s": res.metrics["sim_time_s"],
        }
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"SIL benchmark, scenario {scenario.name}, median of {args.repeat} runs")
    print(f"{'controller':12s} {'RTF median':>10s} {'(min-max)':>12s} {'RTF recorded':>12s} {'in loop':>8s} {'in all':>7s} "
          f"{'file ms':>8s} {'plant us/step':>14s} {'ctrl p50 us':>12s} {'ctrl p99 us':>12s}")  # fmt: skip
    for name, r in report["controllers"].items():
        spread = f"{r['realtime_factor_min']:.0f}-{r['realtime_factor_max']:.0f}"
        print(f"{name:12s} {r['realtime_factor_median']:10.1f} {spread:>12s} {r['realtime_factor_recorded_median']:12.1f} "
              f"{r['recording_loop_cost_pct']:7.1f}% {r['recording_cost_pct']:6.1f}% {r['recording_file_ms_median']:8.1f} "
              f"{r['plant_us_per_physics_step_median']:14.2f} {r['controller_solve_p50_us_median']:12.1f} "
              f"{r['controller_solve_p99_us_median']:12.1f}")  # fmt: skip
    print("recording cost: 'in loop' = the controller's diagnostics each step; 'in all' = that and writing recording.rrd")
    return 0


def run_rig(args: argparse.Namespace) -> int:
    """The real-time rig, ``--repeat`` whole runs; medians across runs, worst cases inside each."""
    if args.repeat < 1:
        raise ConfigError("--repeat", "repeat", "a whole number >= 1", args.repeat)
    runs = []
    with tempfile.TemporaryDirectory(prefix="hil-bench-") as tmp:
        for i in range(args.repeat):
            out = Path(tmp) / f"run{i}"
            cmd = [sys.executable, "-m", "hil.cli", "run", "--scenario", args.scenario, "--controller", "mpc",
                   "--mode", "realtime", "--duration", str(args.duration), "--out", str(out)]  # fmt: skip
            p = subprocess.run(cmd, capture_output=True, text=True)
            if p.returncode != 0:
                raise HilError(f"hil run failed ({p.returncode}): {p.stderr.strip().splitlines()[-1:]}")
            t = json.loads((out / "timing.json").read_text())
            plant = json.loads((out / "nodes" / "plant.json").read_text())
            rates = {n: e.get("rate_vs_dbc") for n, e in t["per_message"].items() if n != "PLANT_STATUS"}
            lat = t["sensor_to_command_latency"]
            runs.append({
                "deadline_misses": t["plant_deadline_misses"],
                "worst_rate_error_pct": max(abs(r - 1.0) * 100 for r in rates.values() if r),
                "latency_p50_ms": lat["p50_ms"], "latency_p99_ms": lat["p99_ms"], "latency_max_ms": lat["max_ms"],
                "wake_late_p99_9_us": plant["step_timing"]["wake_late_us"]["p99.9"],
                "step_work_p99_9_us": plant["step_timing"]["work_us"]["p99.9"],
                "ctrl_solve_p99_us": t["controller"]["solve_time_p99_us"],
            })  # fmt: skip
            print(f"[{i + 1}/{args.repeat}] " + ", ".join(f"{k} {v:.3g}" for k, v in runs[-1].items()), file=sys.stderr, flush=True)
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    if args.json:
        print(json.dumps({"scenario": scenario_name(args), "repeat": args.repeat, "median": med, "runs": runs}, indent=2))
        return 0
    print(f"rig benchmark: realtime, mpc, brake ECU, udp_multicast, {args.duration:g} s simulated; median of {args.repeat} runs")
    for k, v in med.items():
        print(f"  {k:24s} {v:10.3f}")
    return 0


def scenario_name(args) -> str:
    return load_scenario(args.scenario).name
