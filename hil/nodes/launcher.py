"""``hil run``'s engine: start the nodes as processes, supervise them, gather their outputs.

The recorder starts first and says READY once its bus is open, so it sees every frame of the
run. Then the brake ECU, the controller and the plant start together (or each after its
``start_delays`` entry): they meet at the plant's start barrier on the bus (``hil.nodes.plant``),
which waits for every peer up to ``startup_timeout_s`` however slow the machine is.

Supervision (``hil.nodes.process``): the plant ends the run (PLANT_STATUS.Phase) and every
other node exits on that. A node that exits before the run ends is reported at once, by name,
with its exit status or signal and the end of its log; the survivors go on in their safe state
(the plant applies its safe default when commands stop; in lockstep it aborts once the peer
time-out passes) and the run ends with status ``node_lost``. SIGTERM, SIGINT or SIGHUP to
``hil run`` stops the nodes in order (controller, plant, brake ECU, recorder) and the run ends
``interrupted``. Whatever happened, the run folder gets metrics.json (with ``status`` and
``status_reason``), timing.json, plot.png and recording.rrd from what the nodes left.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from hil.bus.codec import load_codec
from hil.errors import HilError
from hil.nodes.base import STARTUP_TIMEOUT_S
from hil.nodes.process import NodeProcess, StopRequest, stop_in_order
from hil.runs import folder
from hil.runs.plot import plot_runs
from hil.runs.progress import Progress
from hil.runs.runfolder import read_timeseries
from hil.runs.timing import write_timing
from hil.scenario import load_scenario

NODES = ("brake-ecu", "controller", "plant")  # the names --start-delay takes
END_GRACE_S = 10.0  # after the plant has ended the run, the others have this long to follow


class RunFailed(HilError):
    """The run did not complete: a node was lost, the plant aborted, or hil run was stopped.
    ``exit_code``: 1, or 128 + the signal that stopped hil run (the shell's convention)."""

    def __init__(self, message: str, exit_code: int, result: dict):
        super().__init__(message)
        self.exit_code = exit_code
        self.result = result


@dataclass(frozen=True)
class RunPlan:
    scenario: str
    controller: str
    bus: str
    mode: str
    brakes: str
    out: Path
    dbc: Path
    duration_s: float | None = None
    startup_timeout_s: float = STARTUP_TIMEOUT_S
    start_delays: tuple[tuple[str, float], ...] = ()  # (node, seconds): rehearse a slow start
    signal_map: Path | None = None  # the rig's messages on another DBC (hil.bus.signal_map)
    run_id: str = ""  # stamps every file of the run; the recording id (default: a new one)


def _argvs(plan: RunPlan, out: Path, run_id: str) -> tuple[list[str], dict[str, list[str]]]:
    mapped = [] if plan.signal_map is None else ["--signal-map", str(plan.signal_map)]
    common = ["--bus", plan.bus, "--scenario", plan.scenario, "--mode", plan.mode, "--dbc", str(plan.dbc),
              "--startup-timeout", str(plan.startup_timeout_s), "--run-id", run_id, *mapped]  # fmt: skip
    argvs = {}
    if plan.brakes == "ecu":
        argvs["brake-ecu"] = ["brake-ecu", *common, "--out", str(out / "nodes")]
    argvs["controller"] = ["controller", *common, "--controller", plan.controller, "--out", str(out / "nodes")]
    argvs["plant"] = ["plant", *common, "--brakes", plan.brakes, "--out", str(out)]
    for name, argv in argvs.items():
        argv += ["--recording", str(out / "recordings" / f"{name}.rrd")]
    if plan.duration_s is not None:
        argvs["plant"] += ["--duration", str(plan.duration_s)]
    recorder = ["record", "--bus", plan.bus, "--dbc", str(plan.dbc), *mapped, "--out", str(out / "bus.log")]
    return recorder, argvs


def launch(plan: RunPlan) -> dict:
    """Run the nodes; the result dict (metrics, timing, recording, status...) on a completed
    run, RunFailed (carrying the same dict) otherwise."""
    out = Path(plan.out)
    run_id = plan.run_id or folder.new_run_id()
    (out / "logs").mkdir(parents=True, exist_ok=True)
    (out / "recordings").mkdir(exist_ok=True)
    recorder_argv, argvs = _argvs(plan, out, run_id)
    delays = dict(plan.start_delays)
    nodes: list[NodeProcess] = []
    lost: list[str] = []
    status, reason = "completed", ""
    with StopRequest() as stop:
        try:
            nodes.append(NodeProcess("record", recorder_argv, out / "logs"))
            _wait_ready(nodes[0], plan.startup_timeout_s, stop)
            plant = _supervise(plan, argvs, delays, nodes, lost, stop, out)
            if stop.signum:
                status, reason = "interrupted", f"{stop.name} to hil run: the nodes were stopped in order"
                stop_in_order(nodes)
            else:
                stop_in_order(nodes, wait_first_s=END_GRACE_S)  # they follow the plant's end
                if lost:
                    status, reason = "node_lost", "; ".join(lost)
                elif plant.proc.returncode != 0:
                    status, reason = "aborted", f"the plant ended with {plant.exit_text()}: {plant.tail()}"
        except BaseException as exc:  # KeyboardInterrupt, a node that never got ready...
            stop_in_order(nodes)
            status, reason = ("interrupted" if isinstance(exc, KeyboardInterrupt) else "aborted"), str(exc) or type(exc).__name__
        finally:
            for n in nodes:
                n.close()  # reaped, whatever happened
    for n in nodes:  # an early exit the loop did not catch (the recorder dying at the very end)
        if n.name != "plant" and n.proc.returncode not in (0, None) and not n.reported:
            lost.append(f"node {n.name} ended before the run did ({n.exit_text()}): {n.tail()}")
            if status == "completed":
                status, reason = "node_lost", "; ".join(lost)
    result = _gather(plan, out, run_id, status, reason)
    result["exit_codes"] = {n.name: n.proc.returncode for n in nodes}
    if status != "completed":
        code = 128 + stop.signum if stop.signum else 1
        raise RunFailed(f"run {status}: {reason} (the run's files are in {out})", code, result)
    return result


def _wait_ready(node: NodeProcess, timeout_s: float, stop: StopRequest) -> None:
    node.wait_ready(timeout_s)
    if stop.signum:
        raise KeyboardInterrupt


def _supervise(plan, argvs, delays, nodes, lost, stop, out) -> NodeProcess:
    """Start the nodes on their delays and watch them until the plant has ended (or a stop is
    asked for); returns the plant's process."""
    t0 = time.monotonic()
    pending = sorted(argvs, key=lambda name: delays.get(name, 0.0))
    plant = None
    bar = Progress(plan.duration_s or load_scenario(plan.scenario).max_time_s, f"{plan.controller} {plan.mode}", unit="s simulated")
    try:
        while (plant is None or plant.alive) and not stop.signum:
            while pending and time.monotonic() - t0 >= delays.get(pending[0], 0.0):
                name = pending.pop(0)
                nodes.append(NodeProcess(name, argvs[name], out / "logs"))
                if name == "plant":
                    plant = nodes[-1]
                elif plan.mode == "realtime":
                    _keep_off_plant_cpu(nodes[-1].proc.pid)
            if plant is not None and (t := plant.progress()) is not None:
                bar.update(t)
            # a node that saw the end of the run exits 0 before the plant does; any other exit
            # (a peer it lost, a crash, a signal) is a node gone before the run ended
            for n in nodes:
                if n is not plant and not n.reported and n.proc.poll() not in (None, 0):
                    n.reported = True
                    lost.append(f"node {n.name} ended before the run did ({n.exit_text()}): {n.tail()}")
                    bar.close()
                    if plan.mode == "lockstep" and n.name != "record" and plant is not None:
                        # lockstep cannot go on without it: the plant ends the run as ABORTED
                        # now, rather than after its peer time-out
                        print(f"hil run: {lost[-1]}; lockstep cannot go on: stopping the run", file=sys.stderr, flush=True)
                        plant.terminate()
                    else:
                        print(f"hil run: {lost[-1]}; the others go on in their safe state", file=sys.stderr, flush=True)
            time.sleep(0.05)
    finally:
        bar.close()
    if plant is None:  # stopped before the plant was started
        raise KeyboardInterrupt
    return plant


def _keep_off_plant_cpu(pid: int) -> None:
    """In real time the plant takes the last CPU for itself (see hil.nodes.plant); everything
    else stays off it, so no kernel work of another process sits between the plant and a deadline."""
    n = os.cpu_count() or 1
    if n >= 2:
        try:
            os.sched_setaffinity(pid, set(range(n - 1)))
        except OSError:
            pass  # not permitted, or the process is gone: the run goes on, misses will show it


def _gather(plan: RunPlan, out: Path, run_id: str, status: str, reason: str) -> dict:
    """What the nodes left, put together: timing.json, metrics.json with the controller's
    solve times and the run's status, plot.png and the merged recording; each from what
    exists, so a run that lost a node still leaves everything its survivors wrote. Only files
    stamped with this run's id are read."""
    result: dict = {"status": status, "status_reason": reason, "run_id": run_id}
    codec = load_codec(plan.dbc, plan.signal_map)
    result["timing"] = timing = write_timing(out, codec, plan.mode, plan.bus, run_id)
    metrics = {}
    if (out / "metrics.json").exists():
        metrics = json.loads((out / "metrics.json").read_text())
        if metrics.get("run_id") != run_id:
            metrics = {}  # not this run's: an earlier run's file cannot be in a prepared folder, but be sure
    metrics.update(status=status, status_reason=reason, controller=plan.controller, mode=plan.mode, bus=plan.bus,
                   brakes=plan.brakes, nodes=timing["nodes"])  # fmt: skip
    for key in ("solve_time_p50_us", "solve_time_p99_us", "solve_time_max_us"):
        metrics[key] = timing["controller"].get(key)  # the controller's own measurements, every period
    folder.write_json(metrics, out / "metrics.json", run_id)
    result["metrics"] = metrics
    if (out / "timeseries.csv").exists():
        scenario = load_scenario(plan.scenario)
        plot_runs(
            [(f"{plan.controller} ({plan.mode}, bus)", read_timeseries(out / "timeseries.csv"))],
            runway_width_m=scenario.plant.runway.width_m,
            title=f"{scenario.name}: controller {plan.controller} on {plan.bus}, {plan.mode}, brakes {plan.brakes}",
            path=out / "plot.png",
        )
    try:
        result["recording"] = _record(plan, out, run_id, codec)
    except HilError as exc:  # the run's other files stand; say what is missing
        print(f"hil run: no merged recording: {exc}", file=sys.stderr)
        result["recording"], result["recording_verified"] = None, False
        return result
    from hil.runs.recording.read import verify

    result["recording_verified"], said = verify(result["recording"])
    if not result["recording_verified"]:
        print(f"hil run: rerun rrd verify {result['recording']} failed: {said}", file=sys.stderr)
    return result


def _record(plan: RunPlan, out: Path, recording_id: str, codec=None) -> Path | None:
    """DIR/recording.rrd: the nodes' files, the bus (from bus.log) and the layout, merged."""
    from hil.runs.recording import layout
    from hil.runs.recording.bus import log_bus
    from hil.runs.recording.stream import Recording, merge

    parts = out / "recordings"
    codec = codec or load_codec(plan.dbc, plan.signal_map)
    period_s = load_scenario(plan.scenario).control_period_s
    rec = Recording(parts / "launcher.rrd", recording_id)
    try:
        if (out / "bus.log").exists():
            log_bus(rec, out / "bus.log", codec, period_s=period_s)
        rec.blueprint(layout.build(bus=True))
    finally:
        rec.close()
    return merge(sorted(parts.glob("*.rrd")), out / "recording.rrd")
