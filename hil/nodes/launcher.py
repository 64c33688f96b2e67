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

import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

from hil.artefacts import folder
from hil.artefacts.names import RunStatus
from hil.artefacts.phases import Phases
from hil.config.scenario import load_scenario
from hil.errors import IO_ERROR_EXIT, HilError
from hil.nodes.forked import can_fork
from hil.nodes.lifetime import StopRequest
from hil.nodes.node import STARTUP_TIMEOUT_S
from hil.nodes.process import NodeProcess, stop_in_order
from hil.nodes.run_end import gather
from hil.nodes.supervise import Losses, Supervisor, Watch, keep_off_plant_cpu
from hil.progress import Progress
from hil.recording.live import Endpoint

NODES = ("brake-ecu", "controller", "plant")  # the names --start-delay takes
DIAG_LINGER_S = 30.0  # the longest an ECU answers the end-of-run tester after the run (the read takes well under a second)
EXTERNAL = "external"  # --controller/--brakes external: no such node; one the user starts speaks only the DBC
END_GRACE_S = 10.0  # after the plant has ended the run, the others have this long to follow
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
    diag: str = ""  # "read" ("read-clear"): the brake ECU's DTCs read (and cleared, and read again) over UDS at the end
    restbus: bool = False  # the signal map's [restbus] on the bus: its node in real time, the plant in lockstep (hil.nodes.restbus_node)

    @property
    def label(self) -> str:
        return self.controller_name or self.controller


def _argvs(plan: RunPlan, out: Path, run_id: str) -> tuple[list[str], dict[str, list[str]]]:
    mapped = [] if plan.signal_map is None else ["--signal-map", str(plan.signal_map)]
    common = ["--bus", plan.bus, "--scenario", plan.scenario, "--mode", plan.mode, "--dbc", str(plan.dbc),
              "--startup-timeout", str(plan.startup_timeout_s), "--run-id", run_id, *mapped]  # fmt: skip
    argvs = {}
    if plan.brakes == "ecu":
        argvs["brake-ecu"] = ["brake-ecu", *common, "--out", str(out / "nodes")]
        if plan.diag:  # it answers the tester after the run's end, until the launcher has read it
            argvs["brake-ecu"] += ["--linger", str(DIAG_LINGER_S)]
    if plan.controller != EXTERNAL:  # external: one started apart answers at the start barrier
        argvs["controller"] = ["controller", *common, "--controller", plan.controller, "--out", str(out / "nodes")]
    if plan.restbus and plan.mode == "realtime":  # in lockstep the plant sends it (hil.nodes.restbus_node)
        argvs["restbus"] = ["restbus", *common, "--out", str(out / "nodes")]
    # the plant takes BRAKE_STATUS from whichever ECU is on the bus: the rig's node or one apart
    argvs["plant"] = ["plant", *common, "--brakes", "ecu" if plan.brakes == EXTERNAL else plan.brakes, "--out", str(out),
                      *(["--restbus"] if plan.restbus else [])]  # fmt: skip
    for name, argv in argvs.items():
        if name == "restbus":  # its values are the bus's: the recorder's frames carry them (hil.recording)
            continue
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
            keep_off_plant_cpu(proxy.proc.pid)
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
    nodes: list[NodeProcess] = []
    losses = Losses()
    phases = Phases()
    with StopRequest() as stop:
        status, reason, plant = _run_nodes(plan, nodes, losses, stop)
    recorder_ready = nodes[0].ready_at if nodes else None
    phases.span("recorder_start_s", phases.t0, recorder_ready)
    if plant is not None:
        phases.span("nodes_start_and_barrier_s", recorder_ready, plant.first_progress_at)
        phases.span("run_s", plant.first_progress_at, plant.ended_at)
        phases.span("nodes_exit_s", plant.ended_at, time.monotonic())
    for n in nodes:  # an exit supervision did not catch (the recorder dying at the very end, a node's disk)
        if not n.reported and (n.proc.returncode == IO_ERROR_EXIT or n.name != "plant" and n.proc.returncode not in (0, None)):
            losses.account(n, after_end=True)
    if status in (RunStatus.COMPLETED, RunStatus.ABORTED) and (losses.lost or losses.io_errors):
        status, reason = losses.status(status)
    result = gather(plan, out, plan.run_id, status, reason, losses, phases)
    result["exit_codes"] = {n.name: n.proc.returncode for n in nodes}
    if result["status"] != RunStatus.COMPLETED:
        code = 128 + stop.signum if stop.signum else 1
        raise RunFailed(f"run {result['status']}: {result['status_reason']} (the run's files are in {out})", code, result)
    return result


def _before_fork(plan: RunPlan) -> None:
    """Where the nodes are forked, what each would load for itself, once, here (hil.nodes.warmup)."""
    if not can_fork():
        return
    from hil.bus.codec import load_codec
    from hil.nodes.warmup import before_fork

    before_fork(load_scenario(plan.scenario), None if plan.controller == EXTERNAL else plan.controller,
                load_codec(plan.dbc, plan.signal_map), realtime=plan.mode == "realtime",
                brakes="internal" if plan.brakes == "internal" else "ecu", recording=True)  # fmt: skip


def _read_dtcs(plan: RunPlan, out: Path, nodes: list[NodeProcess]) -> None:
    """The brake ECU's DTCs over UDS, through hil diag's tester, into dtcs.json (an ECU that does
    not answer: the error, one line); then the rig's own ECU is told to stop lingering."""
    from hil.diag.client import read_for_run

    doc = read_for_run(plan.bus, clear=plan.diag == "read-clear")
    try:
        folder.write_json(doc, out / "dtcs.json", plan.run_id)
    except OSError as exc:
        print(f"hil run: dtcs.json: {exc}", file=sys.stderr, flush=True)
    if doc.get("error"):
        print(f"hil run: the brake ECU's DTCs: {doc['error']}", file=sys.stderr, flush=True)
    for n in nodes:
        if n.name == "brake-ecu":
            n.terminate()


def _run_nodes(plan: RunPlan, nodes: list[NodeProcess], losses: Losses, stop: StopRequest) -> tuple[RunStatus, str, NodeProcess | None]:
    """The recorder, then the nodes under supervision, until the run is over and every node is
    reaped, whatever happened; the run's status and reason as far as the nodes go, and the plant."""
    out = Path(plan.out)
    fds = () if plan.lock_fd is None else (plan.lock_fd,)
    recorder_argv, argvs = _argvs(plan, out, plan.run_id)
    status, reason, plant = RunStatus.COMPLETED, "", None
    try:
        (out / "logs").mkdir(parents=True, exist_ok=True)
        (out / "recordings").mkdir(exist_ok=True)
        folder.reserve(out)
        # first what the nodes would each load, then the recorder: forked after it, the recorder
        # too starts with python-can, cantools and the codec in memory (it had imported them
        # itself, beside this: about a second of CPU on the host, 20 s in the vcan tier's VM)
        _before_fork(plan)
        nodes.append(NodeProcess("record", recorder_argv, out / "logs", pass_fds=fds))
        nodes[0].wait_ready(plan.startup_timeout_s)
        if stop.signum:
            raise KeyboardInterrupt
        bar = Progress(plan.duration_s or load_scenario(plan.scenario).max_time_s, f"{plan.label} {plan.mode}", unit="s simulated")
        watch = Watch(argvs, dict(plan.start_delays), out / "logs", fds, plan.mode, plan.silent_s, plan.verbose, bar)
        plant = Supervisor(watch, nodes, losses, stop).run()
        if stop.signum:
            status, reason = RunStatus.INTERRUPTED, f"{stop.name} to hil run: the nodes were stopped in order"
            stop_in_order(nodes)
        else:
            for n in nodes:  # a silent node will not follow the end: no grace to wait out
                if n.name in losses.silent:
                    n.close()
            if plan.diag and plan.brakes != "internal":
                for n in nodes:  # the others follow the end first: the tester's frames are in no node's counts, nor in bus.log
                    if n.name != "brake-ecu":
                        n.wait(END_GRACE_S)
                _read_dtcs(plan, out, nodes)
            stop_in_order(nodes, wait_first_s=END_GRACE_S)  # they follow the plant's end
            if plant.proc.returncode not in (0, IO_ERROR_EXIT) and not losses.lost:
                status, reason = RunStatus.ABORTED, f"the plant ended with {plant.exit_text()}: {plant.tail()}"
    except BaseException as exc:  # KeyboardInterrupt, a node that never got ready, a disk that refuses...
        stop_in_order(nodes)
        if isinstance(exc, OSError):
            losses.io_errors.append(f"hil run: {exc}")
        status = RunStatus.INTERRUPTED if isinstance(exc, KeyboardInterrupt) else RunStatus.ABORTED
        reason = str(exc) or type(exc).__name__
    finally:
        for n in nodes:
            n.close()  # reaped, whatever happened
            if plan.verbose:
                n.echo()  # what it wrote on its way out
    return status, reason, plant
