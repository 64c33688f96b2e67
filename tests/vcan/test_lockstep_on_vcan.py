"""The rig in lockstep on the kernel's vcan0 (its brake-ECU node among the nodes), watched by
can-utils' candump and two more recorders, with faulty frames injected by cansend while it
runs: the same metrics as SIL, each fault counted under its reason, and every frame the rig put
on the wire sound by the ICD alone."""

from __future__ import annotations

import dataclasses
import json

import pytest

from hil.config.scenario import load_scenario
from hil.sil.loop import run_sil
from tests.metrics_equal import metrics_differ
from tests.vcan.peers import (BUS, DIAG_IDS, DURATION_S, SCENARIO, check_e2e, counter_breaks, ignored_by, injected_keys, key, load_dbc,
                              read_log, without_injected)  # fmt: skip

pytestmark = pytest.mark.vcan

PERIODIC = ("WHEEL_SPEEDS", "INERTIAL", "RUNWAY_POSITION", "RUDDER_CMD", "BRAKE_TORQUE_CMD")  # one per period, run only
PERIODS = round(DURATION_S / 0.01)


def _nodes(run) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in (run.out / "nodes").glob("*.json")}


def test_lockstep_on_vcan0_gives_the_metrics_of_sil(lockstep_run):
    """Rejected and ignored frames leave the closed loop as it is: still SIL's (with the
    brake-ECU model, ``hil sil --brakes ecu``), exactly."""
    bus = json.loads((lockstep_run.out / "metrics.json").read_text())
    sil = run_sil(dataclasses.replace(load_scenario(SCENARIO), max_time_s=DURATION_S), "lqr", brakes="ecu").metrics
    diff = metrics_differ(sil, bus)
    assert not diff, f"lockstep on {BUS} differs from SIL (sil, bus) in {diff}"
    assert bus["end_reason"] == "max_time" and abs(bus["sim_time_s"] - DURATION_S) < 0.011, (bus["end_reason"], bus["sim_time_s"])
    assert f"on {BUS}" in lockstep_run.stdout, lockstep_run.stdout[:300]


def test_injected_faults_are_counted_by_reason_and_nothing_else_is_lost(lockstep_run):
    """Injected some 40 periods in, while the run went on: a WHEEL_SPEEDS with a bad CRC, an
    INERTIAL with DLC 2, an unknown id, and a RUDDER_CMD with a bad CRC (the controller's own
    id), and a bus-error frame. The repeated counter is in test_socket_options_on_vcan (see
    ``fault_frames``); what the brake ECU makes of them, in test_faults_on_vcan."""
    assert lockstep_run.sensors_before >= 3 and lockstep_run.sensor_after, \
        f"injected after {lockstep_run.sensors_before} sensor frames; sensors after: {lockstep_run.sensor_after}"  # fmt: skip
    without_injected(lockstep_run)  # each injected frame is on the wire
    nodes = _nodes(lockstep_run)
    plant, ctrl = nodes["plant"], nodes["ctrl"]
    want_ctrl = {"WHEEL_SPEEDS": {"crc": 1}, "INERTIAL": {"dlc": 1}}
    want_plant = {"RUDDER_CMD": {"crc": 1}}
    assert ctrl["rejected"] == want_ctrl, f"ctrl rejected {ctrl['rejected']}, expected {want_ctrl}"
    assert plant["rejected"] == want_plant, f"plant rejected {plant['rejected']}, expected {want_plant}"
    # a frame on a node's own id that it did not send is a second sender: the bad WHEEL_SPEEDS
    # and the short INERTIAL for the plant, the bad RUDDER_CMD for the controller
    assert plant["foreign_senders"] == {"WHEEL_SPEEDS": 1, "INERTIAL": 1}, f"plant foreign_senders {plant['foreign_senders']}"
    assert ctrl["foreign_senders"] == {"RUDDER_CMD": 1}, f"ctrl foreign_senders {ctrl['foreign_senders']}"
    for name, st in (("plant", plant), ("ctrl", ctrl)):
        assert st["received"].get("BRAKE_STATUS", 0) >= nodes["becu"]["sent"]["BRAKE_STATUS"], f"{name}: BRAKE_STATUS {st['received']}"
        assert st["error_frames"] == 1, f"{name}: error_frames {st['error_frames']}, expected the one injected"
        assert st["unknown_ids"] == 1, f"{name}: unknown_ids {st['unknown_ids']}, expected the one 0x555"
        # both send or read every DBC message, so a kernel filter would drop nothing
        assert st["kernel_filter"] is bool(ignored_by(load_dbc(), name.upper())), f"{name}: kernel_filter {st['kernel_filter']}"
        # SocketCAN gives no echo of a node's own frames
        rest = {k: st[k] for k in ("own_echoes_dropped", "not_for_this_node", "tx_retries") if st[k]}
        assert not rest and not st["tx_dropped"], f"{name}: {rest}, tx_dropped {st['tx_dropped']}"
    for m in ("WHEEL_SPEEDS", "INERTIAL", "RUNWAY_POSITION"):
        assert plant["sent"][m] == ctrl["received"][m] >= PERIODS, f"{m}: plant sent {plant['sent'][m]}, ctrl received {ctrl['received'].get(m)}"
    for m in ("RUDDER_CMD", "BRAKE_TORQUE_CMD"):
        assert ctrl["sent"][m] == plant["received"][m] >= PERIODS, f"{m}: ctrl sent {ctrl['sent'][m]}, plant received {plant['received'].get(m)}"
    assert any(f[0] == 0x555 for f in map(key, read_log(lockstep_run.out / "bus.log"))), "the run's recorder missed the unknown id"


def test_candump_sees_every_frame_of_the_rig_sound_by_the_icd_alone(lockstep_run):
    """candump (can-utils, its own socket) captured the run from before the first frame; each
    frame the rig sent (the capture without the injected ones) decodes with cantools against
    the DBC, carries a good CRC-8 (computed here from the DBC's data id), and every message's
    alive counter advances by one. The start barrier's announcements come before the run's
    first WHEEL_SPEEDS; a sender may restart its counter there (lockstep counters are the
    period number), nowhere else."""
    # the injected error frame out, and the diagnostic link's frames after the run (hil run --diag's
    # tester and the ECU: ISO-TP on dbc/aog_diag.toml's ids, not the ICD's)
    frames = [f for f in without_injected(lockstep_run) if not f.is_error_frame and f.arbitration_id not in DIAG_IDS]
    counters_all = check_e2e(load_dbc(), frames)
    first = next(i for i, m in enumerate(frames) if m.arbitration_id == 0x110)
    before = check_e2e(load_dbc(), frames[:first])
    for name, seq in counters_all.items():
        n_before = len(before.get(name, []))
        for part, s in (("start-up", seq[:n_before]), ("run", seq[n_before:])):
            assert not counter_breaks(s), f"{name} ({part}): counter breaks (index, previous, this) {counter_breaks(s)[:5]}"
    for name in PERIODIC:
        seq = counters_all.get(name, [])
        assert name not in before and len(seq) >= PERIODS and seq[0] == 0, f"{name}: {len(seq)} frames, first counters {seq[:3]}"
    assert {"PLANT_STATUS", "CTRL_STATUS"} <= set(before), f"no start-barrier announcements before the run: {sorted(before)}"


def same_frames(a: list, b: list) -> bool:
    """The same frames, each id's in the same order. Frames of two senders sent at one instant
    may reach two sockets in either order: the kernel delivers each frame to every socket in a
    loop of its own, and on two CPUs two such loops interleave (seen in the VM: a PLANT_STATUS
    and a RUDDER_CMD swapped between candump and the run's recorder). One sender's frames, and
    so one id's, keep their order."""
    ids = {f[0] for f in a} | {f[0] for f in b}
    return len(a) == len(b) and all([f for f in a if f[0] == i] == [f for f in b if f[0] == i] for i in ids)


def test_three_recorders_agree_frame_for_frame(lockstep_run):
    """candump -L, hil record to .asc and to .blf (the latter opening vcan0 by python-can's own
    options, ``-i socketcan -c vcan0 -b 500000``), all listening before the first frame: the
    two hil recordings are the capture up to the end-of-run frame, injected frames included,
    and the run's own bus.log (its recorder starts with the run) is a contiguous part of it:
    every frame, none twice, each id's in order (``same_frames``)."""
    capture = [key(m) for m in lockstep_run.capture]
    assert set(injected_keys(lockstep_run)) <= set(capture)
    for path in lockstep_run.recordings:
        got = [key(m) for m in read_log(path)]
        assert got and same_frames(got, capture[: len(got)]), \
            f"{path.name}: {len(got)} frames, first difference at {_first_diff(got, capture)}"  # fmt: skip
        assert got[-1][0] == 0x140, f"{path.name} ends with id {got[-1][0]:#x}, not the end-of-run PLANT_STATUS"
        assert set(injected_keys(lockstep_run)) <= set(got), f"{path.name} lacks injected frames"
    own = [key(m) for m in read_log(lockstep_run.out / "bus.log")]
    assert own and any(same_frames(capture[i:i + len(own)], own) for i in range(len(capture) - len(own) + 1)), \
        f"bus.log ({len(own)} frames) is not a contiguous part of candump's {len(capture)}"  # fmt: skip


def _first_diff(a: list, b: list) -> str:
    for i, (x, y) in enumerate(zip(a, b, strict=False)):
        if x != y:
            return f"frame {i}: {x} != {y}"
    return f"length {len(a)} vs {len(b)}"
