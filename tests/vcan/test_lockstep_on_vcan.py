"""The rig in lockstep on the kernel's vcan0, watched by can-utils' candump and two more
recorders: the same metrics as SIL, and every frame on the wire sound by the ICD alone."""

from __future__ import annotations

import dataclasses
import json

import pytest

from hil.runs.sil import run_sil
from hil.scenario import load_scenario
from tests.test_rig import NOT_COMPARED
from tests.vcan.peers import BUS, DURATION_S, SCENARIO, check_e2e, counter_breaks, key, load_dbc, read_log

pytestmark = pytest.mark.vcan

PERIODIC = ("WHEEL_SPEEDS", "INERTIAL", "RUNWAY_POSITION", "RUDDER_CMD", "BRAKE_TORQUE_CMD")  # one per period, run only
PERIODS = round(DURATION_S / 0.01)


def test_lockstep_on_vcan0_gives_the_metrics_of_sil(lockstep_run):
    bus = json.loads((lockstep_run.out / "metrics.json").read_text())
    sil = run_sil(dataclasses.replace(load_scenario(SCENARIO), max_time_s=DURATION_S), "lqr").metrics
    diff = {k: (sil[k], bus.get(k)) for k in sil if k not in NOT_COMPARED and sil[k] != bus.get(k)}
    assert not diff, f"lockstep on {BUS} differs from SIL (sil, bus) in {diff}"
    assert bus["end_reason"] == "max_time" and abs(bus["sim_time_s"] - DURATION_S) < 0.011, (bus["end_reason"], bus["sim_time_s"])
    assert f"on {BUS}" in lockstep_run.stdout, lockstep_run.stdout[:300]


def test_nodes_on_vcan0_lose_reject_and_echo_nothing(lockstep_run):
    nodes = {p.stem: json.loads(p.read_text()) for p in (lockstep_run.out / "nodes").glob("*.json")}
    assert {"plant", "ctrl"} <= set(nodes), sorted(nodes)
    plant, ctrl = nodes["plant"], nodes["ctrl"]
    for name, st in (("plant", plant), ("ctrl", ctrl)):
        assert st["kernel_filter"] is True, f"{name}: no kernel filter on its SocketCAN socket"
        # SocketCAN gives no echo of a node's own frames; the others' must all be sound
        bad = {k: st[k] for k in ("rejected", "foreign_senders", "tx_dropped") if st[k]}
        bad |= {k: st[k] for k in ("own_echoes_dropped", "unknown_ids", "not_for_this_node", "error_frames") if st[k]}
        assert not bad, f"{name}: {bad}"
    for m in ("WHEEL_SPEEDS", "INERTIAL", "RUNWAY_POSITION"):
        assert plant["sent"][m] == ctrl["received"][m] >= PERIODS, f"{m}: plant sent {plant['sent'][m]}, ctrl received {ctrl['received'].get(m)}"
    for m in ("RUDDER_CMD", "BRAKE_TORQUE_CMD"):
        assert ctrl["sent"][m] == plant["received"][m] >= PERIODS, f"{m}: ctrl sent {ctrl['sent'][m]}, plant received {plant['received'].get(m)}"


def test_candump_sees_every_frame_sound_by_the_icd_alone(lockstep_run):
    """candump (can-utils, its own socket) captured the run from before the first frame; each
    frame decodes with cantools against the DBC, carries a good CRC-8 (computed here from the
    DBC's data id), and every message's alive counter advances by one. The start barrier's
    announcements come before the run's first WHEEL_SPEEDS; a sender may restart its counter
    there (lockstep counters are the period number), nowhere else."""
    frames = lockstep_run.capture
    counters_all = check_e2e(load_dbc(), frames)
    first = next(i for i, m in enumerate(frames) if m.arbitration_id == 0x110)
    before = check_e2e(load_dbc(), frames[:first])
    for name, seq in counters_all.items():
        n_before = len(before.get(name, []))
        startup, run = seq[:n_before], seq[n_before:]
        for part, s in (("start-up", startup), ("run", run)):
            assert not counter_breaks(s), f"{name} ({part}): counter breaks (index, previous, this) {counter_breaks(s)[:5]}"
    for name in PERIODIC:
        seq = counters_all.get(name, [])
        assert name not in before and len(seq) >= PERIODS and seq[0] == 0, f"{name}: {len(seq)} frames, first counters {seq[:3]}"
    assert {"PLANT_STATUS", "CTRL_STATUS"} <= set(before), f"no start-barrier announcements before the run: {sorted(before)}"


def test_three_recorders_agree_frame_for_frame(lockstep_run):
    """candump -L, hil record to .asc and to .blf, all listening before the first frame: the
    two hil recordings are the capture up to the end-of-run frame, and the run's own bus.log
    (its recorder starts with the run) is the tail of it."""
    capture = [key(m) for m in lockstep_run.capture]
    for path in (lockstep_run.asc, lockstep_run.blf):
        got = [key(m) for m in read_log(path)]
        assert got and got == capture[: len(got)], f"{path.name}: {len(got)} frames, first difference at {_first_diff(got, capture)}"
        assert got[-1][0] == 0x140, f"{path.name} ends with id {got[-1][0]:#x}, not the end-of-run PLANT_STATUS"
    own = [key(m) for m in read_log(lockstep_run.out / "bus.log")]
    assert own and any(capture[i:i + len(own)] == own for i in range(len(capture) - len(own) + 1)), \
        f"bus.log ({len(own)} frames) is not a contiguous part of candump's {len(capture)}"  # fmt: skip


def _first_diff(a: list, b: list) -> str:
    for i, (x, y) in enumerate(zip(a, b)):
        if x != y:
            return f"frame {i}: {x} != {y}"
    return f"length {len(a)} vs {len(b)}"
