"""``hil run``'s engine: start the nodes as processes, wait for them, gather their outputs.

Order matters on a bus without retransmission: the recorder, the brake ECU and the controller
start first and each says READY once its bus is open; the plant starts last. The plant ends
the run (PLANT_STATUS.Phase) and every other node exits on that; a node that does not is
stopped with SIGTERM, then SIGKILL. Each node's stderr goes to DIR/logs/<node>.log.
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from hil.bus.codec import RigCodec
from hil.bus.dbc import load_database
from hil.errors import HilError, PeerLostError
from hil.runs.plot import plot_runs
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


def _keep_off_plant_cpu(pid: int) -> None:
    """In real time the plant takes the last CPU for itself (see plant_node); everything else
    stays off it, so no kernel work of another process sits between the plant and a deadline."""
    n = os.cpu_count() or 1
    if n >= 2:
        try:
            os.sched_setaffinity(pid, set(range(n - 1)))
        except OSError:
            pass  # not permitted, or the process is gone: the run goes on, misses will show it


def launch(plan: RunPlan) -> dict:
    out = Path(plan.out)
    (out / "logs").mkdir(parents=True, exist_ok=True)
    common = ["--bus", plan.bus, "--scenario", plan.scenario, "--mode", plan.mode, "--dbc", str(plan.dbc)]
    nodes: list[NodeProcess] = []
    try:
        order = [("record", ["record", "--bus", plan.bus, "--out", str(out / "bus.log")])]
        if plan.brakes == "ecu":
            order.append(("brake-ecu", ["brake-ecu", *common, "--out", str(out / "nodes")]))
        order.append(("controller", ["controller", *common, "--controller", plan.controller, "--out", str(out / "nodes")]))
        for name, argv in order:
            nodes.append(NodeProcess(name, argv, out / "logs"))
            if plan.mode == "realtime":
                _keep_off_plant_cpu(nodes[-1].proc.pid)
            nodes[-1].wait_ready()
        plant_argv = ["plant", *common, "--brakes", plan.brakes, "--out", str(out)]
        if plan.duration_s is not None:
            plant_argv += ["--duration", str(plan.duration_s)]
        plant = NodeProcess("plant", plant_argv, out / "logs")
        nodes.append(plant)
        plant.wait_ready()
        plant_rc = plant.proc.wait()
        codes = {n.name: n.stop(grace_s=10.0) for n in nodes}
    except BaseException:
        for n in nodes:
            if n.proc.poll() is None:
                n.proc.terminate()
        for n in nodes:
            n.stop(grace_s=2.0)
        raise
    if plant_rc != 0 or not (out / "metrics.json").exists():
        raise HilError(f"the plant node failed (exit {plant_rc}): {plant.tail()}")
    codec = RigCodec(load_database(plan.dbc))
    timing = write_timing(out, codec, plan.mode, plan.bus)
    metrics = json.loads((out / "metrics.json").read_text())
    metrics["controller"] = plan.controller
    ctrl = timing["controller"]
    for key in ("solve_time_p50_us", "solve_time_p99_us", "solve_time_max_us"):
        metrics[key] = ctrl.get(key)  # the controller's own measurements, every period
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    scenario = load_scenario(plan.scenario)
    plot_runs(
        [(f"{plan.controller} ({plan.mode}, bus)", read_timeseries(out / "timeseries.csv"))],
        runway_width_m=scenario.plant.runway.width_m,
        title=f"{scenario.name}: controller {plan.controller} on {plan.bus}, {plan.mode}, brakes {plan.brakes}",
        path=out / "plot.png",
    )
    return {"metrics": metrics, "timing": timing, "exit_codes": codes}
