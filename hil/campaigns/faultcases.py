"""The fault campaign (``hil faults``): each case a real ``hil run`` (real processes on
udp_multicast), with a ``[faults]`` scenario or an outside action (SIGKILL of a node, SIGTERM to
``hil run``, a babbling node), judged from what the run left (``hil.campaigns.fault_judges``).

The caller puts this process in a private network namespace first (as ``hil run`` does), so the
babbling node and the bus watcher share the rig's bus. The cases run one after the other: they
share the multicast group.

Times: t = 10 s is the plant's simulated time, read live from its PLANT_STATUS.SimTime by a
watcher on the bus (a receiver only); the action is taken the moment it is seen.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Callable

from hil.artefacts.tables import markdown_table
from hil.bus.codec import RigCodec
from hil.campaigns import fault_judges as judges
from hil.campaigns.fault_judges import Evidence
from hil.nodes.process import node_role

BUS = "udp_multicast"
RUN_TIMEOUT_S = 240.0  # wall time one case may take before it is stopped and failed


@dataclass(frozen=True)
class Case:
    name: str
    mode: str
    faults: str = ""  # the [faults] table, TOML
    duration_s: float | None = None
    action: str = ""  # "", "kill:<node>", "sigterm", "babble"
    at_s: float = 10.0  # simulated time of the action
    expected: str = ""
    judge: Callable[[Evidence, dict], None] | None = None  # hil.campaigns.fault_judges
    # the DTCs the brake ECU must have confirmed at the run's end (read over UDS: hil run --diag),
    # exactly these; None where no read can be had (the ECU killed, hil run stopped by a signal)
    dtcs: tuple[str, ...] | None = ()
    signal_map: str = ""  # a shipped example map (dbc/examples), where the case needs the supplier's bus


CASES = (
    # lockstep: the same loss pattern every time (the seed), and the plant holds a lost period's
    # command exactly as its supervision says, so the result is a property of the faults alone
    Case("loss-5pct", "lockstep", "seed = 1\nsensor_loss_probability = 0.05\n", judge=judges.loss,
         expected="stays on the runway; every lost frame missing at the controller"),
    Case("corrupt-1000", "lockstep", "seed = 1\ncorrupt_frames = 1000\ncorrupt_probability = 0.1\n", judge=judges.corrupt,
         expected="1000 injected; each receiver rejects each as crc; none received"),
    # real time: the controller's sensor time-out is a wall-clock one; lockstep has none
    # the ECU's wheel speeds stop with the sensors: C1015 (its commands go on, the controller's safe ones)
    Case("sensor-stop-10s", "realtime", "seed = 1\nsensor_stop_s = 10.0\n", duration_s=12.0, judge=judges.sensor_stop,
         expected=f"safe command within {judges.STALE_AFTER_S * 1e3:.0f} ms + 3 cycles of the last sensor frame; DTC C1015",
         dtcs=("C1015",)),
    # a dead controller: the ECU's commands stop (C1012) in real time; in lockstep the plant ends the
    # run at once and the ECU, stepped by the commands, steps no more: nothing to confirm
    *(Case(f"kill-{node}-{mode}", mode, duration_s=14.0, action=f"kill:{node}", judge=judges.killed(node),
           expected="exit non-zero; dead node named; folder complete; plant safe; no process left"
                    + ("; DTC C1012" if (node, mode) == ("controller", "realtime") else ""),
           dtcs=None if node == "brake-ecu" else ("C1012",) if (node, mode) == ("controller", "realtime") else ())
      for node in ("controller", "brake-ecu", "record") for mode in ("realtime", "lockstep")),
    # the emulated ECU's left (high-mu) brake loses its hydraulics at 3 s: physics, not frames, so
    # lockstep and exact; the ECU sees the brake short of its model and confirms C1014
    Case("brake-left-hydraulic-3s", "lockstep", "[[faults.brake]]\nside = \"left\"\nfrom_s = 3.0\n", duration_s=5.0,
         judge=judges.brake_failure("left", 3.0), dtcs=("C1014",),
         expected="DTC C1014 within 100 ms; the left brake gives nothing from +0.5 s; stays on the runway"),
    # weight on the left main gear lost at 3 s on the example supplier map's restbus: the frames
    # still come, saying the gear is off the ground; the emulated BSCU degrades (C1016)
    Case("restbus-wow-lost-3s", "lockstep", "[[faults.restbus]]\nmessage = \"LGCIU_WOW\"\nsignal = \"WOW_Left\"\nvalue = 0\n"
         "from_s = 3.0\n", duration_s=5.0, judge=judges.aircraft_data_lost(3.0), dtcs=("C1016",), signal_map="supplier_ecu.toml",
         expected="DTC C1016 within 120 ms; degraded, symmetric braking to the end; stays on the runway"),
    Case("sigterm-hil-run", "realtime", duration_s=14.0, action="sigterm", judge=judges.sigterm,
         expected="exit 143 (128 + SIGTERM); folder complete; no process left", dtcs=None),
    Case("babble-2s", "realtime", duration_s=8.0, action="babble", at_s=3.0, judge=judges.babble,
         expected="exit 0; every node counts the babble; every receiver takes >= 95 % of each message"),
)


def case_names() -> list[str]:
    return [c.name for c in CASES]


def run_fault_campaign(out: Path, chosen: list[str], controller: str, scenario: str, say=None) -> list[dict]:
    """Run the ``chosen`` cases into ``out`` (each its own run folder), write faults.json and
    faults.md there, and return the campaign's rows: a run of some cases updates their rows of
    an earlier campaign's table in the same folder, in the campaign's order."""
    say = say or (lambda text: print(text, flush=True))
    names = case_names()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base = (resources.files("hil.config") / "scenarios" / f"{scenario}.toml").read_text(encoding="utf-8")
    rows = []
    for i, case in enumerate(c for c in CASES if c.name in chosen):
        say(f"[{i + 1}/{len(chosen)}] {case.name} ({case.mode}) ...")
        try:
            row = run_case(case, out, base, controller)
        except Exception as exc:  # noqa: BLE001 - a broken case is recorded; the campaign goes on
            row = {"case": case.name, "mode": case.mode, "expected": case.expected, "passed": False,
                   "notes": f"harness error: {type(exc).__name__}: {exc}"}  # fmt: skip
        rows.append(row)
        say(f"    {'PASS' if row['passed'] else 'FAIL'}: {row.get('notes', '')}")
    if len(chosen) < len(names) and (out / "faults.json").exists():
        # a run of some cases updates their rows of the campaign's table, in the campaign's order
        kept = {r["case"]: r for r in json.loads((out / "faults.json").read_text()) if r.get("case") in names}
        kept.update({r["case"]: r for r in rows})
        rows = [kept[n] for n in names if n in kept]
    (out / "faults.json").write_text(json.dumps(rows, indent=2) + "\n")
    (out / "faults.md").write_text(markdown(rows))
    return rows


# ---------------------------------------------------------------------------------- one case
class BusWatch(threading.Thread):
    """A receiver on the rig's bus: the plant's simulated time from PLANT_STATUS.SimTime, and a
    callback once it reaches ``at_s``."""

    def __init__(self, at_s: float | None, action):
        super().__init__(daemon=True)
        from hil.bus.transport import open_bus, parse_bus_spec

        self.codec = RigCodec()
        self.bus = open_bus(parse_bus_spec(BUS))
        self.status_id = self.codec.frame_id("PLANT_STATUS")
        self.at_s, self.action = at_s, action
        self.sim_t = 0.0
        self.fired_at: tuple[float, float] | None = None  # (sim time, wall time) of the action
        self.error: BaseException | None = None
        self._halt = threading.Event()

    def run(self) -> None:
        try:
            while not self._halt.is_set():
                msg = self.bus.recv(0.05)
                if msg is None or msg.arbitration_id != self.status_id:
                    continue
                dec = self.codec.decode(msg)
                if dec.ok and dec.values["Phase"] == 1:  # ROLLING
                    self.sim_t = dec.values["SimTime"]
                    if self.at_s is not None and self.fired_at is None and self.sim_t >= self.at_s - 1e-9:
                        self.fired_at = (self.sim_t, time.monotonic())
                        self.action()
        except BaseException as exc:  # noqa: BLE001 - surfaced by the case, never lost
            self.error = exc

    def stop(self) -> None:
        self._halt.set()
        self.join(5.0)
        self.bus.shutdown()


def _procs_of(out: Path) -> list[tuple[int, list[str]]]:
    """(pid, argv) of every process whose command line names this run folder (the run's nodes)."""
    found = []
    key = str(out)
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            argv = (d / "cmdline").read_bytes().decode(errors="replace").split("\0")
        except OSError:
            continue
        if "hil.cli" in argv and any(a == key or a.startswith(key + "/") for a in argv):
            argv = [a for a in argv if a]
            if (role := node_role(int(d.name))) is not None:  # a forked node has its launcher's argv: its name says
                argv = ["hil.cli", role, *argv[argv.index("hil.cli") + 2:]]
            found.append((int(d.name), argv))
    return found


def _node_pid(out: Path, role: str) -> int | None:
    for pid, argv in _procs_of(out):
        i = argv.index("hil.cli")
        if len(argv) > i + 1 and argv[i + 1] == role:
            return pid
    return None


def run_case(case: Case, root: Path, base_toml: str, controller: str) -> dict:
    out = root / case.name
    if out.exists():
        shutil.rmtree(out)  # this campaign's own earlier output
    scen_dir = root / "scenarios"
    scen_dir.mkdir(exist_ok=True)
    scenario = scen_dir / f"{case.name}.toml"
    scenario.write_text(base_toml + (f"\n[faults]\n{case.faults}" if case.faults else ""))
    cmd = [sys.executable, "-m", "hil.cli", "run", "--scenario", str(scenario), "--controller", controller, "--bus", BUS,
           "--mode", case.mode, "--brakes", "ecu", "--diag", "read", "--out", str(out)]  # fmt: skip
    if case.duration_s is not None:
        cmd += ["--duration", str(case.duration_s)]
    codec = None
    if case.signal_map:
        from hil.bus.codec import load_codec
        from hil.bus.dbc import shipped

        cmd += ["--signal-map", str(shipped("examples") / case.signal_map)]
        codec = load_codec(None, shipped("examples") / case.signal_map)
    console = root / f"{case.name}.console.txt"
    state: dict = {"pid": None, "babble": None}
    proc: subprocess.Popen | None = None

    def act() -> None:
        kind, _, node = case.action.partition(":")
        if kind == "kill":
            pid = _node_pid(out, node)
            state["pid"] = pid
            if pid is not None:
                os.kill(pid, signal.SIGKILL)
        elif kind == "sigterm":
            state["pid"] = proc.pid
            proc.send_signal(signal.SIGTERM)
        elif kind == "babble":
            state["babble"] = subprocess.Popen([sys.executable, "-m", "hil.inject.babble", "--bus", BUS, "--duration", "2"],
                                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip

    watch = BusWatch(case.at_s if case.action else None, act)
    watch.start()
    start = time.monotonic()
    with open(console, "w") as fh:
        proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT)
        try:
            rc = proc.wait(RUN_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            rc = proc.wait()
    ended = time.monotonic()
    watch.stop()
    babble_text = ""
    if state["babble"] is not None:
        babble_text = state["babble"].communicate(timeout=30)[0]
    time.sleep(1.0)  # a node stopped by the launcher has this long to be gone
    left = _procs_of(out)
    for pid, _ in left:  # started by this campaign (through hil run): end them, by pid
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    run = judges.RunView(out, console.read_text(), rc, codec)
    row = {"case": case.name, "mode": case.mode, "expected": case.expected, "exit_code": rc,
           "left_processes": [" ".join(a[2:5]) for _, a in left], "wall_s": round(ended - start, 1)}  # fmt: skip
    row.update(run.headline())
    if watch.error is not None:
        row["notes"] = f"bus watch failed: {watch.error}"
    case.judge(judges.Evidence(run, case.at_s, watch.fired_at, ended, state["pid"], babble_text), row)
    judges.dtcs(out, case.dtcs, row)
    return judges.verdict(row)


COLUMNS = ("case", "mode", "injected", "detected", "reaction_s", "left_runway", "max_abs_lateral_m", "recorder_frames_lost",
           "dtcs", "exit_code", "passed")  # fmt: skip


def markdown(rows: list[dict]) -> str:
    def cell(v) -> str:
        if isinstance(v, float):
            return f"{v:.3f}"
        if isinstance(v, list):
            return ", ".join(map(str, v)) or "none"
        return "-" if v is None else str(v)

    lines = [markdown_table(COLUMNS, [[cell(r.get(c)) for c in COLUMNS] for r in rows]).rstrip("\n")]
    lines += ["", "Expectations and notes:", ""]
    lines += [f"- **{r['case']}**: {r.get('expected', '')}. {r.get('notes', '')}" for r in rows]
    return "\n".join(lines) + "\n"
