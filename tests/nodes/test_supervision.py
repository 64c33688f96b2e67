"""hil run owns its nodes: signals to it stop them in order, a node that dies is named, nothing
outlives it, and the run folder holds this run's files only, complete whatever happened."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import can
import pytest

from hil.bus.signals import Phase
from tests.conftest import hil, hil_start, pid_of, processes_naming, short_scenario
from tests.rig_events import RunEvents, run_events_of, watch_bus_log

pytestmark = [pytest.mark.bus, pytest.mark.slow]

def _start(out: Path, *args: str) -> subprocess.Popen:
    return hil_start("run", "--bus", "udp_multicast", "--out", str(out), *args)


def _wait_running(out: Path, p: subprocess.Popen, simulated_s: float = 1.0, timeout_s: float = 300.0) -> RunEvents:
    """Until the plant reports ``simulated_s`` into the run: PLANT_STATUS Phase ROLLING with that
    SimTime, as the recorder wrote it to bus.log (at most 0.5 s behind). The start-up limit's
    order of time-out: a node takes about 1 s to start here, far more on a loaded runner."""
    return watch_bus_log(out, p, lambda ev: ev.rolling and ev.sim_time_s >= simulated_s, timeout_s=timeout_s,
                         what=f"PLANT_STATUS ROLLING at SimTime {simulated_s:g} s")  # fmt: skip


def _signalled_inside_the_run(out: Path, sent_s: float, what: str) -> RunEvents:
    """The run's window from its bus.log; asserts ``sent_s`` (a wall stamp) lay inside it and
    that the plant ended the run as ABORTED after it."""
    ev = run_events_of(out / "bus.log")
    where = ev.window()
    assert ev.rolling and ev.rolling_s < sent_s, f"{what} came before the run had started: {where}, sent at {sent_s:.3f}"
    assert ev.ended and ev.end_s > sent_s and ev.end_phase == Phase.ABORTED, f"{what} at {sent_s:.3f}: the run's end {where}"
    return ev


def _complete(out: Path, status: str) -> dict:
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == status, (metrics["status"], metrics.get("status_reason"))
    for name in ("timing.json", "bus.log", "recording.rrd", "plot.png", "timeseries.csv"):
        assert (out / name).exists(), f"{name} missing after a {status} run"
    run_id = json.loads((out / ".hil-run.json").read_text())["run_id"]
    assert metrics["run_id"] == run_id == json.loads((out / "timing.json").read_text())["run_id"]
    return metrics


@pytest.mark.realtime
@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130), (signal.SIGHUP, 129)])
def test_a_signal_to_hil_run_stops_every_node_in_order_and_leaves_none(tmp_path, sig, code):
    out = tmp_path / "run"
    p = _start(out, "--scenario", "paper-0.9-0.3", "--controller", "lqr", "--mode", "realtime", "--duration", "30")
    _wait_running(out, p)
    assert len(processes_naming(out)) >= 5, processes_naming(out)  # hil run (twice: netns) and four nodes
    t0, sent = time.monotonic(), time.time()
    p.send_signal(sig)
    _, stderr = p.communicate(timeout=120)
    took = time.monotonic() - t0
    assert p.returncode == code, (p.returncode, stderr[-800:])
    left = processes_naming(out)
    assert not left, f"processes outlived hil run: {left}"
    metrics = _complete(out, "interrupted")
    assert signal.Signals(sig).name in metrics["status_reason"]
    ev = _signalled_inside_the_run(out, sent, signal.Signals(sig).name)
    print(f"\n{signal.Signals(sig).name} at SimTime {metrics['sim_time_s']:.2f} s; the plant's end {ev.end_s - sent:.2f} s after it; "
          f"hil run gone {took:.1f} s after it")  # fmt: skip
    assert metrics["sim_time_s"] < 30.0, metrics["sim_time_s"]
    # wall clock, the host's: the nodes' grace periods (3 + 15 + 3 + 5 s, then SIGKILL) bound the
    # stopping; the rest is writing the folder (timing, plot, merged recording: a few seconds,
    # ten or so on a loaded 2-core machine)
    assert took < 60.0, f"hil run took {took:.1f} s to stop after {signal.Signals(sig).name}"
    ctrl = json.loads((out / "nodes" / "ctrl.json").read_text())
    assert not ctrl["ended_by_plant"], "the controller was stopped by hil run, before the plant's end"


@pytest.mark.realtime
def test_sigkill_to_hil_run_takes_its_nodes_with_it(tmp_path):
    out = tmp_path / "run"
    p = _start(out, "--scenario", "paper-0.9-0.3", "--controller", "lqr", "--mode", "realtime", "--duration", "30")
    _wait_running(out, p)
    inner = [pid for pid, line in processes_naming(out).items() if "hil.cli run" in line]
    for pid in inner:  # the outer hil run and the one in the private namespace
        os.kill(pid, signal.SIGKILL)
    deadline = time.monotonic() + 30
    while processes_naming(out) and time.monotonic() < deadline:
        time.sleep(0.2)
    p.communicate(timeout=30)
    assert not processes_naming(out), f"nodes outlived a SIGKILLed hil run: {processes_naming(out)}"


@pytest.mark.realtime
def test_a_dead_controller_is_named_and_the_plant_aborts_in_lockstep(tmp_path):
    out = tmp_path / "run"
    p = _start(out, "--scenario", "paper-0.9-0.3", "--controller", "lqr")
    _wait_running(out, p, simulated_s=2.0)
    pid = pid_of(out, "controller")
    t0, killed = time.monotonic(), time.time()
    os.kill(pid, signal.SIGKILL)
    _, stderr = p.communicate(timeout=120)
    took = time.monotonic() - t0
    assert p.returncode == 1, stderr[-800:]
    assert "node controller ended before the run did (killed by SIGKILL)" in stderr, stderr[-800:]
    metrics = _complete(out, "node_lost")
    plant = json.loads((out / "nodes" / "plant.json").read_text())
    # hil run sees the exit and has the plant end the run at once, before its peer time-out (5 s):
    # the plant says so itself ("stopped", not "no RUDDER_CMD within 5 s")
    assert plant["end_reason"] == "aborted" and plant["abort_cause"] == "stopped", plant["abort_cause"]
    ev = _signalled_inside_the_run(out, killed, "the SIGKILL")
    print(f"\nthe plant's end (ABORTED) {ev.end_s - killed:.2f} s after the SIGKILL, hil run gone {took:.1f} s after it")
    # wall clock, the host's: hil run's loop notices the exit within its 50 ms turn and stops the
    # plant (whose loop turns every 0.2 s); under the plant's own 5 s time-out even with a busy core
    assert ev.end_s - killed < 5.0, f"the plant ended the run {ev.end_s - killed:.2f} s after the controller died"
    # and hil run exits once the folder is written (seconds, ten or so on a loaded machine)
    assert took < 60.0, f"hil run took {took:.1f} s to exit after the controller died"
    assert "controller" in metrics["status_reason"] and not processes_naming(out)


@pytest.mark.realtime
def test_a_dead_brake_ecu_leaves_the_rudder_to_the_controller_in_real_time(tmp_path):
    out = tmp_path / "run"
    p = _start(out, "--scenario", str(short_scenario(tmp_path, 8.0)), "--controller", "lqr", "--mode", "realtime")
    _wait_running(out, p, simulated_s=2.0)
    os.kill(pid_of(out, "brake-ecu"), signal.SIGKILL)
    _, stderr = p.communicate(timeout=120)
    assert p.returncode == 1 and "node brake-ecu ended before the run did (killed by SIGKILL)" in stderr, stderr[-800:]
    metrics = _complete(out, "node_lost")
    assert metrics["end_reason"] == "max_time", "the plant finished the run on its safe default"
    # where the ECU died, from the bus: periods the plant ran after the ECU's last BRAKE_STATUS
    ev = run_events_of(out / "bus.log")
    with can.LogReader(str(out / "bus.log")) as reader:
        after = sum(1 for m in reader if m.arbitration_id == ev.codec.frame_id("WHEEL_SPEEDS") and m.timestamp > ev.last_seen["BRAKE_STATUS"])
    plant = json.loads((out / "nodes" / "plant.json").read_text())
    ctrl = json.loads((out / "nodes" / "ctrl.json").read_text())
    print(f"\n{after} periods after the ECU's last frame; command time-outs {plant['command_timeouts']}; "
          f"the controller saw BRAKE_STATUS lost for {ctrl['brake_status_lost_periods']} periods")  # fmt: skip
    assert 200 <= after < metrics["sim_time_s"] * 100, f"the ECU died {after} periods before the end: not well inside the run"
    assert plant["command_timeouts"]["brakes"] >= 1, plant["command_timeouts"]
    flags = [float(line.rsplit(",", 1)[1]) for line in (out / "timeseries.csv").read_text().splitlines()[-50:]]
    # the rudder path's 50 ms is the rig's real-time promise (the controller and the plant run
    # SCHED_FIFO): no rudder time-out in any of the repetitions, loaded or not
    assert all(f == 2.0 for f in flags), f"at the end only the brake path is on its safe default: {set(flags)}, {plant['command_timeouts']}"
    # the supervision declares it lost 5 cycles after the last frame (REALTIME_PEER_CYCLES)
    assert ctrl["brake_status_lost_periods"] >= after - 10, "the controller notices BRAKE_STATUS is gone"


def test_a_second_run_into_the_same_folder_reports_only_its_own_nodes(tmp_path):
    out = tmp_path / "reused"
    short = str(short_scenario(tmp_path, 1.0))
    for brakes in ("ecu", "internal"):
        p = _start(out, "--scenario", short, "--controller", "lqr", "--brakes", brakes)
        _, stderr = p.communicate(timeout=300)
        assert p.returncode == 0, stderr[-800:]
    timing = json.loads((out / "timing.json").read_text())
    assert timing["nodes"] == ["ctrl", "plant"], f"the second run had no brake ECU: {timing['nodes']}"
    assert not (out / "nodes" / "becu.json").exists(), "the first run's files are gone"
    assert not (out / "recordings" / "brake-ecu.rrd").exists()


def test_a_folder_hil_did_not_write_is_refused_unless_forced(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my notes")
    cmd = ["sil", "--scenario", str(short_scenario(tmp_path, 0.5)), "--out", str(out)]
    p = hil(*cmd, timeout=120)
    assert p.returncode == 2 and "--force" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    p = hil(*cmd, "--force", timeout=120)
    assert p.returncode == 0, p.stderr
    assert (out / "notes.txt").read_text() == "my notes" and (out / "metrics.json").exists()


@pytest.mark.parametrize("extra, key", [
    (["--duration", "-1"], "--duration"), (["--duration", "0"], "--duration"), (["--duration", "nan"], "--duration"),
    (["--startup-timeout", "0"], "--startup-timeout"), (["--silent-after", "-3"], "--silent-after"), (["--silent-after", "inf"], "--silent-after"),
])  # fmt: skip
def test_absurd_run_options_are_refused_before_anything_runs(tmp_path, extra, key):
    out = tmp_path / "o"
    p = hil("run", "--out", str(out), *extra, timeout=60)
    assert p.returncode == 2 and key in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not out.exists()


def test_an_unwritable_out_is_one_line_and_loses_nothing(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for out in (blocker / "run", Path("/proc/hil-run")):
        p = hil("sil", "--scenario", "paper-0.9-0.3", "--out", str(out), timeout=60)
        assert p.returncode == 2 and "--out" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    for cmd in (["compare", "--dask", "local:0"], ["sweep-m", "--dask", "local:0"]):
        p = hil(*cmd, "--out", str(tmp_path / "w"), timeout=60)
        assert p.returncode == 2 and "--dask" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
        assert not (tmp_path / "w").exists()
