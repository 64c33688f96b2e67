"""The fault campaign's judges (``hil.campaigns.fault_judges``) on prepared run folders: each
passes the run that met its expectation and fails, naming the numbers, a run that did not.

The folders hold what a run writes (nodes/*.json, metrics.json, bus.log through python-can's
candump writer, frames encoded by the rig's codec); ``hil faults`` itself runs these judges on
real runs (tests/inject/test_faults.py, tests/vcan/)."""

from __future__ import annotations

import json
import signal

import can
import pytest

from hil.bus.codec import RigCodec
from hil.campaigns import fault_judges as judges
from hil.campaigns.fault_judges import Evidence, RunView

SENSORS = ("WHEEL_SPEEDS", "INERTIAL", "RUNWAY_POSITION")


def folder(tmp_path, nodes: dict, metrics: dict | None = None, files=(), frames=()):
    out = tmp_path / "run"
    (out / "nodes").mkdir(parents=True)
    for stem, stats in nodes.items():
        (out / "nodes" / f"{stem}.json").write_text(json.dumps(stats))
    (out / "metrics.json").write_text(json.dumps(metrics or {"left_runway": False, "status": "completed"}))
    for name in files:
        (out / name).write_text("")
    if frames:
        with can.Logger(str(out / "bus.log")) as log:
            for f in frames:
                log(f)
    return out


def judged(judge, out, rc=0, console="", **evidence) -> dict:
    run = RunView(out, console, rc)
    row = {"case": "x", **run.headline()}
    judge(Evidence(run, **evidence), row)
    return judges.verdict(row)


def frame(codec: RigCodec, name: str, t: float, counter: int, **values) -> can.Message:
    msg = codec.encode(name, {s: values.get(s, 0.0) for s in codec.signal_names(name)}, counter)
    msg.timestamp = t
    return msg


def loss_nodes(sent=1000, lost=50, missing=50):
    return {"plant": {"sent": {m: sent for m in SENSORS}, "faults_injected": {"loss": lost}},
            "ctrl": {"received": {m: sent - missing // 3 - (1 if i < missing % 3 else 0) for i, m in enumerate(SENSORS)},
                     "rejected": {}}}  # fmt: skip


def test_loss_passes_when_every_lost_frame_is_missing_at_the_controller(tmp_path):
    row = judged(judges.loss, folder(tmp_path, loss_nodes(sent=1000, lost=150, missing=150)))
    assert row["passed"], row
    assert (row["injected"], row["detected"]) == (150, 150), row


def test_loss_fails_naming_the_counts_when_one_more_is_missing(tmp_path):
    row = judged(judges.loss, folder(tmp_path, loss_nodes(sent=1000, lost=150, missing=151)))
    assert not row["passed"]
    assert row["failed"] == ["151 frames missing at the controller, 150 injected"], row


def test_loss_fails_when_the_loss_is_far_from_the_asked_probability(tmp_path):
    # 3000 frames at 5 %: 150 +- 4 x 11.9; 20 lost is not that
    row = judged(judges.loss, folder(tmp_path, loss_nodes(sent=1000, lost=20, missing=20)))
    assert any("20 lost of 3000: outside 5% +- 4 sigma" in f for f in row["failed"]), row


KILL_FILES = ("timing.json", "bus.log", "timeseries.csv", "recording.rrd")
KILLED_CONSOLE = "hil run: error: node controller ended before the run did (killed by SIGKILL): (no output)"


def test_a_killed_node_passes_with_the_folder_complete_and_the_node_named(tmp_path):
    out = folder(tmp_path, {"plant": {"end_reason": "stopped"}, "becu": {}}, files=KILL_FILES)
    row = judged(judges.killed("controller"), out, rc=1, console=KILLED_CONSOLE, target_pid=1234, fired_at=(10.0, 5.0), ended=6.5)
    assert row["passed"], row
    assert row["reaction_s"] == 1.5, row


@pytest.mark.parametrize(("change", "why"), [
    ("rc0", "exit 0"),
    ("unnamed", "hil run's output does not name node controller killed by SIGKILL"),
    ("no timing", "missing timing.json"),
    ("left", "plant: stats present, left_runway True"),
    ("orphan", "left running: ['python -m hil.cli']"),
])  # fmt: skip
def test_a_killed_node_fails_on_each_broken_expectation(tmp_path, change, why):
    files = [f for f in KILL_FILES if change != "no timing" or f != "timing.json"]
    metrics = {"left_runway": change == "left", "status": "peer_lost"}
    out = folder(tmp_path, {"plant": {"end_reason": "stopped"}, "becu": {}}, metrics, files=files)
    run = RunView(out, "" if change == "unnamed" else KILLED_CONSOLE, 0 if change == "rc0" else 1)
    row = {"case": "kill", **run.headline(), "left_processes": ["python -m hil.cli"] if change == "orphan" else []}
    judges.killed("controller")(Evidence(run, target_pid=1), row)
    judges.verdict(row)
    assert not row["passed"] and why in row["failed"], row


def test_sigterm_wants_exit_143_and_every_node_file(tmp_path):
    files = ("timing.json", "bus.log", "recording.rrd")
    nodes = {"plant": {}, "ctrl": {}, "becu": {}}
    assert judged(judges.sigterm, folder(tmp_path / "a", nodes, files=files), rc=128 + signal.SIGTERM, target_pid=9)["passed"]
    row = judged(judges.sigterm, folder(tmp_path / "b", {"plant": {}, "ctrl": {}}, files=files), rc=1, target_pid=9)
    assert row["failed"] == ["exit 1, expected 143", "missing nodes/becu.json"], row


def babble_nodes(ctrl_share: float):
    sent = {"WHEEL_SPEEDS": 1000}
    return {"plant": {"sent": sent, "unknown_ids": 5000},
            "ctrl": {"unknown_ids": 4000, "supervision": {"WHEEL_SPEEDS": {}}, "received": {"WHEEL_SPEEDS": int(1000 * ctrl_share)}},
            "becu": {"unknown_ids": 4500}}  # fmt: skip


BABBLED = "READY\nBABBLE sent 123456 frames of 0x000 in 2 s (61728/s), 7 refused\n"


def test_babble_passes_when_every_receiver_takes_its_frames(tmp_path):
    row = judged(judges.babble, folder(tmp_path, babble_nodes(0.99)), babble_text=BABBLED)
    assert row["passed"] and row["injected"] == 123456 and row["detected"] == 4000, row


def test_babble_fails_naming_the_receiver_that_lost_frames(tmp_path):
    row = judged(judges.babble, folder(tmp_path, babble_nodes(0.90)), babble_text=BABBLED)
    assert row["failed"] == ["ctrl:WHEEL_SPEEDS received 90.0% of the frames sent"], row


def test_babble_fails_when_the_babbler_sent_nothing(tmp_path):
    row = judged(judges.babble, folder(tmp_path, babble_nodes(1.0)), babble_text="babble: error: no bus")
    assert row["failed"] == ["the babbler sent nothing: babble: error: no bus"], row


def sensor_stop_frames(codec: RigCodec, *, reaction_s: float, symmetric: bool = True) -> list[can.Message]:
    frames, t = [], 9.5
    for k in range(6):  # sensors every 10 ms, then nothing
        t = 9.5 + 0.01 * k
        frames += [frame(codec, m, t, k % 16) for m in SENSORS]
        frames.append(frame(codec, "PLANT_STATUS", t, k % 16, Phase=1, SimTime=10.0 + 0.01 * k))
    last = 5
    frames.append(frame(codec, "BRAKE_TORQUE_CMD", t + reaction_s, (last + 1) % 16,
                        LeftBrakeTorqueCmd=5000.0, RightBrakeTorqueCmd=5000.0 if symmetric else 4000.0))  # fmt: skip
    frames.append(frame(codec, "CTRL_STATUS", t + reaction_s + 0.001, 0, Mode=2, FaultFlags=1))
    return frames


def test_sensor_stop_passes_a_prompt_symmetric_safe_command(tmp_path):
    codec = RigCodec()
    out = folder(tmp_path, {"plant": {"faults_injected": {"stop": 1}}}, frames=sensor_stop_frames(codec, reaction_s=0.06))
    row = judged(judges.sensor_stop, out)
    assert row["passed"], row
    assert row["reaction_s"] == pytest.approx(0.06, abs=1e-3) and row["detected"] == 1, row


def test_sensor_stop_fails_a_late_or_lopsided_command(tmp_path):
    codec = RigCodec()
    late = judged(judges.sensor_stop, folder(tmp_path / "late", {"plant": {}}, frames=sensor_stop_frames(codec, reaction_s=0.5)))
    limit = judges.STALE_AFTER_S + 3 * judges.CYCLE_S
    assert any(f.startswith("first safe command 0.5") and f"(limit {limit:.3f} s)" in f for f in late["failed"]), late
    lopsided = judged(judges.sensor_stop, folder(tmp_path / "lop", {"plant": {}},
                                                 frames=sensor_stop_frames(codec, reaction_s=0.06, symmetric=False)))  # fmt: skip
    assert lopsided["failed"] == ["the first command after the time-out is not symmetric braking"], lopsided
