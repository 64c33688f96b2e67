"""The fault campaign's judges: one per kind of case, each reading only what a run left.

A judge gets the ``Evidence`` of one case (the run folder read once as a ``RunView``, the exit
status, when and on whom the campaign acted, the babbler's output) and a row of the campaign's
table; it adds what it measured (``injected``, ``detected``, ``reaction_s``, ``notes``) and one
line to ``row["failed"]`` for every expectation the run did not meet. ``verdict`` then sets
``passed``. Judges run no process and touch no bus, so they are tested on prepared folders.
"""

from __future__ import annotations

import csv
import json
import math
import signal
from dataclasses import dataclass, field
from pathlib import Path

from hil.artefacts.timing import read_log
from hil.bus.codec import RigCodec, frame_key
from hil.config.fault_plan import SENSOR_MESSAGES as SENSORS
from hil.inject.injector import status_every
from hil.nodes.node import REALTIME_PEER_CYCLES

CYCLE_S = 0.01  # the rig DBC's sensor cycle (the campaign runs on it)
STALE_AFTER_S = REALTIME_PEER_CYCLES * CYCLE_S  # the controller's sensor time-out in real time
ROLE_OF = {"controller": "ctrl", "brake-ecu": "becu", "record": None}  # launcher name -> nodes/*.json stem


@dataclass
class RunView:
    """What a run left, read once: nodes/*.json, metrics.json, the frames of bus.log."""

    out: Path
    console: str
    rc: int | None
    codec: RigCodec | None = None  # the run's (a case under a signal map); None: the rig's DBC
    nodes: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    frames: list = field(default_factory=list)

    def __post_init__(self):
        for p in sorted((self.out / "nodes").glob("*.json")):
            self.nodes[p.stem] = json.loads(p.read_text())
        if (self.out / "metrics.json").exists():
            self.metrics = json.loads((self.out / "metrics.json").read_text())
        if (self.out / "bus.log").exists():
            self.frames = read_log(self.out / "bus.log")  # a log cut by SIGKILL ends mid-line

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
        answers then in flight, in lockstep the last period's CTRL_STATUS: see ``tail``). None when bus.log is missing."""
        if not (self.out / "bus.log").exists():
            return None
        codec = self.codec or RigCodec()
        ids = {codec.frame_id(m): m for m in codec.message_names()}
        logged: dict[str, int] = {}
        for f in self.frames:
            if frame_key(f) in ids:
                logged[ids[frame_key(f)]] = logged.get(ids[frame_key(f)], 0) + 1
        ended = bool(self.frames) and _is_end(codec, self.frames[-1])
        realtime = self.metrics.get("mode") == "realtime"
        # lockstep: the plant waits for the commands, not for CTRL_STATUS (it comes with every
        # tenth answer, and a controller outside the rig need not send it), so that of the last
        # period, where it has one, may follow the end (a 5 s run: period 500's, seen on CI)
        last = self.nodes.get("plant", {}).get("periods", 0) - 1
        late_status = int(not realtime and last >= 0 and last % status_every(codec) == 0)
        lost = 0
        for st in self.nodes.values():
            for msg, n in st.get("sent", {}).items():
                by = st.get("faults_by_message", {}).get(msg, {})
                put = n + st.get("announced", {}).get(msg, 0) - by.get("loss", 0) - by.get("stop", 0) - by.get("delay", 0)
                put += by.get("duplicate", 0) - st.get("tx_dropped", {}).get(msg, 0)
                tail = 0
                if ended:
                    tail = {"PLANT_STATUS": 2, "CTRL_STATUS": 1 + late_status}.get(msg, 0) + (1 if realtime and msg != "PLANT_STATUS" else 0)
                lost += max(0, put - logged.get(msg, 0) - tail)
        return lost


def _is_end(codec: RigCodec, frame) -> bool:
    if frame_key(frame) != codec.frame_id("PLANT_STATUS"):
        return False
    dec = codec.decode(frame)
    return dec.ok and dec.values["Phase"] >= 2


@dataclass
class Evidence:
    """One case's run and what the campaign did to it."""

    run: RunView
    at_s: float = 10.0  # the simulated time the action was due
    fired_at: tuple[float, float] | None = None  # (simulated, monotonic wall) time the action was taken
    ended: float = 0.0  # monotonic wall time hil run ended
    target_pid: int | None = None  # the process killed or signalled
    babble_text: str = ""  # the babbling node's output


def _need(row: dict, ok: bool, why: str) -> None:
    if not ok:
        row.setdefault("failed", []).append(why)


def _reaction(ev: Evidence) -> float | None:
    return None if ev.fired_at is None else round(ev.ended - ev.fired_at[1], 2)


def _decode_all(frames: list) -> list:
    codec = RigCodec()
    return [(f, codec.decode(f)) for f in frames]


# ---------------------------------------------------------------------------------- the judges
def loss(ev: Evidence, row: dict, p: float = 0.05) -> None:
    """Lockstep sensor loss at ``p``: every lost frame missing at the controller, the count
    within 4 sigma of p x sent, the runway kept."""
    run = ev.run
    inj = run.faults().get("loss", 0)
    plant, ctrl = run.nodes.get("plant", {}), run.nodes.get("ctrl", {})
    missing = sum(plant.get("sent", {}).get(m, 0) - ctrl.get("received", {}).get(m, 0) - sum(ctrl.get("rejected", {}).get(m, {}).values())
                  for m in SENSORS)  # fmt: skip
    sent = sum(plant.get("sent", {}).get(m, 0) for m in SENSORS)
    row.update(injected=inj, detected=missing, reaction_s=None)
    sigma = math.sqrt(sent * p * (1 - p)) if sent else 0.0
    _need(row, run.rc == 0, f"exit {run.rc}")
    _need(row, row.get("left_runway") is False, f"left_runway {row.get('left_runway')}")
    _need(row, missing == inj, f"{missing} frames missing at the controller, {inj} injected")
    _need(row, sent > 0 and abs(inj - p * sent) <= 4 * sigma, f"{inj} lost of {sent}: outside {p:.0%} +- 4 sigma ({sigma:.0f})")
    row["notes"] = f"{inj} of {sent} sensor frames lost ({inj / max(sent, 1):.2%})"


def corrupt(ev: Evidence, row: dict, asked: int = 1000) -> None:
    """``asked`` sensor frames with a bad CRC: each receiver rejects each as crc, bus.log holds
    them all, and no corrupted frame is among those the controller accepted."""
    run = ev.run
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
    # received = sent - corrupted - rejected otherwise: no corrupted frame among the accepted
    acted = sum(ctrl.get("received", {}).get(m, 0) - (plant.get("sent", {}).get(m, 0) - by.get(m, {}).get("corrupt", 0)
                - sum(v for k, v in ctrl.get("rejected", {}).get(m, {}).items() if k != "crc")) for m in SENSORS)  # fmt: skip
    row.update(injected=inj, detected=detected, reaction_s=None)
    _need(row, run.rc == 0, f"exit {run.rc}")
    _need(row, inj == asked, f"{inj} injected, {asked} asked (did the run end first?)")
    _need(row, not problems, "; ".join(problems))
    _need(row, on_bus == inj, f"{on_bus} bad-CRC frames in bus.log, {inj} injected")
    _need(row, acted <= 0, f"{acted} more sensor frames received by the controller than sound ones sent")
    row["notes"] = f"{inj} corrupted; controller rejected {detected} as crc; bus.log holds {on_bus} bad-CRC frames"


def sensor_stop(ev: Evidence, row: dict) -> None:
    """Sensors stop (real time): the controller's first command after the last sensor frame is
    its safe one (symmetric braking), within the sensor time-out plus 3 cycles, and it says
    SAFE with SENSOR_STALE."""
    run = ev.run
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
    row["notes"] = (f"last sensor frame in the 100 ms after sim t = {_sim_time(dec, last):.2f} s; first safe command after "
                    f"{reaction and reaction * 1e3:.1f} ms, CTRL_STATUS SAFE|SENSOR_STALE after {status_s and status_s * 1e3:.1f} ms")  # fmt: skip


def killed(node: str):
    """The judge of a SIGKILLed ``node``: hil run exits non-zero naming it, the folder is
    complete but for the dead node's own stats, the plant kept the runway, nothing is left."""

    def judge(ev: Evidence, row: dict) -> None:
        run = ev.run
        stem = ROLE_OF[node]
        named = f"node {node}" in run.console and ("SIGKILL" in run.console or "signal 9" in run.console)
        row.update(injected=int(ev.target_pid is not None), detected=int(named), reaction_s=_reaction(ev))
        must = ["metrics.json", "timing.json", "bus.log", "timeseries.csv", "recording.rrd", "nodes/plant.json"]
        must += [f"nodes/{s}.json" for s in ("ctrl", "becu") if s != stem]
        missing = [f for f in must if not (run.out / f).exists()]
        plant = run.nodes.get("plant", {})
        _need(row, ev.target_pid is not None, f"no {node} process found to kill at t = {ev.at_s} s")
        _need(row, run.rc not in (0, None), f"exit {run.rc}")
        _need(row, named, f"hil run's output does not name node {node} killed by SIGKILL")
        _need(row, not missing, f"missing {', '.join(missing)}")
        _need(row, bool(plant) and row.get("left_runway") is False,
              f"plant: stats {'present' if plant else 'missing'}, left_runway {row.get('left_runway')}")  # fmt: skip
        _need(row, not row.get("left_processes"), f"left running: {row.get('left_processes')}")
        at = f"{ev.fired_at[0]:.1f}" if ev.fired_at else "?"
        row["notes"] = (f"killed pid {ev.target_pid} at sim t = {at} s; plant end {plant.get('end_reason')}, "
                        f"command timeouts {plant.get('command_timeouts')}; status {row.get('status')}")  # fmt: skip

    return judge


def sigterm(ev: Evidence, row: dict) -> None:
    """SIGTERM to hil run: exit 128 + 15, every node's file there, nothing left running."""
    run = ev.run
    row.update(injected=int(ev.target_pid is not None), detected=int(run.rc != 0), reaction_s=_reaction(ev))
    must = ["metrics.json", "timing.json", "bus.log", "recording.rrd", "nodes/plant.json", "nodes/ctrl.json", "nodes/becu.json"]
    missing = [f for f in must if not (run.out / f).exists()]
    _need(row, run.rc == 128 + signal.SIGTERM, f"exit {run.rc}, expected {128 + signal.SIGTERM}")
    _need(row, not missing, f"missing {', '.join(missing)}")
    _need(row, not row.get("left_processes"), f"left running: {row.get('left_processes')}")
    row["notes"] = f"exit status {run.rc}; status {row.get('status')}"


def babble(ev: Evidence, row: dict, least_share: float = 0.95) -> None:
    """A babbling node: the run completes, every node counts the babble as unknown ids, every
    receiver takes at least ``least_share`` of each message it supervises."""
    run = ev.run
    said = next((line for line in ev.babble_text.splitlines() if line.startswith("BABBLE")), "")
    words = said.split()
    sent = int(words[2]) if len(words) > 2 and words[2].isdigit() else 0  # "BABBLE sent N frames ..."
    seen = {n: st.get("unknown_ids", 0) for n, st in run.nodes.items()}
    sent_by = {m: n for st in run.nodes.values() for m, n in st.get("sent", {}).items()}
    # every receiver, every message it supervises: the share of the sender's frames it took
    got = {f"{node}:{m}": st.get("received", {}).get(m, 0) / sent_by[m] for node, st in run.nodes.items()
           for m in st.get("supervision", {}) if sent_by.get(m)}  # fmt: skip
    worst = min(got, key=got.get) if got else None
    row.update(injected=sent, detected=min(seen.values()) if seen else 0, reaction_s=None)
    _need(row, run.rc == 0, f"exit {run.rc}")
    _need(row, sent > 0, f"the babbler sent nothing: {ev.babble_text.strip()[:200]}")
    _need(row, len(seen) == 3 and all(v > 0 for v in seen.values()), f"babble frames counted per node: {seen}")
    _need(row, worst is not None and got[worst] >= least_share, f"{worst} received {got.get(worst, 0):.1%} of the frames sent")
    row["notes"] = f"{said or ev.babble_text.strip()[:200]}; counted as unknown ids {seen}; least received: {worst} {got.get(worst, 0):.1%}"


def brake_failure(side: str, from_s: float, limit_s: float = 0.1):
    """The judge of a brake whose hydraulics fail at ``from_s`` (lockstep: exact times): the ECU
    confirms C1014 within ``limit_s`` (its snapshot's time, on the ECU's simulated clock: a
    detection of 30 ms at 40 kN m, plant.ecu_model, and the DTC's 20 ms debounce), the brake
    gives under 1 kN m from half a second after, and the aircraft keeps the runway."""
    def judge(ev: Evidence, row: dict) -> None:
        run = ev.run
        path = run.out / "dtcs.json"
        read = json.loads(path.read_text()) if path.exists() else {}
        snap = next((d.get("snapshot") for d in read.get("dtcs", []) if d["code"] == "C1014"), None)
        reaction = None if not snap else round(snap["t_s"] - from_s, 3)
        left = _after(run.out / "timeseries.csv", from_s + 0.5, lambda r: float(r[f"brake_{side}_Nm"]))
        row.update(injected=1, detected=int(snap is not None), reaction_s=reaction)
        _need(row, run.rc == 0, f"exit {run.rc}")
        _need(row, reaction is not None and 0.0 <= reaction <= limit_s, f"C1014 confirmed {reaction} s after the failure (limit {limit_s} s)")
        _need(row, left is not None and left < 1e3, f"the failed {side} brake still gave {left} N m half a second after")
        _need(row, run.metrics.get("left_runway") is False, f"left the runway: {run.headline()}")
        row["notes"] = (f"C1014 confirmed {reaction and reaction * 1e3:.0f} ms after the {side} brake failed (snapshot {snap}); "
                        f"its torque from +0.5 s at most {left} N m; max |y| {run.metrics.get('max_abs_lateral_m')} m")  # fmt: skip
    return judge


def aircraft_data_lost(from_s: float, limit_s: float = 0.12):
    """The judge of a restbus message the emulated ECU needs going wrong at ``from_s`` (lockstep:
    exact times): C1016 confirmed its 100 ms debounce after the ECU first saw it (the restbus
    sends it every other period, so within ``limit_s``), the ECU degraded from then to the run's
    end, its two applied torques alike (within two of the wire's 4 N m steps) once the hydraulics
    have followed the common target (half a second: 60 ms lag from a differential of some kN m),
    and the aircraft on the runway."""
    def judge(ev: Evidence, row: dict) -> None:
        run = ev.run
        becu = run.nodes.get("becu", {})
        snap = (becu.get("dtcs", {}).get("C1016") or {}).get("snapshot")
        reaction = None if not snap else round(snap["t_s"] - from_s, 3)
        worst = _after(run.out / "timeseries.csv", from_s + 0.5, lambda r: abs(float(r["brake_left_Nm"]) - float(r["brake_right_Nm"])))
        row.update(injected=1, detected=int(snap is not None), reaction_s=reaction)
        _need(row, run.rc == 0, f"exit {run.rc}")
        _need(row, reaction is not None and 0.1 <= reaction <= limit_s, f"C1016 confirmed {reaction} s after (limit {limit_s} s)")
        _need(row, becu.get("degraded_periods", 0) > 0, "the ECU never degraded")
        _need(row, worst is not None and worst <= 8.0, f"the applied torques differ by {worst} N m in the degraded mode")
        _need(row, run.metrics.get("left_runway") is False, f"left the runway: {run.headline()}")
        row["notes"] = (f"C1016 confirmed {reaction and reaction * 1e3:.0f} ms after; degraded {becu.get('degraded_periods')} periods, "
                        f"lacking {becu.get('aircraft_data_lacking')}; torques apart by at most {worst} N m from +0.5 s")  # fmt: skip
    return judge


def _after(series: Path, from_s: float, value) -> float | None:
    """The largest ``value(row)`` over a run's timeseries.csv from ``from_s`` on (None: no row there)."""
    if not series.exists():
        return None
    with series.open() as fh:
        values = [value(r) for r in csv.DictReader(fh) if float(r["t_s"]) >= from_s - 1e-9]
    return round(max(values), 1) if values else None


def dtcs(out: Path, expected: tuple[str, ...] | None, row: dict) -> None:
    """The DTCs the run's end-of-run read found confirmed (dtcs.json, hil run --diag): the row's
    ``dtcs``; a case that expects some needs exactly those. ``expected`` None: no read is had."""
    path = out / "dtcs.json"
    read = json.loads(path.read_text()) if path.exists() else None
    if read is None or read.get("error"):
        row["dtcs"] = None
        if expected is not None:
            row.setdefault("failed", []).append(f"the ECU's DTCs were not read: {read['error'] if read else 'no dtcs.json'}")
        return
    row["dtcs"] = sorted(d["code"] for d in read["dtcs"] if d["status"] & 0x08)
    if expected is not None and row["dtcs"] != sorted(expected):
        row.setdefault("failed", []).append(f"DTCs confirmed {row['dtcs'] or 'none'}, expected {sorted(expected) or 'none'}")


def verdict(row: dict) -> dict:
    row["passed"] = not row.get("failed")
    if row.get("failed"):
        row["notes"] = row.get("notes", "") + " | FAILED: " + "; ".join(row["failed"])
    return row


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
