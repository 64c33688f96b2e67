"""``hil run``'s engine: start the nodes as processes, watch them, gather their outputs.

The recorder starts first and says READY once its bus is open, so it sees every frame of the
run. Then the brake ECU, the controller and the plant start together (or each after its
``start_delays`` entry): they meet at the plant's start barrier on the bus (``hil.nodes.plant``),
which waits for every peer up to ``startup_timeout_s`` however slow the machine is. The plant
ends the run (PLANT_STATUS.Phase) and every other node exits on that; a node that does not is
stopped with SIGTERM, then SIGKILL. A controller or brake ECU that exits before the plant is
reported by name with its exit status and the end of its log, and the plant is told to stop.
Each node's stderr goes to DIR/logs/<node>.log.
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from hil.bus.codec import load_codec
from hil.errors import HilError, PeerLostError
from hil.nodes.base import STARTUP_TIMEOUT_S
from hil.runs.recording.stream import new_recording_id
from hil.runs.plot import plot_runs
from hil.runs.progress import Progress
from hil.runs.runfolder import read_timeseries
from hil.scenario import load_scenario
from hil.runs.timing import write_timing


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


class NodeProcess:
    def __init__(self, name: str, argv: list[str], logs: Path):
        self.name = name
        self.log_path = logs / f"{name}.log"
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "hil.cli", *argv], stdout=subprocess.PIPE, stderr=self._log, bufsize=0
        )

    def wait_ready(self, timeout_s: float = 60.0) -> None:
        """Wait for the node's READY line; read the pipe unbuffered so no line hides in a buffer."""
        fd = self.proc.stdout.fileno()
        seen = b""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            if not select.select([fd], [], [], left)[0]:
                break
            chunk = os.read(fd, 4096)
            if not chunk:
                self.proc.wait()
                raise HilError(f"node {self.name} exited with {self.proc.returncode} before it was ready: {self.tail()}")
            seen += chunk
            if b"READY\n" in seen:
                return
        raise PeerLostError(f"node {self.name} not ready within {timeout_s:.0f} s: {self.tail()}")

    def progress(self) -> float | None:
        """The last simulated time the node reported (``PROGRESS t`` lines), without blocking."""
        fd = self.proc.stdout.fileno()
        got = None
        while select.select([fd], [], [], 0)[0]:
            chunk = os.read(fd, 4096)
            if not chunk:
                break
            for line in chunk.decode(errors="replace").splitlines():
                if line.startswith("PROGRESS "):
                    try:
                        got = float(line.split()[1])
                    except (IndexError, ValueError):
                        pass
        return got

    def exit_text(self) -> str:
        rc = self.proc.returncode
        if rc is None:
            return "still running"
        if rc < 0:
            try:
                return f"killed by {signal.Signals(-rc).name}"
            except ValueError:
                return f"killed by signal {-rc}"
        return f"exit status {rc}"

    def tail(self, n: int = 3) -> str:
        if not self._log.closed:
            self._log.flush()
        lines = self.log_path.read_text().strip().splitlines()
        return " | ".join(lines[-n:]) if lines else "(no output)"

    def stop(self, grace_s: float) -> int:
        try:
            return self.proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            self.proc.terminate()
            try:
                return self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                return self.proc.wait()
        finally:
            self._log.close()
            self.proc.stdout.close()


def _stop_all(nodes: list[NodeProcess]) -> None:
    for n in nodes:
        if n.proc.poll() is None:
            n.proc.terminate()
    for n in nodes:
        n.stop(grace_s=5.0)


def _keep_off_plant_cpu(pid: int) -> None:
    """In real time the plant takes the last CPU for itself (see plant_node); everything else
    stays off it, so no kernel work of another process sits between the plant and a deadline."""
    n = os.cpu_count() or 1
    if n >= 2:
        try:
            os.sched_setaffinity(pid, set(range(n - 1)))
        except OSError:
            pass  # not permitted, or the process is gone: the run goes on, misses will show it


NODES = ("brake-ecu", "controller", "plant")  # the names --start-delay takes


def launch(plan: RunPlan) -> dict:
    out = Path(plan.out)
    (out / "logs").mkdir(parents=True, exist_ok=True)
    recordings = out / "recordings"
    recordings.mkdir(exist_ok=True)
    recording_id = new_recording_id()
    common = ["--bus", plan.bus, "--scenario", plan.scenario, "--mode", plan.mode, "--dbc", str(plan.dbc),
              "--startup-timeout", str(plan.startup_timeout_s), "--recording-id", recording_id]  # fmt: skip
    mapped = [] if plan.signal_map is None else ["--signal-map", str(plan.signal_map)]
    common += mapped
    argvs = {}
    if plan.brakes == "ecu":
        argvs["brake-ecu"] = ["brake-ecu", *common, "--out", str(out / "nodes")]
    argvs["controller"] = ["controller", *common, "--controller", plan.controller, "--out", str(out / "nodes")]
    argvs["plant"] = ["plant", *common, "--brakes", plan.brakes, "--out", str(out)]
    for name, argv in argvs.items():
        argv += ["--recording", str(recordings / f"{name}.rrd")]
    if plan.duration_s is not None:
        argvs["plant"] += ["--duration", str(plan.duration_s)]
    delays = dict(plan.start_delays)
    nodes: list[NodeProcess] = []
    failure: str | None = None
    try:
        recorder = NodeProcess("record", ["record", "--bus", plan.bus, "--dbc", str(plan.dbc), *mapped, "--out", str(out / "bus.log")], out / "logs")
        nodes.append(recorder)
        if plan.mode == "realtime":
            _keep_off_plant_cpu(recorder.proc.pid)
        recorder.wait_ready(plan.startup_timeout_s)
        t0 = time.monotonic()
        pending = sorted(argvs, key=lambda name: delays.get(name, 0.0))
        plant = None
        bar = Progress(plan.duration_s or load_scenario(plan.scenario).max_time_s, f"{plan.controller} {plan.mode}",
                       unit="s simulated")  # fmt: skip
        bar.note = "starting"
        while plant is None or plant.proc.poll() is None:
            if plant is not None and (t := plant.progress()) is not None:
                bar.update(t, note="")
            while pending and time.monotonic() - t0 >= delays.get(pending[0], 0.0):
                name = pending.pop(0)
                nodes.append(NodeProcess(name, argvs[name], out / "logs"))
                if name == "plant":
                    plant = nodes[-1]
                elif plan.mode == "realtime":
                    _keep_off_plant_cpu(nodes[-1].proc.pid)
            # a node that saw the end of the run exits 0 before the plant does; any other exit
            # (a peer it lost, a crash, a signal) is a node gone before the run ended
            dead = [n for n in nodes if n is not plant and n.proc.poll() not in (None, 0)]
            if dead:
                bar.close()
                failure = "; ".join(f"node {n.name} ended before the run did ({n.exit_text()}): {n.tail()}" for n in dead)
                _stop_all(nodes)
                break
            time.sleep(0.05)
        else:
            bar.close()
            plant_rc = plant.proc.returncode
            if plant_rc != 0 or not (out / "metrics.json").exists():
                failure = f"the plant node failed ({plant.exit_text()}): {plant.tail()}"
        codes = {n.name: n.stop(grace_s=10.0) for n in nodes}
    except BaseException:
        _stop_all(nodes)
        try:
            _record(plan, out, recording_id)  # what was recorded up to here is kept
        except Exception as exc:  # noqa: BLE001 - the first error is the one to report
            print(f"hil run: the recording could not be merged: {exc}", file=sys.stderr)
        raise
    result = _gather(plan, out, recording_id)
    result["exit_codes"] = codes
    if failure:
        raise HilError(f"{failure} (what the run left is in {out}; recording {result.get('recording')})")
    return result


def _gather(plan: RunPlan, out: Path, recording_id: str) -> dict:
    """What the nodes left, put together: timing.json, metrics.json with the controller's
    solve times, plot.png and the merged recording; each only from what exists, so a run that
    lost a node still leaves everything its survivors wrote."""
    result: dict = {}
    codec = load_codec(plan.dbc, plan.signal_map)
    if (out / "nodes").is_dir():
        result["timing"] = timing = write_timing(out, codec, plan.mode, plan.bus)
        if (out / "metrics.json").exists():
            metrics = json.loads((out / "metrics.json").read_text())
            metrics["controller"] = plan.controller
            for key in ("solve_time_p50_us", "solve_time_p99_us", "solve_time_max_us"):
                metrics[key] = timing["controller"].get(key)  # the controller's own measurements, every period
            (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
            result["metrics"] = metrics
    if (out / "timeseries.csv").exists():
        scenario = load_scenario(plan.scenario)
        plot_runs(
            [(f"{plan.controller} ({plan.mode}, bus)", read_timeseries(out / "timeseries.csv"))],
            runway_width_m=scenario.plant.runway.width_m,
            title=f"{scenario.name}: controller {plan.controller} on {plan.bus}, {plan.mode}, brakes {plan.brakes}",
            path=out / "plot.png",
        )
    result["recording"] = _record(plan, out, recording_id, codec)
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
