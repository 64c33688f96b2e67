"""Node behaviour on python-can's in-process virtual bus: bad frames, dead peers, safe states."""

from __future__ import annotations

import threading
import time
import uuid

import can
import pytest

from controllers.types import Fault, Mode
from hil.bus.codec import RigCodec
from hil.bus.transport import BusSpec, open_bus
from hil.config.scenario import load_scenario
from hil.nodes.controller_node import ControllerNode
from hil.nodes.node import Node
from hil.nodes.plant_node import PlantNode
from hil.sil.loop import COLUMNS
from plant.ecu_model import BrakeEcu, EcuFault
from plant.presets import A320

CODEC = RigCodec()
SCENARIO = load_scenario("paper-0.9-0.3")
SENSORS = {
    "WHEEL_SPEEDS": {"NoseWheelSpeed": 190.0, "LeftMainWheelSpeed": 125.0, "RightMainWheelSpeed": 125.0},
    "INERTIAL": {"YawRate": 0.0, "LongitudinalAccel": -2.0, "LateralAccel": 0.0},
    "RUNWAY_POSITION": {"LateralPosition": 0.0, "Heading": 0.0, "GroundSpeed": 70.0},
}


@pytest.fixture
def channel():
    buses = []

    def make():
        bus = open_bus(BusSpec("virtual", name))
        buses.append(bus)
        return bus

    name = f"test-{uuid.uuid4().hex[:8]}"
    yield make
    for b in buses:
        b.shutdown()


def test_bad_frames_are_counted_by_reason_and_never_raise(channel):
    rx, tx = Node("CTRL", channel(), CODEC), channel()
    good = CODEC.encode("WHEEL_SPEEDS", SENSORS["WHEEL_SPEEDS"], 0)
    corrupt = can.Message(arbitration_id=good.arbitration_id, data=bytes([good.data[0] ^ 1]) + bytes(good.data[1:]), is_extended_id=False)
    short = can.Message(arbitration_id=good.arbitration_id, data=bytes(good.data[:5]), is_extended_id=False)
    unknown = can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False)
    own = CODEC.encode("RUDDER_CMD", {"RudderAngleCmd": 1.0}, 0)  # CTRL sends it itself
    for m in (good, good, corrupt, short, unknown, own, CODEC.encode("WHEEL_SPEEDS", SENSORS["WHEEL_SPEEDS"], 5)):
        tx.send(m)
    got = [rx.poll(0.5, now_s=0.01 * i) for i in range(7)]
    assert [g is not None for g in got] == [True, False, False, False, False, False, False], got
    r = rx.rejected["WHEEL_SPEEDS"]
    assert r == {"repeated": 1, "crc": 1, "dlc": 1, "wrong_sequence": 1}, dict(r)
    assert rx.unknown == 1 and rx.own_echoes == 0 and rx.received["WHEEL_SPEEDS"] == 1
    assert rx.foreign == {"RUDDER_CMD": 1} and rx.stats()["foreign_senders"] == {"RUDDER_CMD": 1}


def test_own_echoes_are_told_from_a_second_sender_on_the_same_id():
    # udp_multicast echoes every frame to its sender; virtual does with receive_own_messages
    name = f"test-{uuid.uuid4().hex[:8]}"
    with open_bus(BusSpec("virtual", name), receive_own_messages=True) as bus, open_bus(BusSpec("virtual", name)) as other:
        node = Node("CTRL", bus, CODEC)
        for k in range(3):
            node.send("RUDDER_CMD", {"RudderAngleCmd": 1.0}, counter=k)
        # the same id from someone else: once with bytes the node never sent, once a copy of
        # a frame the node did send, after its echo was consumed (a replay)
        other.send(CODEC.encode("RUDDER_CMD", {"RudderAngleCmd": -4.0}, 7))
        other.send(CODEC.encode("RUDDER_CMD", {"RudderAngleCmd": 1.0}, 0))
        for _ in range(10):
            node.poll(0.05)
        assert node.own_echoes == 3, node.stats()
        assert node.foreign == {"RUDDER_CMD": 2}, node.stats()


def _send_sensors(bus, counter: int) -> None:
    for name, values in SENSORS.items():
        bus.send(CODEC.encode(name, values, counter))


def _drain_frames(bus, seconds: float) -> list:
    """(frame, decoded) for everything received in ``seconds``; the virtual bus stamps each frame
    with the wall clock when it is sent, so a late reader still sees when the node sent it."""
    out, end = [], time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        m = bus.recv(left)
        if m is not None:
            out.append((m, CODEC.decode(m)))
    return out


def _drain(bus, seconds: float) -> list:
    return [d for _, d in _drain_frames(bus, seconds)]


def _announce_controller(bus) -> None:
    """What a controller node says at the start barrier: CTRL_STATUS, Mode INIT."""
    bus.send(CODEC.encode("CTRL_STATUS", {"Mode": int(Mode.INIT), "FaultFlags": 0, "SolveTimeUs": 0, "YawMomentCmd": 0.0}, 0))


@pytest.mark.realtime
@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_the_start_barrier_names_who_is_missing(channel, tmp_path, mode):
    node = PlantNode(SCENARIO, channel(), CODEC, brakes="ecu", out_dir=tmp_path, startup_timeout_s=0.5)
    peer = channel()
    _announce_controller(peer)  # the controller is there, the brake ECU never comes
    t0 = time.monotonic()
    reason = node.run_lockstep() if mode == "lockstep" else node.run_realtime()
    waited = time.monotonic() - t0
    status = [(m.timestamp, d.values["Phase"]) for m, d in _drain_frames(peer, 0.1) if d.name == "PLANT_STATUS"]
    phases = [ph for _, ph in status]
    assert phases[:1] == [0] and phases[-1] == 6, phases  # INIT while waiting, then ABORTED
    # the barrier's own time, from its frames: first announcement to the ABORTED end
    gave_up = next(ts for ts, ph in status if ph == 6) - status[0][0]
    print(f"\n{mode}: the barrier gave up {gave_up:.3f} s after its first announcement ({waited:.2f} s in all)")
    # not before its limit (the call's wall time holds the limit: the barrier starts inside it) ...
    assert reason == "aborted" and waited >= 0.5, (reason, waited)
    # ... and at it: a loop that turns every 10 ms sees its deadline pass at once; 1 s more is a
    # host stall a loaded 2-core machine does not reach (the rest of ``waited`` is the node's
    # first step before the barrier, seconds on a cold kernel cache)
    assert gave_up < 0.5 + 1.0, f"the barrier gave up {gave_up:.3f} s after its first announcement, its limit is 0.5 s"
    assert waited < 60.0, waited  # and no hang
    assert "brake ECU (BRAKE_STATUS)" in node.abort_cause and "controller" not in node.abort_cause, node.abort_cause
    assert not (tmp_path / "metrics.json").exists()


@pytest.mark.realtime
def test_controller_announces_itself_until_the_run_starts(channel, tmp_path):
    ctrl = ControllerNode(SCENARIO, "lqr", channel(), CODEC, realtime=False, out_dir=tmp_path, startup_timeout_s=0.6)
    plant = channel()
    t0 = time.monotonic()
    assert ctrl.run() == 3  # PEER_LOST_EXIT: the plant never came
    took = time.monotonic() - t0
    frames = [(m.timestamp, d.values) for m, d in _drain_frames(plant, 0.1) if d.name == "CTRL_STATUS"]
    status = [v for _, v in frames]
    assert all(s["Mode"] == Mode.INIT for s in status[:-1]) and status[-1]["Mode"] == Mode.FINISHED, status
    init = [ts for ts, _ in frames[:-1]]
    every = (init[-1] - init[0]) / max(len(init) - 1, 1)
    print(f"\n{len(init)} announcements, one every {every * 1e3:.0f} ms; gave up after {took:.2f} s")
    # its limit, then the exit: not before it, and not a hang (the rest is writing its stats)
    assert 0.6 <= took < 10.0, took
    # every 100 ms (ANNOUNCE_PERIOD_S) for 0.6 s: 6 or 7; a loaded host delays some, so at least
    # 4, and on average under two announcement periods apart
    assert len(init) >= 4 and every < 0.2, (len(init), every)
    assert "plant" in ctrl.abort_cause


@pytest.mark.realtime
def test_controller_goes_safe_when_sensors_stop_and_ends_with_the_run(channel, tmp_path):
    ctrl = ControllerNode(SCENARIO, "lqr", channel(), CODEC, realtime=True, out_dir=tmp_path, stale_after_s=0.05)
    plant = channel()
    worker = threading.Thread(target=ctrl.run, daemon=True)
    worker.start()
    frames = []
    for k in range(20):  # periods 0-19, then the sensors stop
        _send_sensors(plant, k & 0xF)
        frames += _drain_frames(plant, 0.01)
    frames += _drain_frames(plant, 0.5)
    # the window from the controller's own report: its first CTRL_STATUS SAFE (sent with the
    # answer of period 20, the first stale one) on; before it, ACTIVE (after its INIT announcement)
    status = [(m.timestamp, d.values) for m, d in frames if d.name == "CTRL_STATUS"]
    went_safe = next((ts for ts, v in status if v["Mode"] == Mode.SAFE), None)
    assert went_safe is not None, [v for _, v in status]
    before = [v["Mode"] for ts, v in status if ts < went_safe]
    assert before and before[-1] == Mode.ACTIVE and set(before) <= {Mode.INIT, Mode.ACTIVE}, f"while sensors came: {before}"
    assert all(v["Mode"] == Mode.SAFE and v["FaultFlags"] & Fault.SENSOR_STALE for ts, v in status if ts >= went_safe), status
    safe = [(m.timestamp, d.values["RudderAngleCmd"], CODEC.counter(m)) for m, d in frames
            if d.name == "RUDDER_CMD" and m.timestamp >= went_safe]  # fmt: skip
    every = (safe[-1][0] - safe[0][0]) / max(len(safe) - 1, 1)
    print(f"\n{len(safe)} safe commands, one every {every * 1e3:.1f} ms (the host's pace, not judged)")
    # it keeps sending in the safe state, a command a cycle by its own alive counter: no cycle
    # skipped (a controller that stopped sending would send no more; one that skipped, a gap)
    counters = [c for _, _, c in safe]
    gaps = [(a, b) for a, b in zip(counters, counters[1:], strict=False) if b != (a + 1) % 16]
    assert len(safe) >= 10 and not gaps, f"the controller must send one safe command a cycle: {len(safe)}, counter gaps {gaps}"
    assert all(r == 0.0 for _, r, _ in safe[-10:]), safe[-10:]
    plant.send(CODEC.encode("PLANT_STATUS", {"SimTime": 1.0, "Phase": 2, "OnRunway": 1, "CommandTimeout": 0, "OverrunCount": 0}, 0))
    worker.join(2.0)
    assert not worker.is_alive(), "an ended PLANT_STATUS must end the controller"
    assert ctrl.safe_periods >= 15


@pytest.mark.realtime
def test_plant_applies_the_safe_default_when_the_controller_dies(channel, tmp_path):
    # the stand-in controller below is a Python loop on a possibly loaded host: a 0.25 s time-out
    # (the rig's is 50 ms) keeps its own stalls from timing the plant out while it still answers
    node = PlantNode(SCENARIO, channel(), CODEC, out_dir=tmp_path, duration_s=1.0, command_timeout_s=0.25)
    ctrl = channel()
    worker = threading.Thread(target=node.run_realtime, daemon=True)
    worker.start()
    _announce_controller(ctrl)
    # a controller that answers the run's first 30 periods (counted in the plant's own
    # WHEEL_SPEEDS, so the plant's start-up, however long, is not), then dies
    answered, deadline = 0, time.monotonic() + 120
    while answered < 30 and worker.is_alive() and time.monotonic() < deadline:
        m = ctrl.recv(0.05)
        if m is not None and m.arbitration_id == CODEC.frame_id("WHEEL_SPEEDS"):
            c = m.data[6] & 0xF
            ctrl.send(CODEC.encode("RUDDER_CMD", {"RudderAngleCmd": 5.0}, c))
            ctrl.send(CODEC.encode("BRAKE_TORQUE_CMD", {"LeftBrakeTorqueCmd": 30000.0, "RightBrakeTorqueCmd": 40000.0}, c))
            answered += 1
    worker.join(30.0)
    statuses = [d.values for d in _drain(ctrl, 0.1) if d.name == "PLANT_STATUS"]
    assert answered == 30 and not worker.is_alive(), answered
    # with its own brakes both paths come from the controller: both time out, each once
    assert node.command_timeouts == {"rudder": 1, "brakes": 1}, node.command_timeouts
    assert any(s["CommandTimeout"] == 3 for s in statuses), "PLANT_STATUS must flag both paths' safe default"
    rows = node.rows  # hil.sil.loop.COLUMNS, then command_timeout
    last = rows[-1]
    idx = {n: i for i, n in enumerate(COLUMNS)}
    assert last[-1] == 3.0, "the last rows run on both paths' safe default"
    assert last[idx["rudder_cmd_deg"]] == 0.0 and last[idx["brake_cmd_left_Nm"]] == last[idx["brake_cmd_right_Nm"]] == 35000.0
    early = [r for r in rows if r[-1] == 0.0 and r[idx["rudder_cmd_deg"]] != 0.0]
    assert early and early[-1][idx["rudder_cmd_deg"]] == pytest.approx(5.0)


def test_brake_ecu_holds_symmetric_braking_on_command_timeout():
    ecu = BrakeEcu(A320, command_timeout_s=0.05)
    wheels = (190.0, 125.0, 125.0)
    st = None
    for k in range(30):
        st = ecu.step(k * 0.01, 0.01, (20000.0, 60000.0), wheels)
    assert st.fault == EcuFault.NONE and st.right_applied_Nm > st.left_applied_Nm
    for k in range(30, 40):
        st = ecu.step(k * 0.01, 0.01, None, wheels)
    assert st.fault == EcuFault.CMD_TIMEOUT
    for k in range(40, 100):
        st = ecu.step(k * 0.01, 0.01, None, wheels)
    assert st.left_applied_Nm == pytest.approx(40000.0, rel=1e-3) and st.right_applied_Nm == pytest.approx(40000.0, rel=1e-3)


def test_brake_ecu_antiskid_releases_a_skidding_gear():
    ecu = BrakeEcu(A320)
    for k in range(20):
        st = ecu.step(k * 0.01, 0.01, (60000.0, 60000.0), (190.0, 125.0, 125.0))
    assert not st.antiskid_left and st.left_applied_Nm > 50000.0
    v_ref = 190.0 * A320.nose_gear.rolling_radius_m
    locked_left = 0.5 * v_ref / A320.main_gear.rolling_radius_m  # slip 0.5
    for k in range(20, 40):
        st = ecu.step(k * 0.01, 0.01, (60000.0, 60000.0), (190.0, locked_left, 125.0))
    assert st.antiskid_left and not st.antiskid_right
    assert st.left_applied_Nm < 0.2 * st.right_applied_Nm, (st.left_applied_Nm, st.right_applied_Nm)


@pytest.mark.realtime
def test_lockstep_plant_aborts_and_tells_everyone_when_the_controller_never_answers(channel, tmp_path):
    node = PlantNode(SCENARIO, channel(), CODEC, out_dir=tmp_path)
    listener = channel()
    _announce_controller(listener)  # at the start barrier, then silence
    t0 = time.monotonic()
    reason = node.run_lockstep()
    waited = time.monotonic() - t0
    frames = _drain_frames(listener, 0.1)
    phases = [d.values["Phase"] for _, d in frames if d.name == "PLANT_STATUS"]
    assert reason == "aborted" and phases and phases[-1] == 6, (reason, phases)  # Phase.ABORTED
    # the peer time-out is 500 cycles of RUDDER_CMD (5 s), from period 0 (its WHEEL_SPEEDS, after
    # the barrier's 0.3 s of quiet) to the ABORTED end, both stamped from the plant's own frames
    period0 = next(m.timestamp for m, d in frames if d.name == "WHEEL_SPEEDS")
    aborted = next(m.timestamp for m, d in frames if d.name == "PLANT_STATUS" and d.values["Phase"] == 6)
    print(f"\nno answer to period 0: ABORTED {aborted - period0:.3f} s after it ({waited:.2f} s in all)")
    assert "within 5 s" in node.abort_cause, node.abort_cause
    # not before the time-out; after it, the loop's 0.2 s poll and 1 s more for a loaded host
    assert 5.0 <= aborted - period0 < 5.0 + 1.2, aborted - period0
    assert waited < 60.0, waited  # the node's first step and barrier before it: seconds, not a hang
    stats = (tmp_path / "nodes" / "plant.json").read_text()
    assert '"end_reason": "aborted"' in stats and not (tmp_path / "metrics.json").exists()


def test_a_crc_valid_frame_with_an_undefined_enum_is_rejected_not_fatal(channel):
    """A sender with a good CRC but Mode = 5 (undefined): rejected by range, the node goes on."""
    from hil.bus.e2e import crc8

    rx, tx = Node("PLANT", channel(), CODEC), channel()
    msg = CODEC.db.get_message_by_name("CTRL_STATUS")
    payload = bytearray(msg.encode({"Mode": 5, "FaultFlags": 0, "SolveTimeUs": 10, "YawMomentCmd": 0.0,
                                    "CtrlStatusCounter": 0, "CtrlStatusCrc": 0}, strict=False))  # fmt: skip
    payload[7] = crc8(CODEC.data_id("CTRL_STATUS"), bytes(payload[:7]))
    tx.send(can.Message(arbitration_id=msg.frame_id, data=bytes(payload), is_extended_id=False))
    assert rx.poll(0.5, 0.0) is None
    assert rx.rejected["CTRL_STATUS"] == {"range": 1} and "CTRL_STATUS" not in rx.latest


@pytest.mark.realtime
def test_losing_the_brake_ecu_times_out_the_brake_path_alone(channel, tmp_path):
    """Real time, brakes from the ECU: the ECU stops, the controller goes on. The brakes go to
    their safe default (equal torques), the rudder keeps following its commands."""
    # a 0.25 s command time-out (the rig's is 50 ms): the stand-in controller and ECU below are a
    # Python loop on a possibly loaded host, whose own stalls must not time out a path
    node = PlantNode(SCENARIO, channel(), CODEC, brakes="ecu", out_dir=tmp_path, duration_s=1.0, command_timeout_s=0.25)
    peer = channel()
    worker = threading.Thread(target=node.run_realtime, daemon=True)
    worker.start()
    _announce_controller(peer)
    peer.send(CODEC.encode("BRAKE_STATUS", {"LeftBrakeTorqueApplied": 0.0, "RightBrakeTorqueApplied": 0.0,
                                            "AntiskidActiveLeft": 0, "AntiskidActiveRight": 0, "Fault": 0}, 0))  # fmt: skip
    t_end, k_ecu = time.monotonic() + 120, 1  # until the plant's run is over (its start-up not counted)
    while worker.is_alive() and time.monotonic() < t_end:
        m = peer.recv(0.05)
        if m is None or m.arbitration_id != CODEC.frame_id("WHEEL_SPEEDS"):
            continue
        c = m.data[6] & 0xF
        peer.send(CODEC.encode("RUDDER_CMD", {"RudderAngleCmd": 4.0}, c))
        peer.send(CODEC.encode("BRAKE_TORQUE_CMD", {"LeftBrakeTorqueCmd": 30000.0, "RightBrakeTorqueCmd": 40000.0}, c))
        if node.rows and node.rows[-1][0] < 0.3:  # the ECU answers for 0.3 s, then is gone
            peer.send(CODEC.encode("BRAKE_STATUS", {"LeftBrakeTorqueApplied": 30000.0, "RightBrakeTorqueApplied": 40000.0,
                                                    "AntiskidActiveLeft": 0, "AntiskidActiveRight": 0, "Fault": 0}, k_ecu & 0xF))  # fmt: skip
            k_ecu += 1
    worker.join(30.0)
    assert not worker.is_alive()
    assert node.command_timeouts == {"rudder": 0, "brakes": 1}, node.command_timeouts
    idx = {n: i for i, n in enumerate(COLUMNS)}
    last = node.rows[-1]
    assert last[-1] == 2.0, "only the brake path is flagged (CommandTimeout bit 1)"
    assert last[idx["rudder_cmd_deg"]] == pytest.approx(4.0), "the rudder still follows the controller"
    assert last[idx["brake_left_Nm"]] == pytest.approx(last[idx["brake_right_Nm"]], rel=1e-3), "equal brakes: no yaw moment"


def test_brake_ecu_keeps_antiskid_on_while_it_holds_after_a_command_timeout():
    """No command for longer than its time-out: it holds the mean torque, and a gear that
    starts to skid still has its torque released (on both gears: the smaller scale)."""
    ecu = BrakeEcu(A320, command_timeout_s=0.05)
    rolling = (190.0, 125.0, 125.0)
    for k in range(30):
        ecu.step(k * 0.01, 0.01, (50000.0, 50000.0), rolling)
    v_ref = 190.0 * A320.nose_gear.rolling_radius_m
    locked_left = 0.5 * v_ref / A320.main_gear.rolling_radius_m
    held = [ecu.step(k * 0.01, 0.01, None, rolling) for k in range(30, 40)]
    assert held[-1].fault == EcuFault.CMD_TIMEOUT and held[-1].left_applied_Nm > 45000.0
    skid = [ecu.step(k * 0.01, 0.01, None, (190.0, locked_left, 125.0)) for k in range(40, 60)]
    assert skid[-1].antiskid_left and skid[-1].fault == EcuFault.CMD_TIMEOUT
    assert skid[-1].left_applied_Nm < 10000.0 and skid[-1].right_applied_Nm < 10000.0, skid[-1]
