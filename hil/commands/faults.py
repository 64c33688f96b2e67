"""``hil faults``: the fault campaign. Each case is a real ``hil run`` (real processes on
udp_multicast), with a ``[faults]`` scenario or an outside action (SIGKILL of a node, SIGTERM to
``hil run``, a babbling node), judged from what the run left: nodes/*.json, bus.log, metrics.json
and the exit status. Writes DIR/faults.json, DIR/faults.md and each case's run folder DIR/CASE.

The whole campaign runs inside one private network namespace (re-executed under ``unshare -n``
as ``hil run`` does), so the babbling node and the bus watcher share the rig's bus. The cases
run one after the other: they share the multicast group.

Times: t = 10 s is the plant's simulated time, read live from its PLANT_STATUS.SimTime by a
watcher on the bus (a receiver only); the action is taken the moment it is seen.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from hil.bus.codec import RigCodec
from hil.bus.netns import (
    in_private_netns,
    reexec_in_private_netns,
    setup_loopback_multicast,
)
from hil.errors import ConfigError
from hil.nodes.base import REALTIME_PEER_CYCLES

NETNS_MARKER = "HIL_NETNS"
BUS = "udp_multicast"
CYCLE_S = 0.01  # the rig DBC's sensor cycle (the campaign runs on it)
STALE_AFTER_S = REALTIME_PEER_CYCLES * CYCLE_S  # the controller's sensor time-out in real time
RUN_TIMEOUT_S = 240.0  # wall time one case may take before it is stopped and failed
SENSORS = ("WHEEL_SPEEDS", "INERTIAL", "RUNWAY_POSITION")
ROLE_OF = {"controller": "ctrl", "brake-ecu": "becu", "record": None}  # launcher name -> nodes/*.json stem


@dataclass(frozen=True)
class Case:
    name: str
    mode: str
    faults: str = ""  # the [faults] table, TOML
    duration_s: float | None = None
    action: str = ""  # "", "kill:<node>", "sigterm", "babble"
    at_s: float = 10.0  # simulated time of the action
    expected: str = ""


CASES = (
    # lockstep: the same loss pattern every time (the seed), and the plant holds a lost period's
    # command exactly as its supervision says, so the result is a property of the faults alone
    Case("loss-5pct", "lockstep", "seed = 1\nsensor_loss_probability = 0.05\n",
         expected="stays on the runway; every lost frame missing at the controller"),
    Case("corrupt-1000", "lockstep", "seed = 1\ncorrupt_frames = 1000\ncorrupt_probability = 0.1\n",
         expected="1000 injected; each receiver rejects each as crc; none received"),
    # real time: the controller's sensor time-out is a wall-clock one; lockstep has none
    Case("sensor-stop-10s", "realtime", "seed = 1\nsensor_stop_s = 10.0\n", duration_s=12.0,
         expected=f"safe command within {STALE_AFTER_S * 1e3:.0f} ms + 3 cycles of the last sensor frame"),
    *(Case(f"kill-{node}-{mode}", mode, duration_s=14.0, action=f"kill:{node}",
           expected="exit non-zero; dead node named; folder complete; plant safe; no process left")
      for node in ("controller", "brake-ecu", "record") for mode in ("realtime", "lockstep")),
    Case("sigterm-hil-run", "realtime", duration_s=14.0, action="sigterm",
         expected="exit 143 (128 + SIGTERM); folder complete; no process left"),
    Case("babble-2s", "realtime", duration_s=8.0, action="babble", at_s=3.0,
         expected="exit 0; every node counts the babble; every receiver takes >= 95 % of each message"),
)


def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "faults",
        parents=[common],
        help="run the fault campaign: injected faults, killed nodes, a babbling node; a table of what was detected",
        description="Run each fault case as a real hil run (udp_multicast in a private network namespace) and "
        "write DIR/faults.json, DIR/faults.md and each case's run folder under DIR. Exit 0 if every case met its "
        "expectation, else 1.",
    )
    p.add_argument("--out", type=Path, required=True, help="campaign folder to write")
    p.add_argument("--cases", default="all", help=f"comma-separated case names, or all: {', '.join(c.name for c in CASES)}")
    p.add_argument("--controller", default="mpc", help="controller of every case (default: mpc)")
    p.add_argument("--scenario", default="paper-0.9-0.3", help="built-in scenario the cases start from (default: paper-0.9-0.3)")
    p.set_defaults(func=run)


def _argv(args) -> list[str]:
    return ["faults", "--out", str(args.out), "--cases", args.cases, "--controller", args.controller, "--scenario", args.scenario] + (
        ["--debug"] if args.debug else [])  # fmt: skip


def run(args) -> int:
    names = [c.name for c in CASES]
    chosen = names if args.cases == "all" else [n.strip() for n in args.cases.split(",") if n.strip()]
    bad = [n for n in chosen if n not in names]
    if bad or not chosen:
        raise ConfigError("--cases", "case", f"all or names among {', '.join(names)}", args.cases)
    from hil.scenario import builtin_names

    if args.scenario not in builtin_names():
        raise ConfigError("--scenario", "scenario", f"a built-in scenario ({', '.join(builtin_names())})", args.scenario)
    if not in_private_netns():
        return reexec_in_private_netns(_argv(args), env_marker=NETNS_MARKER)
    setup_loopback_multicast()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    base = (resources.files("hil") / "scenarios" / f"{args.scenario}.toml").read_text(encoding="utf-8")
    rows = []
    t0 = time.monotonic()
    for i, case in enumerate(c for c in CASES if c.name in chosen):
        print(f"[{i + 1}/{len(chosen)}] {case.name} ({case.mode}) ...", flush=True)
        try:
            row = run_case(case, out, base, args.controller)
        except Exception as exc:  # noqa: BLE001 - a broken case is recorded; the campaign goes on
            row = {"case": case.name, "mode": case.mode, "expected": case.expected, "passed": False,
                   "notes": f"harness error: {type(exc).__name__}: {exc}"}  # fmt: skip
        rows.append(row)
        print(f"    {'PASS' if row['passed'] else 'FAIL'}: {row.get('notes', '')}", flush=True)
    if args.cases != "all" and (out / "faults.json").exists():
        # a run of some cases updates their rows of the campaign's table, in the campaign's order
        kept = {r["case"]: r for r in json.loads((out / "faults.json").read_text()) if r.get("case") in names}
        kept.update({r["case"]: r for r in rows})
        rows = [kept[n] for n in names if n in kept]
    (out / "faults.json").write_text(json.dumps(rows, indent=2) + "\n")
    table = markdown(rows)
    (out / "faults.md").write_text(table)
    print(table)
    passed = sum(r["passed"] for r in rows)
    print(f"{passed}/{len(rows)} cases met their expectation in {time.monotonic() - t0:.0f} s -> {out / 'faults.json'}, {out / 'faults.md'}")
    return 0 if passed == len(rows) else 1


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
            found.append((int(d.name), [a for a in argv if a]))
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
           "--mode", case.mode, "--brakes", "ecu", "--out", str(out)]  # fmt: skip
    if case.duration_s is not None:
        cmd += ["--duration", str(case.duration_s)]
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
            state["babble"] = subprocess.Popen([sys.executable, "-m", "hil.bus.faults", "babble", "--bus", BUS, "--duration", "2"],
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
    run = RunView(out, console.read_text(), rc)
    row = {"case": case.name, "mode": case.mode, "expected": case.expected, "exit_code": rc,
           "left_processes": [" ".join(a[2:5]) for _, a in left], "wall_s": round(ended - start, 1)}  # fmt: skip
    row.update(run.headline())
    if watch.error is not None:
        row["notes"] = f"bus watch failed: {watch.error}"
    judge(case, run, row, watch, state, ended, babble_text)
    return row


# ---------------------------------------------------------------------------------- evidence
@dataclass
class RunView:
    """What a run left, read once."""

    out: Path
    console: str
    rc: int
    nodes: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    frames: list = field(default_factory=list)

    def __post_init__(self):
        import can

        for p in sorted((self.out / "nodes").glob("*.json")):
            self.nodes[p.stem] = json.loads(p.read_text())
        if (self.out / "metrics.json").exists():
            self.metrics = json.loads((self.out / "metrics.json").read_text())
        if (self.out / "bus.log").exists():
            try:
                with can.LogReader(str(self.out / "bus.log")) as reader:
                    self.frames = [m for m in reader if not m.is_error_frame]
            except Exception:  # noqa: BLE001 - a log cut by SIGKILL may end mid-line
                self.frames = self._lenient_read()

    def _lenient_read(self) -> list:
        import can

        frames = []
        for line in (self.out / "bus.log").read_text(errors="replace").splitlines():
            try:
                ts, _ch, frame = line.split()
                fid, data = frame.split("#")
                frames.append(can.Message(timestamp=float(ts.strip("()")), arbitration_id=int(fid, 16), data=bytes.fromhex(data), is_extended_id=False))
            except ValueError:
                continue
        return frames

    def faults(self, node: str = "plant") -> dict:
        return self.nodes.get(node, {}).get("faults_injected", {})

    def by_message(self, node: str = "plant") -> dict:
        return self.nodes.get(node, {}).get("faults_by_message", {})

    def headline(self) -> dict:
        m = self.metrics
        return {"left_runway": m.get("left_runway"), "max_abs_lateral_m": m.get("max_abs_lateral_m"),
                "end_reason": m.get("end_reason"), "status": m.get("status"),
                "recorder_frames_lost": self.frames_lost()}  # fmt: skip

    def frames_lost(self) -> int | None:
        """Frames the senders put on the bus (nodes/*.json: sent and announced, less the frames
        their injector dropped, plus its duplicates, less sends the queue refused) minus the
        rig's frames in bus.log. Not counted: what is sent after the recorder's end-of-run
        frame (the plant repeats the end twice, the controller's FINISHED, in real time the
        answers then in flight: see ``tail``). None when bus.log is missing."""
        if not (self.out / "bus.log").exists():
            return None
        codec = RigCodec()
        ids = {codec.frame_id(m): m for m in codec.message_names()}
        logged: dict[str, int] = {}
        for f in self.frames:
            if f.arbitration_id in ids:
                logged[ids[f.arbitration_id]] = logged.get(ids[f.arbitration_id], 0) + 1
        ended = bool(self.frames) and self._is_end(codec, self.frames[-1])
        realtime = self.metrics.get("mode") == "realtime"
        lost = 0
        for st in self.nodes.values():
            for msg, n in st.get("sent", {}).items():
                by = st.get("faults_by_message", {}).get(msg, {})
                put = n + st.get("announced", {}).get(msg, 0) - by.get("loss", 0) - by.get("stop", 0) - by.get("delay", 0)
                put += by.get("duplicate", 0) - st.get("tx_dropped", {}).get(msg, 0)
                tail = 0
                if ended:
                    tail = {"PLANT_STATUS": 2, "CTRL_STATUS": 1}.get(msg, 0) + (1 if realtime and msg not in ("PLANT_STATUS",) else 0)
                lost += max(0, put - logged.get(msg, 0) - tail)
        return lost

    @staticmethod
    def _is_end(codec: RigCodec, frame) -> bool:
        if frame.arbitration_id != codec.frame_id("PLANT_STATUS"):
            return False
        dec = codec.decode(frame)
        return dec.ok and dec.values["Phase"] >= 2


def _decode_all(frames: list) -> list:
    codec = RigCodec()
    return [(f, codec.decode(f)) for f in frames]


def _need(row: dict, ok: bool, why: str) -> None:
    if not ok:
        row.setdefault("failed", []).append(why)


def judge(case: Case, run: RunView, row: dict, watch: BusWatch, state: dict, ended: float, babble_text: str) -> None:
    name = case.name
    if name == "loss-5pct":
        inj = run.faults().get("loss", 0)
        plant, ctrl = run.nodes.get("plant", {}), run.nodes.get("ctrl", {})
        missing = sum(plant.get("sent", {}).get(m, 0) - ctrl.get("received", {}).get(m, 0) - sum(ctrl.get("rejected", {}).get(m, {}).values())
                      for m in SENSORS)  # fmt: skip
        sent = sum(plant.get("sent", {}).get(m, 0) for m in SENSORS)
        row.update(injected=inj, detected=missing, reaction_s=None)
        p = 0.05
        sigma = math.sqrt(sent * p * (1 - p)) if sent else 0.0
        _need(row, run.rc == 0, f"exit {run.rc}")
        _need(row, row["left_runway"] is False, f"left_runway {row['left_runway']}")
        _need(row, missing == inj, f"{missing} frames missing at the controller, {inj} injected")
        _need(row, abs(inj - p * sent) <= 4 * sigma, f"{inj} lost of {sent}: outside 5 % +- 4 sigma ({sigma:.0f})")
        row["notes"] = f"{inj} of {sent} sensor frames lost ({inj / max(sent, 1):.2%})"
    elif name == "corrupt-1000":
        inj = run.faults().get("corrupt", 0)
        by = run.by_message()
        problems = []
        detected = 0
        for node, st in run.nodes.items():
            for m in SENSORS:
                if m not in st.get("supervision", {}):
                    continue  # not a receiver of m
                crc = st.get("rejected", {}).get(m, {}).get("crc", 0)
                want = by.get(m, {}).get("corrupt", 0)
                detected += crc if node == "ctrl" else 0
                if crc != want:
                    problems.append(f"{node} {m}: {crc} crc rejections, {want} corrupted")
        on_bus = sum(1 for _, d in _decode_all(run.frames) if d.reason == "crc")
        plant, ctrl = run.nodes.get("plant", {}), run.nodes.get("ctrl", {})
        # received = sent - lost - corrupted - rejected otherwise: no corrupted frame among the accepted
        acted = sum(ctrl.get("received", {}).get(m, 0) - (plant.get("sent", {}).get(m, 0) - by.get(m, {}).get("corrupt", 0)
                    - sum(v for k, v in ctrl.get("rejected", {}).get(m, {}).items() if k != "crc")) for m in SENSORS)  # fmt: skip
        row.update(injected=inj, detected=detected, reaction_s=None)
        _need(row, run.rc == 0, f"exit {run.rc}")
        _need(row, inj == 1000, f"{inj} injected, 1000 asked (did the run end first?)")
        _need(row, not problems, "; ".join(problems))
        _need(row, on_bus == inj, f"{on_bus} bad-CRC frames in bus.log, {inj} injected")
        _need(row, acted <= 0, f"{acted} more sensor frames received by the controller than sound ones sent")
        row["notes"] = f"{inj} corrupted; controller rejected {detected} as crc; bus.log holds {on_bus} bad-CRC frames"
    elif name == "sensor-stop-10s":
        dec = _decode_all(run.frames)
        sensors = [(f, d) for f, d in dec if d.name in SENSORS]
        last = sensors[-1] if sensors else None
        first_cmd = first_status = None
        if last is not None:
            for f, d in dec:
                if f.timestamp <= last[0].timestamp or not d.ok:
                    continue
                # the safe state's first command counts on from the last set answered; a late
                # answer to an earlier set carries an older counter
                if first_cmd is None and d.name == "BRAKE_TORQUE_CMD" and d.counter == (last[1].counter + 1) % 16:
                    first_cmd = (f, d)
                if first_status is None and d.name == "CTRL_STATUS" and d.values["Mode"] == 2 and int(d.values["FaultFlags"]) & 1:
                    first_status = (f, d)
        reaction = None if first_cmd is None or last is None else first_cmd[0].timestamp - last[0].timestamp
        status_s = None if first_status is None or last is None else first_status[0].timestamp - last[0].timestamp
        symmetric = first_cmd is not None and first_cmd[1].values["LeftBrakeTorqueCmd"] == first_cmd[1].values["RightBrakeTorqueCmd"]
        row.update(injected=run.faults().get("stop", 0), detected=int(first_status is not None),
                   reaction_s=None if reaction is None else round(reaction, 4))  # fmt: skip
        limit = STALE_AFTER_S + 3 * CYCLE_S
        _need(row, run.rc == 0, f"exit {run.rc}")
        _need(row, reaction is not None and reaction <= limit, f"first safe command {reaction} s after the last sensor frame (limit {limit:.3f} s)")
        _need(row, symmetric, "the first command after the time-out is not symmetric braking")
        _need(row, first_status is not None, "no CTRL_STATUS Mode SAFE with SENSOR_STALE")
        row["notes"] = (f"last sensor frame in the 100 ms after sim t = {_sim_time(dec, last):.2f} s; first safe command after {reaction and reaction * 1e3:.1f} ms, "
                        f"CTRL_STATUS SAFE|SENSOR_STALE after {status_s and status_s * 1e3:.1f} ms")  # fmt: skip
    elif case.action.startswith("kill:"):
        node = case.action.split(":", 1)[1]
        stem = ROLE_OF[node]
        named = f"node {node}" in run.console and ("SIGKILL" in run.console or "signal 9" in run.console)
        reaction = None if watch.fired_at is None else ended - watch.fired_at[1]
        row.update(injected=int(state["pid"] is not None), detected=int(named), reaction_s=None if reaction is None else round(reaction, 2))
        must = ["metrics.json", "timing.json", "bus.log", "timeseries.csv", "recording.rrd", "nodes/plant.json"]
        must += [f"nodes/{s}.json" for s in ("ctrl", "becu") if s != stem]
        missing = [f for f in must if not (run.out / f).exists()]
        plant = run.nodes.get("plant", {})
        timeouts = plant.get("command_timeouts")
        _need(row, state["pid"] is not None, f"no {node} process found to kill at t = {case.at_s} s")
        _need(row, run.rc not in (0, None), f"exit {run.rc}")
        _need(row, named, f"hil run's output does not name node {node} killed by SIGKILL")
        _need(row, not missing, f"missing {', '.join(missing)}")
        _need(row, bool(plant) and row["left_runway"] is False, f"plant: stats {'present' if plant else 'missing'}, left_runway {row['left_runway']}")
        _need(row, not row["left_processes"], f"left running: {row['left_processes']}")
        at = f"{watch.fired_at[0]:.1f}" if watch.fired_at else "?"
        row["notes"] = f"killed pid {state['pid']} at sim t = {at} s; plant end {plant.get('end_reason')}, command timeouts {timeouts}; status {row['status']}"
    elif case.action == "sigterm":
        reaction = None if watch.fired_at is None else ended - watch.fired_at[1]
        row.update(injected=int(state["pid"] is not None), detected=int(run.rc != 0), reaction_s=None if reaction is None else round(reaction, 2))
        must = ["metrics.json", "timing.json", "bus.log", "recording.rrd", "nodes/plant.json", "nodes/ctrl.json", "nodes/becu.json"]
        missing = [f for f in must if not (run.out / f).exists()]
        _need(row, run.rc == 128 + signal.SIGTERM, f"exit {run.rc}, expected {128 + signal.SIGTERM}")
        _need(row, not missing, f"missing {', '.join(missing)}")
        _need(row, not row["left_processes"], f"left running: {row['left_processes']}")
        row["notes"] = f"exit status {run.rc}; status {row['status']}"
    elif case.action == "babble":
        sent = 0
        for word in babble_text.split():
            if word.isdigit():
                sent = int(word)
                break
        seen = {n: st.get("unknown_ids", 0) for n, st in run.nodes.items()}
        sent_by = {m: n for st in run.nodes.values() for m, n in st.get("sent", {}).items()}
        # every receiver, every message it supervises: the share of the sender's frames it took
        got = {f"{node}:{m}": st.get("received", {}).get(m, 0) / sent_by[m] for node, st in run.nodes.items()
               for m in st.get("supervision", {}) if sent_by.get(m)}  # fmt: skip
        worst = min(got, key=got.get) if got else None
        row.update(injected=sent, detected=min(seen.values()) if seen else 0, reaction_s=None)
        _need(row, run.rc == 0, f"exit {run.rc}")
        _need(row, sent > 0, f"the babbler sent nothing: {babble_text.strip()[:200]}")
        _need(row, len(seen) == 3 and all(v > 0 for v in seen.values()), f"babble frames counted per node: {seen}")
        _need(row, worst is not None and got[worst] >= 0.95, f"{worst} received {got.get(worst, 0):.1%} of the frames sent")
        said = next((line for line in babble_text.splitlines() if line.startswith("BABBLE")), babble_text.strip()[:200])
        row["notes"] = f"{said}; counted as unknown ids {seen}; least received: {worst} {got.get(worst, 0):.1%}"
    row["passed"] = not row.get("failed")
    if row.get("failed"):
        row["notes"] = row.get("notes", "") + " | FAILED: " + "; ".join(row["failed"])


def _sim_time(dec: list, last) -> float:
    """The plant's simulated time at a frame: the last sound PLANT_STATUS before it."""
    if last is None:
        return math.nan
    t = math.nan
    for f, d in dec:
        if f.timestamp > last[0].timestamp:
            break
        if d.ok and d.name == "PLANT_STATUS":
            t = d.values["SimTime"]
    return t


COLUMNS = ("case", "mode", "injected", "detected", "reaction_s", "left_runway", "max_abs_lateral_m", "recorder_frames_lost",
           "exit_code", "passed")  # fmt: skip


def markdown(rows: list[dict]) -> str:
    def cell(v) -> str:
        if isinstance(v, float):
            return f"{v:.3f}"
        return "-" if v is None else str(v)

    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(cell(r.get(c)) for c in COLUMNS) + " |" for r in rows]
    lines += ["", "Expectations and notes:", ""]
    lines += [f"- **{r['case']}**: {r.get('expected', '')}. {r.get('notes', '')}" for r in rows]
    return "\n".join(lines) + "\n"
