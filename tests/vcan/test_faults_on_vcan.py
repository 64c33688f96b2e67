"""The rig with the brake-ECU node on the kernel's vcan0: a bus-error frame and an unknown id,
injected with can-utils' cansend mid-run, reach every node past its kernel receive filter and
are counted; the ECU's filter keeps out every DBC message it neither reads nor sends. Judged on
the session's ``lockstep_run`` (tests/vcan/conftest.py), whose other injected faults are
test_lockstep_on_vcan's."""

from __future__ import annotations

import json

import pytest

from tests.vcan.peers import DIAG_IDS, DURATION_S, check_e2e, ignored_by, load_dbc, without_injected

pytestmark = pytest.mark.vcan

DB = load_dbc()
# what each node rejects of the faults that test_lockstep_on_vcan injects: the bad-CRC
# WHEEL_SPEEDS reaches the ECU too (it reads wheel speeds for its anti-skid); the short
# INERTIAL and the bad RUDDER_CMD are dropped by its kernel filter
REJECTED = {"plant": {"RUDDER_CMD": {"crc": 1}}, "ctrl": {"WHEEL_SPEEDS": {"crc": 1}, "INERTIAL": {"dlc": 1}},
            "becu": {"WHEEL_SPEEDS": {"crc": 1}}}  # fmt: skip
FOREIGN = {"plant": {"WHEEL_SPEEDS": 1, "INERTIAL": 1}, "ctrl": {"RUDDER_CMD": 1}, "becu": {}}


def test_error_frames_and_unknown_ids_reach_every_node_past_its_kernel_filter(lockstep_run):
    run = lockstep_run
    assert run.sensors_before >= 3 and run.sensor_after, (run.sensors_before, run.sensor_after)
    nodes = {p.stem: json.loads(p.read_text()) for p in (run.out / "nodes").glob("*.json")}
    assert {"plant", "ctrl", "becu"} <= set(nodes), sorted(nodes)
    for name in ("plant", "ctrl", "becu"):
        st = nodes[name]
        got = {k: st[k] for k in ("error_frames", "unknown_ids", "kernel_filter", "rejected", "foreign_senders", "tx_dropped")}
        # the plant and the controller send or read every DBC message: nothing to filter
        filtered = bool(ignored_by(DB, name.upper()))
        assert got == {"error_frames": 1, "unknown_ids": 1, "kernel_filter": filtered, "rejected": REJECTED[name],
                       "foreign_senders": FOREIGN[name], "tx_dropped": {}}, f"{name}: {got}"  # fmt: skip
    ignored_by_becu = ignored_by(DB, "BECU")
    on_bus = {n: sum(1 for m in run.capture if m.arbitration_id == DB.get_message_by_name(n).frame_id) for n in ignored_by_becu}
    assert len(on_bus) == 4 and all(n > 10 for n in on_bus.values()), f"frames on the bus the ECU does not read: {on_bus}"
    assert nodes["becu"]["not_for_this_node"] == 0, f"becu sorted out {nodes['becu']['not_for_this_node']} frames itself; on the bus: {on_bus}"
    errors = [f for f in run.capture if f.is_error_frame]
    assert len(errors) == 1, f"candump saw {len(errors)} error frames"


def test_the_rig_with_the_brake_ecu_node_keeps_the_runway_and_its_frames_sound(lockstep_run):
    run = lockstep_run
    m = json.loads((run.out / "metrics.json").read_text())
    assert m["end_reason"] == "max_time" and abs(m["sim_time_s"] - DURATION_S) < 0.011, (m["end_reason"], m["sim_time_s"])
    assert not m["left_runway"] and m["max_abs_lateral_m"] < 0.5, (m["left_runway"], m["max_abs_lateral_m"])
    # hil run --no-plot: every end file but the plot
    files = {name: (run.out / name).exists() for name in ("plot.png", "recording.rrd", "bus.mf4", "timeseries.csv", "timing.json")}
    assert files == {**dict.fromkeys(files, True), "plot.png": False}, files
    becu = json.loads((run.out / "nodes" / "becu.json").read_text())
    plant = json.loads((run.out / "nodes" / "plant.json").read_text())
    sent, announced = becu["sent"]["BRAKE_STATUS"], becu["announced"].get("BRAKE_STATUS", 0)
    # the plant also hears the ECU's start-barrier announcements, those after its socket opened
    got = plant["received"]["BRAKE_STATUS"]
    assert sent == becu["periods"] >= round(DURATION_S / 0.01) and sent <= got <= sent + announced, \
        f"BRAKE_STATUS: ECU sent {sent} in {becu['periods']} periods and announced {announced}; plant received {got}"  # fmt: skip
    # the rig's own frames on the wire, without the injected ones
    rig = [f for f in without_injected(run) if not f.is_error_frame and f.arbitration_id not in DIAG_IDS]
    counters = check_e2e(DB, rig)
    assert counters.get("BRAKE_STATUS"), sorted(counters)


def test_the_brake_ecu_answers_uds_on_vcan0_at_the_runs_end(lockstep_run):
    """``hil run --diag read`` on the kernel's vcan0: the tester's ISO-TP requests and the ECU's
    answers on dbc/aog_diag.toml's ids are in candump's capture, after the run's nodes but the
    ECU had gone; dtcs.json was read without an error, and this run's injected frames (a bad-CRC
    WHEEL_SPEEDS among them) are each one period's, shorter than any DTC's debounce, so none is
    set."""
    read = json.loads((lockstep_run.out / "dtcs.json").read_text())
    assert read["error"] is None, read
    assert all(d["status"] & 0x2F == 0 for d in read["dtcs"]), read["dtcs"]
    ids = [m.arbitration_id for m in lockstep_run.capture]
    assert 0x7A0 in ids and 0x7A8 in ids, "no ISO-TP request (0x7A0) or response (0x7A8) on vcan0"
    becu = json.loads((lockstep_run.out / "nodes" / "becu.json").read_text())
    assert becu["uds_requests"] >= 1 and becu["isotp_frames_sent"] >= 1, {k: becu.get(k) for k in ("uds_requests", "isotp_frames_sent")}
