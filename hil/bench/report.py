"""``hil bench``'s report: the measurements repeated and interleaved, their medians and ratios
(a JSON-ready dict), and the one table. The measurements themselves are in
``hil.bench.measure`` and ``hil.bench.jsbsim``.
"""

from __future__ import annotations

import multiprocessing
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

from controllers.base import controller_names
from hil.errors import HilError


def say(text: str) -> None:
    print(f"bench: {text}", file=sys.stderr, flush=True)


def med(values) -> float | None:
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def spread(values) -> list[float]:
    return [min(values), max(values)] if values else []


def measure(args, scenario, names, sweep_repeat: int) -> dict:
    """Every figure of ``hil bench``, each measurement repeated ``args.repeat`` times and
    interleaved with the others (so that a slow minute of the host hits all alike)."""
    t_start = time.time()
    version, ground = _warm_up(scenario, names)
    runs = _repeat(args.repeat, scenario, names, version)
    report: dict = {
        "scenario": scenario.name,
        "repeat": args.repeat,
        "started": time.strftime("%Y-%m-%d %H:%M:%S %z", time.localtime(t_start)),
        "host": {"cpus": os.cpu_count(), "python": platform.python_version(), "machine": platform.machine()},
    }
    jrtf = [r["realtime_factor"] for r in runs["jsb"]]
    report["controllers"] = controllers = {
        name: _controller_figures(sil, runs["floor"][name], jrtf, scenario.control_period_s * 1e6) for name, sil in runs["sil"].items()
    }
    for name in controller_names():
        report[f"sil_rtf_{name.replace('-', '_')}"] = controllers.get(name, {}).get("realtime_factor_median")
    for name, c in controllers.items():
        key = name.replace("-", "_")
        report[f"floor_us_{key}"], report[f"loop_us_{key}"] = c["floor_floor_us_median"], c["loop_us_median"]
        report[f"floor_ratio_{key}"] = c["floor_ratio_median"]
    report["jsbsim_rtf"] = med(jrtf)
    report["jsbsim_io_rtf"] = med(r["realtime_factor"] for r in runs["jsb_io"])
    report["jsbsim"] = _jsbsim_figures(runs["jsb"], runs["jsb_io"], version, ground) if runs["jsb"] else None
    report["codec"] = _codec_figures(runs["codec"])
    report["codec_encode_us"] = report["codec"]["encode_us_per_frame"]
    report["codec_decode_us"] = report["codec"]["decode_us_per_frame"]
    report["sweep"] = sweep(args, scenario, sweep_repeat) if sweep_repeat else None
    s = report["sweep"] or {}
    report["sweep_cases_per_min_1"] = s.get("cases_per_min_median", {}).get("1")
    report["sweep_cases_per_min_2"] = s.get("cases_per_min_median", {}).get("2")
    report["sweep_speedup_2_vs_1"] = s.get("speedup_2_vs_1")
    report["rig"] = rig(args) if args.rig_duration > 0 else None
    r = report["rig"] or {}
    for k in ("jitter_p50_ms", "jitter_p99_ms", "latency_p50_ms", "latency_p99_ms"):
        report[f"rig_{k}"] = r.get(k)
    report["wall_s"] = time.time() - t_start
    return report


def _warm_up(scenario, names) -> tuple[str | None, dict | None]:
    """One short loop of each controller and a recording written (imports and kernels loaded
    before anything is timed); JSBSim's version and its ground check, where it is installed."""
    from hil.bench import jsbsim as js
    from hil.bench import measure as bm
    from hil.recording.runs import write_sil
    from hil.sil.loop import run_sil

    say(f"warming up ({', '.join(names)}: one short loop each; rerun's import)")
    with tempfile.TemporaryDirectory(prefix="hil-bench-") as tmp:
        write_sil(run_sil(scenario, "none", diagnostics=True), Path(tmp))
    bm.warm_up(scenario, names)
    version = js.available()
    if not version:
        say("JSBSim is not installed (pip install '.[bench]'): its row stays empty")
        return None, None
    ground = js.ground_check()
    say(f"JSBSim {version} 737: {js.START_SPEED_MPS:g} -> {ground['final_speed_mps']:.2f} m/s in "
        f"{ground['sim_time_s']:.2f} s, {ground['distance_m']:.0f} m, on its wheels every step: {ground['wow_every_step']}")  # fmt: skip
    return version, ground


def _repeat(repeat: int, scenario, names, jsbsim: str | None) -> dict:
    """The measurements, interleaved: per repeat JSBSim (plain and with I/O), each controller's
    SIL loop and its floor, the codec."""
    from hil.bench import measure as bm
    from hil.bus.codec import RigCodec

    codec = RigCodec()
    runs: dict = {"sil": {n: [] for n in names}, "floor": {n: [] for n in names}, "jsb": [], "jsb_io": [], "codec": []}
    for i in range(repeat):
        if jsbsim:
            runs["jsb"].append(bm.jsbsim_once())
            runs["jsb_io"].append(bm.jsbsim_once(io=True))
        for name in names:
            runs["sil"][name].append(bm.sil_once(scenario, name))
            runs["floor"][name].append(bm.floor_once(scenario, name))
        runs["codec"].append(cod := bm.codec_costs(codec))
        jsb, jsb_io = runs["jsb"], runs["jsb_io"]
        say(f"[{i + 1}/{repeat}] " + ", ".join(f"{n} RTF {runs['sil'][n][-1]['rtf']:.1f}" for n in names)
            + (f", JSBSim RTF {jsb[-1]['realtime_factor']:.0f} ({jsb_io[-1]['realtime_factor']:.0f} with I/O)" if jsb else "")
            + f", codec {cod['encode_us']:.1f}/{cod['decode_us']:.1f} us")  # fmt: skip
    return runs


def _controller_figures(runs: list[dict], floors: list[dict], jrtf: list[float], period_us: float) -> dict:
    """One controller's medians over the repeats."""
    rtf = [r["rtf"] for r in runs]
    return {
        "realtime_factor_median": med(rtf),
        "realtime_factor_min": min(rtf),
        "realtime_factor_max": max(rtf),
        # paired: each repeat's SIL loop over the JSBSim rollout of the same repeat
        "vs_jsbsim": med([r / j for r, j in zip(rtf, jrtf, strict=True)]) if jrtf else None,
        "realtime_factor_recorded_median": med(r["rtf_recorded"] for r in runs),
        # what recording adds inside the loop (the controller's diagnostics each step), and in
        # all (that, and writing the file at the end: a fixed cost of tens of ms a file)
        "recording_loop_cost_pct": (med(rtf) / med(r["rtf_loop"] for r in runs) - 1.0) * 100.0,
        "recording_cost_pct": (med(rtf) / med(r["rtf_recorded"] for r in runs) - 1.0) * 100.0,
        "recording_file_ms_median": med(r["file_ms"] for r in runs),
        "plant_us_per_physics_step_median": med(r["plant_us"] for r in runs),
        "controller_solve_p50_us_median": med(r["solve_p50_us"] for r in runs),
        "controller_solve_p99_us_median": med(r["solve_p99_us"] for r in runs),
        # the loop against its floor (measure.floor_once), repeat by repeat: what the loop adds to the
        # controller's core, the plant's physics and the wire
        "loop_us_median": med(period_us / r for r in rtf),
        "floor_core": floors[-1]["core"],
        **{f"floor_{k}_median": med(f[k] for f in floors) for k in ("core_us", "plant_us", "wire_us", "floor_us")},
        "floor_ratio_median": med((period_us / r) / f["floor_us"] for r, f in zip(rtf, floors, strict=True)),
        "sim_time_s": runs[-1]["sim_time_s"],
        "end_reason": runs[-1]["end_reason"],
    }


def _jsbsim_figures(jsb: list[dict], jsb_io: list[dict], version: str, ground: dict | None) -> dict:
    jrtf = [r["realtime_factor"] for r in jsb]
    return {
        "version": version, "model": jsb[-1]["model"], "dt_s": jsb[-1]["dt_s"],
        "realtime_factor_median": med(jrtf), "realtime_factor_min": min(jrtf), "realtime_factor_max": max(jrtf),
        "io_realtime_factor_median": med(r["realtime_factor"] for r in jsb_io), "io": jsb_io[-1]["io"],
        "io_exchanges": jsb_io[-1]["io_exchanges"], "io_steps": jsb_io[-1]["steps"], "io_end": jsb_io[-1]["end"],
        "rollouts_per_repeat": jsb[-1]["rollouts"], "steps": jsb[-1]["steps"], "sim_time_s": jsb[-1]["sim_time_s"],
        "loop_wall_s_median": med(r["wall_s"] / r["rollouts"] for r in jsb), "setup_s_median": med(r["setup_s"] for r in jsb),
        "start": jsb[-1]["start"], "end": jsb[-1]["end"], "ground_check": ground,
        "setup": "bundled 737 (network <input> elements left out), ic/u-fps = 72 m/s, ic/h-agl-ft 0 then "
                 "do_trim(2) (ground trim), engines running, throttle 0 (idle), left and right brakes 1, "
                 "run() at the default dt until ground speed < 1 m/s or 120 s; loop timed, load and trim apart",
    }  # fmt: skip


def _codec_figures(cod: list[dict]) -> dict:
    from hil.bench import measure as bm

    return {
        "frames_per_message": bm.CODEC_FRAMES,
        "encode_us_per_frame": med(c["encode_us"] for c in cod),
        "decode_us_per_frame": med(c["decode_us"] for c in cod),
        "quantise_us_per_frame": med(c["quantise_us"] for c in cod),
        "messages": {m: {k: med(c["messages"][m][k] for c in cod) for k in ("encode_us", "decode_us", "quantise_us")}
                     for m in cod[0]["messages"]},
    }  # fmt: skip


def sweep(args, scenario, repeat: int) -> dict:
    from hil.config.campaign import load_campaign
    from hil.bench import measure as bm

    base = scenario.source.removeprefix("builtin:") if scenario.source.startswith("builtin:") else str(Path(scenario.source).resolve())
    with tempfile.TemporaryDirectory(prefix="hil-bench-campaign-") as tmp:
        path = Path(tmp) / "bench.toml"
        path.write_text(bm.campaign_toml(base, args.sweep_cases))
        campaign = load_campaign(str(path))
        say(f"campaign: {len(campaign.cases)} cases ({', '.join(bm.CAMPAIGN_CONTROLLERS)}); starting local clusters of 1 and 2 workers")
        clusters = bm.Clusters((1, 2), scenario)
        pool = multiprocessing.get_context("spawn").Pool(2)  # spawn: this process has dask's threads
        pool.map(bm.busy, [1, 1], chunksize=1)  # started before timing
        runs, cpu = {1: [], 2: []}, []
        try:
            for i in range(repeat):
                cpu.append(bm.cpu_parallel_speedup(pool))
                for n in (1, 2) if i % 2 == 0 else (2, 1):  # alternate, so a drift in load favours neither
                    runs[n].append(bm.campaign_once(campaign, clusters, n))
                    r = runs[n][-1]
                    say(f"campaign [{i + 1}/{repeat}] {n} worker{'s' if n > 1 else ''}: {r['cases_per_min']:.1f} cases/min "
                        f"({r['execution_s']:.2f} s executing; {r['wall_s']:.2f} s in run_campaign)")  # fmt: skip
        finally:
            pool.close()
            pool.join()
            clusters.close()
    cpm = {n: [r["cases_per_min"] for r in v] for n, v in runs.items()}
    return {
        "cases": len(campaign.cases),
        "controllers": list(bm.CAMPAIGN_CONTROLLERS),
        "grid": {k: list(v) for k, v in campaign.grid},
        "repeat": repeat,
        "cases_per_min_median": {str(n): med(v) for n, v in cpm.items()},
        "cases_per_min_range": {str(n): spread(v) for n, v in cpm.items()},
        "execution_s_median": {str(n): med(r["execution_s"] for r in v) for n, v in runs.items()},
        "speedup_2_vs_1": med([b / a for a, b in zip(cpm[1], cpm[2], strict=True)]),
        # the whole run_campaign call: a client connecting, each case's file, closing
        "end_to_end_cases_per_min_median": {str(n): med(r["end_to_end_cases_per_min"] for r in v) for n, v in runs.items()},
        "end_to_end_wall_s_median": {str(n): med(r["wall_s"] for r in v) for n, v in runs.items()},
        "cluster_startup_s": {str(n): s for n, s in clusters.startup_s.items()},
        # two pure-Python processes at once against one after the other, before each repeat:
        # what the machine's second CPU gives around then, to read speedup_2_vs_1 against
        "cpu_parallel_speedup_median": med(cpu),
        "cpu_parallel_speedup_range": spread(cpu),
    }


def rig(args) -> dict:
    from hil.bench import measure as bm

    say(f"rig: one hil run --mode realtime --duration {args.rig_duration:g} (mpc, brake ECU)")
    with tempfile.TemporaryDirectory(prefix="hil-bench-rig-") as tmp:
        try:
            r = bm.rig_once(args.scenario, args.rig_duration, Path(tmp) / "run")
        except HilError as exc:
            say(f"rig: {exc}")
            return {"error": str(exc), "duration_s": args.rig_duration}
    say(f"rig: jitter p99 {_ms(r['jitter_p99_ms'], 3)} ms, latency p50/p99 {_ms(r['latency_p50_ms'])}/{_ms(r['latency_p99_ms'])} ms")
    return {"duration_s": args.rig_duration, "runs": 1, **r}


def _f(v, fmt: str, none: str = "-") -> str:
    return none if v is None else format(v, fmt)


def table(rep: dict) -> str:
    """The one table: a row per controller (and JSBSim's) with its figures, then the codec,
    the rig and the campaign as rows of the same table."""
    j = rep["jsbsim"]
    lines = [(f"hil bench: {rep['scenario']}, medians of {rep['repeat']} runs (min-max), {rep['started']}, "
              f"{rep['host']['cpus']} CPUs (shared: figures vary between minutes)"), ""]  # fmt: skip
    head = (f"{'':28s} {'RTF':>7s} {'(min-max)':>11s} {'x JSBSim':>8s} {'RTF rec':>8s} {'in loop':>8s} {'in all':>7s} "
            f"{'file ms':>8s} {'plant us/step':>13s} {'ctrl p50 us':>11s} {'ctrl p99 us':>11s}")  # fmt: skip
    lines += [head, "-" * len(head)]
    for name, r in rep["controllers"].items():
        rng = f"{r['realtime_factor_min']:.0f}-{r['realtime_factor_max']:.0f}"
        lines.append(f"{'SIL ' + name:28s} {r['realtime_factor_median']:7.1f} {rng:>11s} {_f(r['vs_jsbsim'], '.3f'):>8s} "
                     f"{r['realtime_factor_recorded_median']:8.1f} {r['recording_loop_cost_pct']:7.1f}% "
                     f"{r['recording_cost_pct']:6.1f}% {r['recording_file_ms_median']:8.1f} "
                     f"{r['plant_us_per_physics_step_median']:13.2f} {r['controller_solve_p50_us_median']:11.1f} "
                     f"{r['controller_solve_p99_us_median']:11.1f}")  # fmt: skip
    if j:
        rng = f"{j['realtime_factor_min']:.0f}-{j['realtime_factor_max']:.0f}"
        label = f"JSBSim {j['version']} {j['model']}, dt {j['dt_s'] * 1e3:.2f} ms"
        lines.append(f"{label:28s} {j['realtime_factor_median']:7.0f} {rng:>11s} {1.0:8.3f}")
        g, e = j["ground_check"], j["end"]
        lines.append(f"{'':28s} ground roll {j['start']['speed_mps']:.1f} -> {e['speed_mps']:.2f} m/s in {j['sim_time_s']:.2f} s "
                     f"simulated, {e['distance_m']:.0f} m, mean {g['mean_decel_mps2']:.2f} m/s^2; weight on all three "
                     f"wheels every step: {'yes' if g['wow_every_step'] else 'NO'}; height AGL "
                     f"{g['h_agl_min_m']:.3f}-{g['h_agl_max_m']:.3f} m")  # fmt: skip
        lines.append(f"{'  with 100 Hz Python I/O':28s} {j['io_realtime_factor_median']:7.0f} {'':>11s} "
                     f"{j['io_realtime_factor_median'] / j['realtime_factor_median']:8.3f}  ({j['io']})")  # fmt: skip
    else:
        lines.append(f"{'JSBSim 737':28s} {'-':>7s}  not installed (pip install '.[bench]')")
    lines.append("-" * len(head))
    lines.append(f"{'loop against its floor':28s} us a control period: the SIL loop / (the controller's core + the plant's "
                 "physics steps + the wire)")  # fmt: skip
    for name, r in rep["controllers"].items():
        lines.append(f"{'  ' + name:28s} loop {r['loop_us_median']:7.1f} = {r['floor_ratio_median']:.2f} x floor "
                     f"{r['floor_floor_us_median']:7.1f} (its {r['floor_core']} {r['floor_core_us_median']:.1f} + plant "
                     f"{r['floor_plant_us_median']:.1f} + wire {r['floor_wire_us_median']:.1f})")  # fmt: skip
    c = rep["codec"]
    lines.append(f"{'codec per frame':28s} encode {c['encode_us_per_frame']:.1f} us, decode {c['decode_us_per_frame']:.1f} us, "
                 f"quantise (the SIL's wire) {c['quantise_us_per_frame']:.1f} us  (mean over the {len(c['messages'])} rig messages)")  # fmt: skip
    lines += _rig_rows(rep["rig"]) + _sweep_rows(rep["sweep"])
    lines += ["", "RTF = simulated s / wall s. 'x JSBSim': each repeat's SIL RTF over the JSBSim rollout's of the same repeat.",
              "recording cost: 'in loop' = the controller's diagnostics each step; 'in all' = that and writing recording.rrd"]  # fmt: skip
    return "\n".join(lines)


def _rig_rows(r: dict | None) -> list[str]:
    lines: list[str] = []
    if r is None:
        lines.append(f"{'rig in real time':28s} not run (--rig-duration 0)")
    elif "error" in r:
        lines.append(f"{'rig in real time':28s} FAILED: {r['error']}")
    else:
        lines.append(f"{'rig in real time':28s} one {r['duration_s']:g} s hil run --mode realtime, mpc, brake ECU, {r['bus']}")
        lines.append(f"{'  period jitter':28s} WHEEL_SPEEDS p50 {_ms(r['jitter_p50_ms'], 3)} ms, p99 {_ms(r['jitter_p99_ms'], 3)} ms; "
                     f"worst p99 {_ms(r['jitter_worst_p99_ms'], 3)} ms ({r['jitter_worst_message']})")  # fmt: skip
        lines.append(f"{'  sensor-to-command latency':28s} p50 {_ms(r['latency_p50_ms'])} ms, p99 {_ms(r['latency_p99_ms'])} ms, "
                     f"max {_ms(r['latency_max_ms'], 1)} ms; deadline misses {r['deadline_misses']}")  # fmt: skip
    return lines


def _sweep_rows(s: dict | None) -> list[str]:
    lines: list[str] = []
    if s is None:
        lines.append(f"{'campaign throughput':28s} not run (--sweep-repeat 0)")
    else:
        m, rg, st = s["cases_per_min_median"], s["cases_per_min_range"], s["cluster_startup_s"]
        lines.append(f"{'campaign throughput':28s} {s['cases']} cases ({', '.join(s['controllers'])}), median of {s['repeat']}; "
                     f"1 worker {m['1']:.1f} cases/min ({rg['1'][0]:.1f}-{rg['1'][1]:.1f}), 2 workers {m['2']:.1f} "
                     f"({rg['2'][0]:.1f}-{rg['2'][1]:.1f}); 2 / 1 = {s['speedup_2_vs_1']:.2f}")  # fmt: skip
        e = s["end_to_end_cases_per_min_median"]
        lines.append(f"{'':28s} the machine's second CPU meanwhile: two busy Python processes at once did "
                     f"{s['cpu_parallel_speedup_median']:.2f} x the work of one after the other (median before each repeat)")  # fmt: skip
        lines.append(f"{'':28s} cases/min over the cases' execution (first dispatched to last done); the whole "
                     f"run_campaign call: {e['1']:.1f} / {e['2']:.1f}; cluster start-up (in neither) {st['1']:.1f} s / {st['2']:.1f} s")  # fmt: skip
    return lines


def _ms(value, digits: int = 2) -> str:
    """A figure the rig run may not have (too short, or a loaded machine matched no pair): '-'."""
    return "-" if value is None else f"{value:.{digits}f}"
