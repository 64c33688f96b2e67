"""The rig on a real bus: nodes as real processes on udp_multicast in a private namespace.

``hil run`` makes the namespace itself (unshare -n, root); these tests start it as a user would.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import can
import pytest

from hil.bus.dbc import DEFAULT_DBC
from hil.bus.signals import Phase
from hil.config.scenario import load_scenario
from hil.sil.loop import run_sil
from tests.conftest import hil, short_scenario
from tests.metrics_equal import metrics_differ
from tests.rig_events import run_events_of

pytestmark = [pytest.mark.bus, pytest.mark.slow]



def hil_run(out: Path, *args: str, timeout: float = 600, plot: bool = False) -> subprocess.CompletedProcess:
    return hil("run", "--bus", "udp_multicast", "--out", str(out), *args, timeout=timeout, ok=True, plot=plot)


@pytest.fixture(scope="module")
def ecu_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("rig") / "ecu"
    hil_run(out, "--controller", "mpc", "--brakes", "ecu", plot=True)
    return out


@pytest.mark.parametrize("controller", ["lqr", "mpc"])
def test_lockstep_gives_the_same_metrics_as_sil(tmp_path, controller):
    out = tmp_path / controller
    hil_run(out, "--controller", controller, "--brakes", "internal", "--mode", "lockstep")
    bus = json.loads((out / "metrics.json").read_text())
    sil = run_sil(load_scenario("paper-0.9-0.3"), controller).metrics
    diff = metrics_differ(sil, bus)
    assert not diff, f"{controller}: lockstep differs from SIL in {diff}"
    assert not bus["left_runway"]
    # what hil test's specs are checked against (hil.artefacts.names) lists every key either writes
    from hil.artefacts.names import BUS_METRICS, RUN_METRICS

    unlisted = (set(sil) | set(bus)) - set(RUN_METRICS) - set(BUS_METRICS)
    assert not unlisted, f"metrics.json keys missing from hil.artefacts.names: {sorted(unlisted)}"


def _loop_frames(run: Path) -> dict[int, list[bytes]]:
    """The closed loop's frames of a run's bus.log, each id's in order, from the first WHEEL_SPEEDS
    on (the start barrier's announcements before it depend on the wall clock)."""
    with can.LogReader(str(run / "bus.log")) as reader:
        frames = list(reader)
    first = next(i for i, m in enumerate(frames) if m.arbitration_id == 0x110)
    out: dict[int, list[bytes]] = {}
    for m in frames[first:]:
        if m.arbitration_id in (0x110, 0x120, 0x130, 0x210, 0x220, 0x310):  # sensors, commands, BRAKE_STATUS
            out.setdefault(m.arbitration_id, []).append(bytes(m.data))
    return out


def test_nodes_started_as_new_interpreters_give_the_forked_nodes_run(tmp_path, ecu_run):
    """``HIL_NODE_START=exec``: every node a new interpreter (``python -m hil.cli NODE``), the
    way hil run starts them where it cannot fork (hil.nodes.forked). The same closed loop, frame
    for frame, as ``ecu_run``'s, whose nodes were forked."""
    out = tmp_path / "exec"
    hil("run", "--bus", "udp_multicast", "--out", str(out), "--controller", "mpc", "--brakes", "ecu", "--duration", "3",
        env={**os.environ, "HIL_NODE_START": "exec"}, ok=True)  # fmt: skip
    forked, execd = _loop_frames(ecu_run), _loop_frames(out)
    assert sorted(execd) == sorted(forked), (sorted(execd), sorted(forked))
    for fid, frames in execd.items():
        n = len(frames) - 1  # the last period's may be cut by the end of the shorter run
        assert n >= 250 and frames[:n] == forked[fid][:n], \
            f"{fid:#x}: {n} frames started by exec, first difference at " \
            f"{next((i for i, (a, b) in enumerate(zip(frames, forked[fid], strict=False)) if a != b), None)}"  # fmt: skip


def test_bus_log_decodes_with_the_cantools_command_line(ecu_run):
    log = ecu_run / "bus.log"
    frames = sum(1 for line in log.read_text().splitlines() if line.strip())
    with open(log) as fh:
        p = subprocess.run([sys.executable, "-m", "cantools", "decode", str(DEFAULT_DBC)], stdin=fh, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    out = p.stdout
    assert out.count("WHEEL_SPEEDS(") > 1000 and out.count("BRAKE_STATUS(") > 1000, out[:500]
    for signal in ("LateralPosition:", "RudderAngleCmd:", "LeftBrakeTorqueApplied:", "WheelSpeedsCrc:", "Phase:"):
        assert signal in out, f"{signal} not in the decoded log"
    assert "Unknown" not in out and out.count("\n") >= frames, f"{frames} frames, {out.count(chr(10))} lines decoded"


def test_the_rig_with_the_brake_ecu_keeps_the_runway_and_loses_nothing(ecu_run):
    m = json.loads((ecu_run / "metrics.json").read_text())
    t = json.loads((ecu_run / "timing.json").read_text())
    assert not m["left_runway"] and m["max_abs_lateral_m"] < 0.5, {k: m[k] for k in ("left_runway", "max_abs_lateral_m")}
    assert m["end_reason"] == "stopped"
    for name, entry in t["per_message"].items():
        assert entry["sent"] > 0, f"{name} never sent"
        # after the end: the plant announces it three times (UDP has no retransmission) and the
        # receivers leave after the first; the controller's last CTRL_STATUS (FINISHED) comes
        # when the plant has gone
        expected = entry["sent"] - {"PLANT_STATUS": 2, "CTRL_STATUS": 1}.get(name, 0)
        for node, n in entry["received"].items():
            # lockstep on a loss-free bus: every frame reaches every receiver, none rejected
            assert n >= expected, f"{name}: {node} received {n} of {entry['sent']}"
            assert not entry["rejected"][node], f"{name}: {node} rejected {entry['rejected'][node]}"
    assert (ecu_run / "plot.png").read_bytes()[:4] == b"\x89PNG"
    becu = json.loads((ecu_run / "nodes" / "becu.json").read_text())
    assert becu["periods"] == t["per_message"]["BRAKE_TORQUE_CMD"]["sent"]
    lat = t["sensor_to_command_latency"]
    assert lat["n"] > 1000 and lat["unanswered"] == 0, lat


def test_a_clean_lockstep_run_confirms_no_dtc_and_runs_every_monitor(ecu_run):
    """The emulated ECU's DTC memory as it left it (nodes/becu.json, hil.diag.ecu): on the
    study's runway, the whole stop, nothing confirmed, nothing pending, and every monitor ran
    (the testNotCompleted bits, 0x10 and 0x40, cleared), but C1016's, the aircraft data's, which
    a run without a restbus never tests (0x50: untested, as ISO 14229-1 has it)."""
    becu = json.loads((ecu_run / "nodes" / "becu.json").read_text())
    dtcs = becu["dtcs"]
    assert set(dtcs) == {"C1012", "C1013", "C1014", "C1015", "C1016"}, dtcs
    assert dtcs.pop("C1016")["status"] == 0x50, becu["dtcs"]
    said = {code: (f"{d['status']:#04x}", d["bits"]) for code, d in dtcs.items()}
    assert all(d["status"] & 0x2F == 0 for d in dtcs.values()), f"a DTC set on a clean run: {said}"
    assert all(d["status"] & 0x50 == 0 for d in dtcs.values()), f"a monitor that never ran: {said}"
    assert all(d["snapshot"] is None for d in dtcs.values()), said


def test_busload_measures_the_recorded_log(ecu_run):
    p = hil("busload", "--log", str(ecu_run / "bus.log"), timeout=120, ok=True)
    assert "500" in p.stdout and "WHEEL_SPEEDS" in p.stdout, p.stdout


@pytest.mark.realtime
def test_realtime_run_ends_on_time_and_reports_timing(tmp_path):
    """The run's window from what the rig reports (bus.log, the recorder's stamps: the plant's
    first ROLLING to its end of run); what the rig controls judged exactly, the figures the host
    moves printed, the pace and the latency held to bounds a loaded 2-core machine meets, the
    deadline misses only printed (``hil bench --rig`` measures them properly)."""
    out = tmp_path / "rt"
    hil_run(out, "--mode", "realtime", "--duration", "3", "--controller", "lqr")
    m = json.loads((out / "metrics.json").read_text())
    t = json.loads((out / "timing.json").read_text())
    plant = json.loads((out / "nodes" / "plant.json").read_text())
    ev = run_events_of(out / "bus.log")
    with can.LogReader(str(out / "bus.log")) as reader:
        sensors = [f.timestamp for f in reader if f.arbitration_id == ev.codec.frame_id("WHEEL_SPEEDS")]
    lat, jit = t["sensor_to_command_latency"], t["per_message"]["WHEEL_SPEEDS"]
    steps = plant["periods"] * 10  # 1 kHz physics, 100 Hz periods
    wake = plant["step_timing"].get("wake_late_us", {})
    print(f"\nrun {ev.window()['run_s']:.3f} s wall for {m['sim_time_s']:.2f} s; {len(sensors)} WHEEL_SPEEDS; deadline misses "
          f"{plant['deadline_misses']} of {steps} steps, woken late p99/max {wake.get('p99', 0) / 1e3:.2f}/{wake.get('max', 0) / 1e3:.2f} ms; "
          f"latency p50/p99/max {lat['p50_ms']:.2f}/{lat['p99_ms']:.2f}/{lat['max_ms']:.2f} ms, "
          f"{lat['unanswered']} unanswered; WHEEL_SPEEDS rate {jit['rate_vs_dbc']:.4f} of the DBC's, jitter {jit.get('period_jitter')}; "
          f"command time-outs {plant['command_timeouts']}")  # fmt: skip
    # what the rig controls: the simulated end, a sensor frame every period and all of them in the run
    assert m["end_reason"] == "max_time" and abs(m["sim_time_s"] - 3.0) < 0.02, m["sim_time_s"]
    assert ev.end_phase == Phase.TIME_UP, ev.window()
    # (period 0's sensor frames go out just before its PLANT_STATUS, the first ROLLING)
    assert len(sensors) == plant["periods"] and ev.rolling_s - 0.01 <= sensors[0] and sensors[-1] <= ev.end_s, \
        (len(sensors), plant["periods"], sensors[0] - ev.rolling_s, ev.window())  # fmt: skip
    assert t["mode"] == "realtime" and plant["deadline_misses"] is not None
    # wall clock: the plant's deadlines are absolute (start + i dt), so lateness never adds up; only
    # a stall in the last periods moves the end. 10 %, hil check's tolerance, holds with a core busy
    assert abs(ev.window()["run_s"] - 3.0) < 0.3, f"3 s simulated took {ev.window()['run_s']:.3f} s from ROLLING to the end"
    assert 0.9 < t["per_message"]["WHEEL_SPEEDS"]["rate_vs_dbc"] < 1.1  # the same 10 %, over the run's sensor frames
    # the controller answers the sets of the run: a period whose answer the bus log does not pair
    # (more than 4 commands later) is a controller far behind; 10 % allows for a slow first period
    # on a loaded machine, and the median must be inside one cycle (the plant applies a command
    # in the period after its sensors: a median past it is a loop a period behind)
    assert lat["n"] >= 0.9 * plant["periods"] and lat["p50_ms"] < 10.0, lat
    # deadline misses and wake-up lateness are printed, not judged: on this VM they are the
    # hypervisor's (1-50 % of the steps missed, a step woken up to 40 ms late, in repetitions
    # beside another engineer's work, docs/testing.md, "Real-time tests"), so no bound a loaded 2-core
    # machine meets says anything of the rig. What the rig's deadlines do control is judged
    # above: they are absolute, so the run keeps pace however many steps end late (a plant too
    # slow for 1 kHz would fall behind, and fail the 10 %)


def test_bad_input_fails_before_any_process_starts(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[surface]\nmu_left = 2.5\nmu_right = 0.3\n")
    p = hil("run", "--scenario", str(bad), "--out", str(tmp_path / "o"), timeout=60)
    assert p.returncode == 2 and "surface.mu_left" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    p = hil("run", "--bus", "virtual:x", "--out", str(tmp_path / "o"), timeout=60)
    assert p.returncode == 2 and "virtual" in p.stderr, p.stderr
    assert not (tmp_path / "o").exists()


def test_recorded_frames_carry_valid_e2e_protection(ecu_run):
    from hil.bus.codec import RigCodec

    codec = RigCodec()
    with can.LogReader(str(ecu_run / "bus.log")) as reader:
        decoded = [codec.decode(m) for m in reader]
    bad = [d for d in decoded if d.reason is not None]
    assert decoded and not bad, f"{len(bad)} of {len(decoded)} frames fail their checks: {bad[:3]}"


def test_a_controller_that_starts_20_s_late_still_gets_the_whole_run(tmp_path):
    """The start barrier: nothing times out while a node is still starting (a slow CI runner,
    or the micro-VM where a node takes tens of seconds to import). 20 s is four times the
    longest run-time time-out (the lockstep peer's 5 s; the launcher's silence, 3 s), so only
    the start-up limit (300 s) could end it. The trajectory is the one SIL gives, so the late
    start changed nothing. (20 s of the test's wall time is that wait.)"""
    short = short_scenario(tmp_path, 1.0)
    out = tmp_path / "late"
    hil_run(out, "--scenario", str(short), "--controller", "lqr", "--brakes", "internal", "--start-delay", "controller=20")
    plant = json.loads((out / "nodes" / "plant.json").read_text())
    # the plant's own start-up comes off the 20 s before its barrier opens: 1.2 s once on a
    # fresh clone of a slow hour (18.8 s waited), so held to three lockstep peer time-outs
    assert plant["startup_s"] >= 15.0, f"the plant waited only {plant['startup_s']} s at the barrier for a controller 20 s late"
    bus = json.loads((out / "metrics.json").read_text())
    sil = run_sil(load_scenario(str(short)), "lqr").metrics
    diff = metrics_differ(sil, bus)
    assert not diff and bus["end_reason"] == "max_time", diff
