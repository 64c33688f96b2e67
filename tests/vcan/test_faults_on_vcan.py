"""Frames the rig did not send, injected with can-utils' cansend while a run goes on vcan0:
each is counted by every node that reads its id, under its reason, and the run carries on.
And the socket options a node sets: kernel receive filters, error frames."""

from __future__ import annotations

import json

import pytest

from tests.vcan.peers import (DURATION_S, InjectedRun, check_e2e, e2e_fields, frame_text, key, load_dbc, read_log,
                              run_with_injections, with_good_crc)  # fmt: skip

pytestmark = pytest.mark.vcan

DB = load_dbc()
FIELDS = {f.name: f for f in e2e_fields(DB).values()}
ID = {name: f_id for f_id, f in e2e_fields(DB).items() for name in [f.name]}


def _good(name: str, counter: int) -> bytes:
    # all signals zero (in range for every message of this DBC) but the alive counter, byte 6
    return with_good_crc(FIELDS[name], bytes(6) + bytes([counter]))


def _bad_crc(name: str, counter: int) -> bytes:
    good = _good(name, counter)
    return good[:7] + bytes([good[7] ^ 0x5A])


# internal brakes: no brake ECU in the run, so nobody else sends BRAKE_STATUS and its sequence
# is ours alone: the first frame is taken, the same frame again is a repeated counter
FAULTS = {
    "crc": frame_text(ID["WHEEL_SPEEDS"], _bad_crc("WHEEL_SPEEDS", 5)),
    "dlc": frame_text(ID["INERTIAL"], bytes([1, 2])),
    "first": frame_text(ID["BRAKE_STATUS"], _good("BRAKE_STATUS", 3)),
    "repeated": frame_text(ID["BRAKE_STATUS"], _good("BRAKE_STATUS", 3)),
    "unknown": frame_text(0x555, bytes.fromhex("DEADBEEF")),
    "foreign": frame_text(ID["RUDDER_CMD"], _bad_crc("RUDDER_CMD", 7)),  # on the controller's own id
}
ERROR_FRAME = "20000080#0000000000000000"  # CAN_ERR_FLAG | CAN_ERR_BUSERROR, as a controller reports it
UNKNOWN = frame_text(0x555, bytes.fromhex("0102"))


@pytest.fixture(scope="module")
def fault_run(tmp_path_factory) -> InjectedRun:
    d = tmp_path_factory.mktemp("faults")
    return run_with_injections(d / "run", d / "capture.log", ("--controller", "lqr", "--brakes", "internal"), list(FAULTS.values()))


@pytest.fixture(scope="module")
def ecu_run(tmp_path_factory) -> InjectedRun:
    d = tmp_path_factory.mktemp("ecu")
    return run_with_injections(d / "run", d / "capture.log", ("--controller", "lqr", "--brakes", "ecu"), [ERROR_FRAME, UNKNOWN])


def _nodes(run: InjectedRun) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in (run.out / "nodes").glob("*.json")}


def _injected_on_the_wire(run: InjectedRun) -> None:
    """Each injected data frame is in candump's capture (error frames are counted apart), and
    the run was still sending after the last one."""
    frames = {(m.arbitration_id, bytes(m.data)) for m in run.capture if not m.is_error_frame}
    for text in run.injected:
        fid, data = text.split("#")
        if len(fid) == 3:
            assert (int(fid, 16), bytes.fromhex(data)) in frames, f"{text} is not in candump's capture"
    assert run.sensors_before >= 3 and run.sensor_after, f"injected after {run.sensors_before} sensor frames; any after: {run.sensor_after}"


def test_injected_faults_are_counted_by_reason_and_the_run_goes_on(fault_run):
    _injected_on_the_wire(fault_run)
    m = json.loads((fault_run.out / "metrics.json").read_text())
    assert m["end_reason"] == "max_time" and abs(m["sim_time_s"] - DURATION_S) < 0.011, (m["end_reason"], m["sim_time_s"])
    nodes = _nodes(fault_run)
    plant, ctrl = nodes["plant"], nodes["ctrl"]
    want_ctrl = {"WHEEL_SPEEDS": {"crc": 1}, "INERTIAL": {"dlc": 1}, "BRAKE_STATUS": {"repeated": 1}}
    want_plant = {"RUDDER_CMD": {"crc": 1}, "BRAKE_STATUS": {"repeated": 1}}
    assert ctrl["rejected"] == want_ctrl, f"ctrl rejected {ctrl['rejected']}, expected {want_ctrl}"
    assert plant["rejected"] == want_plant, f"plant rejected {plant['rejected']}, expected {want_plant}"
    for name, st in (("plant", plant), ("ctrl", ctrl)):
        assert st["received"].get("BRAKE_STATUS") == 1, f"{name}: BRAKE_STATUS received {st['received'].get('BRAKE_STATUS')}, expected the first of the pair"
        assert st["unknown_ids"] == 1, f"{name}: unknown_ids {st['unknown_ids']}, expected the one 0x555"
    assert ctrl["foreign_senders"] == {"RUDDER_CMD": 1}, f"ctrl foreign_senders {ctrl['foreign_senders']}"
    assert plant["foreign_senders"] == {}, f"plant foreign_senders {plant['foreign_senders']}"
    log = [key(f) for f in read_log(fault_run.out / "bus.log")]
    assert any(f[0] == 0x555 for f in log), "the run's recorder did not record the unknown id"


def test_error_frames_and_unknown_ids_reach_every_node_past_its_kernel_filter(ecu_run):
    """With the brake ECU: a bus-error frame and an unknown id, injected mid-run, are counted
    once by each node; the ECU's kernel filter kept out every DBC message it neither reads nor
    sends (candump saw thousands of them), so it never had to sort one out itself."""
    _injected_on_the_wire(ecu_run)
    nodes = _nodes(ecu_run)
    assert {"plant", "ctrl", "becu"} <= set(nodes), sorted(nodes)
    for name in ("plant", "ctrl", "becu"):
        st = nodes[name]
        got = {k: st[k] for k in ("error_frames", "unknown_ids", "kernel_filter", "rejected", "foreign_senders", "tx_dropped")}
        assert got == {"error_frames": 1, "unknown_ids": 1, "kernel_filter": True, "rejected": {}, "foreign_senders": {},
                       "tx_dropped": {}}, f"{name}: {got}"  # fmt: skip
    ignored_by_becu = ("INERTIAL", "RUNWAY_POSITION", "RUDDER_CMD", "CTRL_STATUS")
    on_bus = {n: sum(1 for m in ecu_run.capture if m.arbitration_id == ID[n]) for n in ignored_by_becu}
    assert all(n > 10 for n in on_bus.values()), f"frames on the bus the ECU does not read: {on_bus}"
    assert nodes["becu"]["not_for_this_node"] == 0, f"becu sorted out {nodes['becu']['not_for_this_node']} frames itself; on the bus: {on_bus}"
    m = json.loads((ecu_run.out / "metrics.json").read_text())
    assert m["end_reason"] == "max_time" and not m["left_runway"], (m["end_reason"], m["left_runway"])
    errors = [f for f in ecu_run.capture if f.is_error_frame]
    assert len(errors) == 1, f"candump saw {len(errors)} error frames"
    # everything else on the wire is the rig's own, and sound
    rig = [f for f in ecu_run.capture if not f.is_error_frame and f.arbitration_id != 0x555]
    assert len(rig) == len(ecu_run.capture) - 2
    check_e2e(DB, rig)
