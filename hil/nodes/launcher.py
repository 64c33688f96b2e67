"""``hil run``'s engine: start the nodes as processes, supervise them, gather their outputs.

The recorder starts first and says READY once its bus is open, so it sees every frame of the
run. Then the brake ECU, the controller and the plant start together (or each after its
``start_delays`` entry): they meet at the plant's start barrier on the bus (``hil.nodes.plant_node``),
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
import math
import os
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from hil.artefacts.folder import read_timeseries
from hil.artefacts.phases import Phases
from hil.artefacts.plot import plot_runs
from hil.artefacts.timing import run_timing
from hil.bus.codec import load_codec
from hil.config.scenario import load_scenario
from hil.errors import IO_ERROR_EXIT, HilError, RunIOError
from hil.nodes.lifetime import StopRequest
from hil.nodes.node import STARTUP_TIMEOUT_S
from hil.nodes.process import NodeProcess, stop_in_order
from hil.progress import Progress
from hil.recording.live import Endpoint
from hil.artefacts import folder

NODES = ("brake-ecu", "controller", "plant")  # the names --start-delay takes
EXTERNAL = "external"  # --controller/--brakes external: no such node; one the user starts speaks only the DBC
END_GRACE_S = 10.0  # after the plant has ended the run, the others have this long to follow
WRITE_GRACE_S = 60.0  # after its END line, the plant has this long to write its files and exit
SILENT_S = 3.0  # a started node with no heartbeat for this long is silent. Each node's loop
# turns every 1-200 ms (its poll time-outs); 3 s is 15 heartbeats missed, which a loaded 2-core
# machine does not do to a process that runs. An emulated CPU does: in the vcan tier's micro-VM,
# with two runs at once, a controller's loop once stood still for over 3 s mid-run (hence
# --silent-after). Checked only once a node's first heartbeat came (its start-up is the start-up
# limit's) and only until the plant's END.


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
    signal_map: Path | None = None  # the rig's messages on another DBC (hil.config.signal_map)
    run_id: str = ""  # stamps every file of the run; the recording id (default: a new one)
    lock_fd: int | None = None  # the run folder's lock (hil.artefacts.folder.lock), held by every node too
    live: Endpoint | None = None  # serve a live view there (hil.recording.live): the nodes stream to it
    plot: bool = True  # plot.png among the end's files
    silent_s: float = SILENT_S  # a node's loop still this long is silent (--silent-after)
    controller_name: str = ""  # what outputs call the controller (a plugin's name, not its file); default: ``controller``
    verbose: bool = False  # each node's log lines on stderr as they come (--verbose)

    @property
    def label(self) -> str:
        return self.controller_name or self.controller


@dataclass
class Losses:
    """What went wrong with the nodes, as the run's report says it."""

    lost: list[str] = field(default_factory=list)  # one line per node gone or silent
    silent: dict[str, dict] = field(default_factory=dict)  # node -> when it fell silent, its state
    io_errors: list[str] = field(default_factory=list)  # files that could not be written

    def account(self, n: NodeProcess, *, after_end: bool) -> str:
        """Book a node that exited with a failure; the line that says so."""
        n.reported = True
        if n.proc.returncode == IO_ERROR_EXIT:  # its disk: the file and the reason, from its last word
            said = (n.error or n.tail()).split(": error: ", 1)[-1]
            self.io_errors.append(text := f"node {n.name}: {said}")
            return text
        when = "after the run ended" if after_end else "before the run did"
        self.lost.append(text := f"node {n.name} ended {when} ({n.exit_text()}): {n.tail()}")
        return text

    def status(self, default: str) -> tuple[str, str]:
        if self.io_errors:
            return "io_error", "; ".join(self.io_errors + self.lost)
        if self.lost:
            return "node_lost", "; ".join(self.lost)
        return default, ""


def _argvs(plan: RunPlan, out: Path, run_id: str) -> tuple[list[str], dict[str, list[str]]]:
    mapped = [] if plan.signal_map is None else ["--signal-map", str(plan.signal_map)]
    common = ["--bus", plan.bus, "--scenario", plan.scenario, "--mode", plan.mode, "--dbc", str(plan.dbc),
              "--startup-timeout", str(plan.startup_timeout_s), "--run-id", run_id, *mapped]  # fmt: skip
    argvs = {}
    if plan.brakes == "ecu":
        argvs["brake-ecu"] = ["brake-ecu", *common, "--out", str(out / "nodes")]
    if plan.controller != EXTERNAL:  # external: one started apart answers at the start barrier
        argvs["controller"] = ["controller", *common, "--controller", plan.controller, "--out", str(out / "nodes")]
    # the plant takes BRAKE_STATUS from whichever ECU is on the bus: the rig's node or one apart
    argvs["plant"] = ["plant", *common, "--brakes", "ecu" if plan.brakes == EXTERNAL else plan.brakes, "--out", str(out)]
    for name, argv in argvs.items():
        argv += ["--recording", str(out / "recordings" / f"{name}.rrd")]
        if plan.live is not None:
            argv += ["--live", plan.live.url]
    if plan.duration_s is not None:
        argvs["plant"] += ["--duration", str(plan.duration_s)]
    recorder = ["record", "--bus", plan.bus, "--dbc", str(plan.dbc), *mapped, "--out", str(out / "bus.log")]
    return recorder, argvs


def launch(plan: RunPlan) -> dict:
    """Run the nodes; the result dict (metrics, timing, recording, status...) on a completed
    run, RunFailed (carrying the same dict) otherwise. With ``plan.live``, the live view's proxy
    runs from before the first node to after the merged recording."""
    plan = replace(plan, run_id=plan.run_id or folder.new_run_id())
    if plan.live is None:
        return _launch(plan)
    from hil.bus.netns import Bridge
    from hil.recording import layout
    from hil.recording.live import LINGER_S, Proxy, announce, send_layout

    (Path(plan.out) / "logs").mkdir(parents=True, exist_ok=True)
    proxy = Proxy(plan.live, Path(plan.out) / "logs" / "live.log")
    bridge = Bridge.from_env(plan.live.port) if plan.live.relayed else None  # the hil run outside's way in
    try:
        if plan.mode == "realtime":
            _keep_off_plant_cpu(proxy.proc.pid)
        if not plan.live.relayed:
            announce(plan.live)
        send_layout(plan.live.url, plan.run_id, layout.build(bus=True))
        return _launch(plan)
    finally:
        if early := proxy.stop(linger_s=LINGER_S):
            print(f"hil run: the live view's proxy: {early}; the run went on without it", file=sys.stderr, flush=True)
        if bridge is not None:
            bridge.close()


def _launch(plan: RunPlan) -> dict:
    out = Path(plan.out)
    run_id = plan.run_id
    fds = () if plan.lock_fd is None else (plan.lock_fd,)
    recorder_argv, argvs = _argvs(plan, out, run_id)
    delays = dict(plan.start_delays)
    nodes: list[NodeProcess] = []
    losses = Losses()
    status = "completed"
    reason = ""
    phases = Phases()
    plant = None
    with StopRequest() as stop:
        try:
            (out / "logs").mkdir(parents=True, exist_ok=True)
            (out / "recordings").mkdir(exist_ok=True)
            folder.reserve(out)
            nodes.append(NodeProcess("record", recorder_argv, out / "logs", pass_fds=fds))
            _wait_ready(nodes[0], plan.startup_timeout_s, stop)
            plant = _supervise(plan, argvs, delays, nodes, losses, stop, out, fds)
            if stop.signum:
                status, reason = "interrupted", f"{stop.name} to hil run: the nodes were stopped in order"
                stop_in_order(nodes)
            else:
                for n in nodes:  # a silent node will not follow the end: no grace to wait out
                    if n.name in losses.silent:
                        n.close()
                stop_in_order(nodes, wait_first_s=END_GRACE_S)  # they follow the plant's end
                if plant.proc.returncode not in (0, IO_ERROR_EXIT) and not losses.lost:
                    status, reason = "aborted", f"the plant ended with {plant.exit_text()}: {plant.tail()}"
        except BaseException as exc:  # KeyboardInterrupt, a node that never got ready, a disk that refuses...
            stop_in_order(nodes)
            if isinstance(exc, OSError):
                losses.io_errors.append(f"hil run: {exc}")
            status, reason = ("interrupted" if isinstance(exc, KeyboardInterrupt) else "aborted"), str(exc) or type(exc).__name__
        finally:
            for n in nodes:
                n.close()  # reaped, whatever happened
                if plan.verbose:
                    n.echo()  # what it wrote on its way out
    recorder_ready = nodes[0].ready_at if nodes else None
    phases.span("recorder_start_s", phases.t0, recorder_ready)
    if plant is not None:
        phases.span("nodes_start_and_barrier_s", recorder_ready, plant.first_progress_at)
        phases.span("run_s", plant.first_progress_at, plant.ended_at)
        phases.span("nodes_exit_s", plant.ended_at, time.monotonic())
    for n in nodes:  # an exit the loop did not catch (the recorder dying at the very end, a node's disk)
        if not n.reported and (n.proc.returncode == IO_ERROR_EXIT or n.name != "plant" and n.proc.returncode not in (0, None)):
            losses.account(n, after_end=True)
    if status in ("completed", "aborted") and (losses.lost or losses.io_errors):
        status, reason = losses.status(status)
    result = _gather(plan, out, run_id, status, reason, losses, phases)
    result["exit_codes"] = {n.name: n.proc.returncode for n in nodes}
    if result["status"] != "completed":
        code = 128 + stop.signum if stop.signum else 1
        raise RunFailed(f"run {result['status']}: {result['status_reason']} (the run's files are in {out})", code, result)
    return result


def _wait_ready(node: NodeProcess, timeout_s: float, stop: StopRequest) -> None:
    node.wait_ready(timeout_s)
    if stop.signum:
        raise KeyboardInterrupt


def _supervise(plan, argvs, delays, nodes, losses: Losses, stop, out, fds) -> NodeProcess:
    """Start the nodes on their delays and watch them until the plant has ended (or a stop is
    asked for); returns the plant's process."""
    t0 = time.monotonic()
    pending = sorted(argvs, key=lambda name: delays.get(name, 0.0))
    plant = None
    bar = Progress(plan.duration_s or load_scenario(plan.scenario).max_time_s, f"{plan.label} {plan.mode}", unit="s simulated")

    def lose(n: NodeProcess, text: str) -> None:
        bar.close()
        if plan.mode == "lockstep" and n.name != "record" and plant is not None and n is not plant:
            # lockstep cannot go on without it: the plant ends the run as ABORTED now, rather
            # than after its peer time-out
            print(f"hil run: {text}; lockstep cannot go on: stopping the run", file=sys.stderr, flush=True)
            plant.terminate()
        else:
            print(f"hil run: {text}; the others go on in their safe state", file=sys.stderr, flush=True)

    try:
        while (plant is None or plant.alive) and not stop.signum:
            now = time.monotonic()
            while pending and now - t0 >= delays.get(pending[0], 0.0):
                name = pending.pop(0)
                nodes.append(NodeProcess(name, argvs[name], out / "logs", pass_fds=fds))
                if name == "plant":
                    plant = nodes[-1]
                elif plan.mode == "realtime":
                    _keep_off_plant_cpu(nodes[-1].proc.pid)
            for n in nodes:
                n.read()  # before judging silence: a line that waited in the pipe is a heartbeat
                if plan.verbose:
                    n.echo()
            if plant is not None and plant.progress_s is not None:
                bar.update(plant.progress_s)
            if plant is not None and plant.ended_at is not None and now - plant.ended_at > WRITE_GRACE_S:
                losses.lost.append(f"node plant did not exit {WRITE_GRACE_S:.0f} s after its run ended ({plant.ended}), "
                                   f"writing its files; process state {plant.process_state()}: stopped")  # fmt: skip
                plant.reported = True
                break
            for n in nodes:
                # a node that saw the end of the run exits 0 before the plant does; any other exit
                # (a peer it lost, a crash, a signal, a disk) is a node gone before the run ended
                running = plant is None or plant.ended is None
                if n is not plant and not n.reported and n.proc.poll() not in (None, 0):
                    text = losses.account(n, after_end=not running)
                    if running:
                        lose(n, text)
                elif not n.reported and running and n.silence(now) > plan.silent_s:
                    losses.silent[n.name] = silent = _silent(n, t0)
                    losses.lost.append(silent["text"])
                    n.reported = True
                    lose(n, silent["text"])
                    if n is plant:
                        break  # nothing runs the run any more
            else:
                time.sleep(0.05)
                continue
            break
    finally:
        bar.close()
    if plant is None:  # stopped before the plant was started
        raise KeyboardInterrupt
    return plant


def _silent(n: NodeProcess, t0: float) -> dict:
    """What the report says of a node alive but silent: since when, its last frame, its state."""
    state = n.process_state()
    since = (n.alive_at if n.alive_at is not None else n.started) - t0
    sent = (f"its last frame sent at t = {n.last_sent_sim_s:.2f} s simulated, {n.sent_at - t0:.1f} s after the nodes started"
            if n.sent_at is not None and n.frames_sent else "no frame sent")  # fmt: skip
    when = f"went silent {since:.1f} s after the nodes started" if n.alive_at is not None else "stopped during its start-up"
    text = f"node {n.name} {when} and stayed so ({sent}; alive, not answering, process state {state})"
    return {"node": n.name, "silent_since_s": round(since, 3), "last_sent_sim_s": n.last_sent_sim_s,
            "frames_sent": n.frames_sent, "process_state": state, "text": text}  # fmt: skip


def _keep_off_plant_cpu(pid: int) -> None:
    """In real time the plant takes the last CPU for itself (see hil.nodes.plant_node); everything
    else stays off it, so no kernel work of another process sits between the plant and a deadline."""
    n = os.cpu_count() or 1
    if n >= 2:
        try:
            os.sched_setaffinity(pid, set(range(n - 1)))
        except OSError:
            pass  # not permitted, or the process is gone: the run goes on, misses will show it


def _gather(plan: RunPlan, out: Path, run_id: str, status: str, reason: str, losses: Losses, phases: Phases) -> dict:
    """What the nodes left, put together: timing.json and metrics.json (with the controller's
    solve times and the run's status) first, in the room the run kept for them, then plot.png and
    the merged recording; each from what exists, so a run that lost a node still leaves
    everything its survivors wrote. Only files stamped with this run's id are read. A file the
    disk refuses is named in ``status_reason`` (status ``io_error``) and the others are still
    tried; metrics.json is written again if that changed the status. The merged recording and
    its check are made in a thread beside the plot and the MF4 (measured: the end takes about
    the longer of the two, not their sum); ``timing.json`` gets where the wall time went last."""
    result: dict = {"run_id": run_id}
    end_started = time.monotonic()
    folder.reserve(out, keep=False)  # the room kept for these files
    codec = load_codec(plan.dbc, plan.signal_map)
    result["timing"] = timing = run_timing(out, codec, plan.mode, plan.bus, run_id)
    timing_written = _write(losses, lambda: folder.write_json(timing, out / "timing.json", run_id))
    metrics = {}
    if (out / "metrics.json").exists():
        metrics = json.loads((out / "metrics.json").read_text())
        if metrics.get("run_id") != run_id:
            metrics = {}  # not this run's: an earlier run's file cannot be in a prepared folder, but be sure
    metrics.update(controller=plan.label, mode=plan.mode, bus=plan.bus, brakes=plan.brakes, nodes=timing["nodes"],
                   silent_nodes=list(losses.silent.values()))  # fmt: skip
    for key in ("solve_time_p50_us", "solve_time_p99_us", "solve_time_max_us"):
        metrics[key] = timing["controller"].get(key)  # the controller's own measurements, every period
    if plan.controller != "external":
        metrics["commands_limited"] = timing["controller"].get("commands_limited") or {}  # as hil sil counts them

    def write_metrics() -> tuple[str, str]:
        st, why = losses.status(status) if losses.io_errors else (status, reason)
        metrics.update(status=st, status_reason=why)
        if not _write(losses, lambda: folder.write_json(metrics, out / "metrics.json", run_id)):
            st, why = losses.status(status)
            metrics.update(status=st, status_reason=why)
        return st, why

    failed = timing["controller"].get("controller_error")
    if failed and status == "completed":  # the plant ran on, in the safe state the guard put the controller in
        status, reason = "controller_error", failed
        metrics["controller_failed_at_s"] = timing["controller"].get("controller_failed_at_s")
    written = write_metrics()
    phases.span("timing_and_metrics_s", end_started, time.monotonic())
    merging = threading.Thread(target=_recording, args=(plan, out, run_id, codec, result, phases), name="recording", daemon=True)
    merging.start()
    if plan.plot and (out / "timeseries.csv").exists():
        scenario = load_scenario(plan.scenario)
        with phases.timed("plot_s"):
            _write(losses, lambda: plot_runs(
                [(f"{plan.label} ({plan.mode}, bus)", read_timeseries(out / "timeseries.csv"))],
                runway_width_m=scenario.plant.runway.width_m,
                rudder_limit_deg=math.degrees(scenario.plant.aircraft.rudder.angle_limit_rad),
                title=f"{scenario.name}: controller {plan.label} on {plan.bus}, {plan.mode}, brakes {plan.brakes}",
                path=out / "plot.png",
            ))  # fmt: skip
    with phases.timed("mf4_s"):
        result["mf4"] = _mf4(plan, out, losses, codec)
    merging.join()
    phases.span("artefacts_s", end_started, time.monotonic())
    timing["launcher_phases_s"] = phases.as_dict()
    if timing_written:  # once more, with where the wall time went (a disk that refused it is named once)
        _write(losses, lambda: folder.write_json(timing, out / "timing.json", run_id))
    final = losses.status(status) if losses.io_errors else (status, reason)
    if final != written:
        final = write_metrics()
    result["metrics"], (result["status"], result["status_reason"]) = metrics, final
    return result


def _mf4(plan: RunPlan, out: Path, losses: Losses, codec) -> Path | None:
    """bus.mf4 from bus.log (hil.artefacts.mf4): a disk that refuses it is the run's io_error as
    any other file; asammdf missing is said and the run goes on without it. Under a signal map
    the DBC embedded is bus.dbc, the bus as it ran: the supplier's frames under the rig's names."""
    from hil.artefacts.mf4 import write_mf4, write_wire_dbc

    if not (out / "bus.log").exists():
        return None
    dbc = plan.dbc
    if plan.signal_map is not None:
        dbc = out / folder.WIRE_DBC
        if not _write(losses, lambda: write_wire_dbc(codec, dbc)):
            return None
    try:
        if _write(losses, lambda: write_mf4(out / "bus.log", out / "bus.mf4", dbc)):
            return out / "bus.mf4"
    except HilError as exc:
        print(f"hil run: no bus.mf4: {exc}", file=sys.stderr)
    return None


def _write(losses: Losses, write) -> bool:
    """One of the run's own files; False (and the file named in ``losses``) if the disk refused."""
    try:
        write()
        return True
    except RunIOError as exc:
        losses.io_errors.append(f"hil run: {exc}")
        print(f"hil run: {exc}", file=sys.stderr, flush=True)
        return False


def _recording(plan: RunPlan, out: Path, run_id: str, codec, result: dict, phases: Phases) -> None:
    """recording.rrd merged and checked by ``rerun rrd verify``, into ``result`` (a thread of its own)."""
    result["recording"], result["recording_verified"] = None, False
    try:
        with phases.timed("recording_merge_s"):
            result["recording"] = _record(plan, out, run_id, codec)
    except (HilError, OSError, RuntimeError) as exc:  # the run's other files stand; say what is missing
        print(f"hil run: no merged recording: {exc}", file=sys.stderr)
    if result["recording"] is not None:
        from hil.recording.read import verify

        with phases.timed("recording_verify_s"):
            result["recording_verified"], said = verify(result["recording"])
        if not result["recording_verified"]:
            print(f"hil run: rerun rrd verify {result['recording']} failed: {said}", file=sys.stderr)


def _record(plan: RunPlan, out: Path, recording_id: str, codec=None) -> Path | None:
    """DIR/recording.rrd: the nodes' files, the bus (from bus.log) and the layout, merged."""
    from hil.recording import layout
    from hil.recording.bus import log_bus
    from hil.recording.stream import Recording, merge

    parts = out / "recordings"
    codec = codec or load_codec(plan.dbc, plan.signal_map)
    period_s = load_scenario(plan.scenario).control_period_s
    rec = Recording(parts / "launcher.rrd", recording_id, None if plan.live is None else plan.live.url)  # the bus, live too
    try:
        if (out / "bus.log").exists():
            log_bus(rec, out / "bus.log", codec, period_s=period_s)
        rec.blueprint(layout.build(bus=True))
    finally:
        rec.close()
    return merge(sorted(parts.glob("*.rrd")), out / "recording.rrd")
