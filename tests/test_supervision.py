"""hil run owns its nodes: signals to it stop them in order, a node that dies is named, nothing
outlives it, and the run folder holds this run's files only, complete whatever happened."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.bus, pytest.mark.slow]

SHORT = 'name = "short"\n[surface]\nmu_left = 0.9\nmu_right = 0.3\n[sim]\nmax_time_s = {t}\n'


def _short(tmp_path: Path, seconds: float) -> str:
    path = tmp_path / f"short{seconds:g}.toml"
    path.write_text(SHORT.format(t=seconds))
    return str(path)


def _start(out: Path, *args: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "hil.cli", "run", "--bus", "udp_multicast", "--out", str(out), *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _processes_of(out: Path) -> dict[int, str]:
    """Every process whose command line names this run's folder: the launcher and its nodes."""
    found = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and int(d.name) != os.getpid():
            try:
                argv = (d / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            line = b" ".join(argv)
            if b"hil.cli" in line and str(out).encode() in line:
                found[int(d.name)] = line.decode(errors="replace")
    return found


def _pid(out: Path, role: str, timeout_s: float = 120.0) -> int:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for pid, line in _processes_of(out).items():
            if f"hil.cli {role} " in line:
                return pid
        time.sleep(0.1)
    raise AssertionError(f"no {role} of {out} within {timeout_s} s")


def _wait_running(out: Path, p: subprocess.Popen, simulated_s: float = 1.0, timeout_s: float = 120.0) -> None:
    """Until the plant has logged about ``simulated_s`` into its recording (the run is going)."""
    deadline = time.monotonic() + timeout_s
    part = out / "recordings" / "plant.rrd"
    while not part.exists() or part.stat().st_size < 60_000 * simulated_s:
        assert p.poll() is None and time.monotonic() < deadline, f"the run never got going: {p.poll()}"
        time.sleep(0.1)


def _complete(out: Path, status: str) -> dict:
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == status, (metrics["status"], metrics.get("status_reason"))
    for name in ("timing.json", "bus.log", "recording.rrd", "plot.png", "timeseries.csv"):
        assert (out / name).exists(), f"{name} missing after a {status} run"
    run_id = json.loads((out / ".hil-run.json").read_text())["run_id"]
    assert metrics["run_id"] == run_id == json.loads((out / "timing.json").read_text())["run_id"]
    return metrics


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130), (signal.SIGHUP, 129)])
def test_a_signal_to_hil_run_stops_every_node_in_order_and_leaves_none(tmp_path, sig, code):
    out = tmp_path / "run"
    p = _start(out, "--scenario", "paper-0.9-0.3", "--controller", "lqr", "--mode", "realtime", "--duration", "30")
    _wait_running(out, p)
    assert len(_processes_of(out)) >= 5, _processes_of(out)  # hil run (twice: netns) and four nodes
    t0 = time.monotonic()
    p.send_signal(sig)
    _, stderr = p.communicate(timeout=120)
    took = time.monotonic() - t0
    assert p.returncode == code, (p.returncode, stderr[-800:])
    left = _processes_of(out)
    assert not left, f"processes outlived hil run: {left}"
    metrics = _complete(out, "interrupted")
    assert signal.Signals(sig).name in metrics["status_reason"]
    assert metrics["sim_time_s"] < 30.0 and took < 60.0, (metrics["sim_time_s"], took)
    ctrl = json.loads((out / "nodes" / "ctrl.json").read_text())
    assert not ctrl["ended_by_plant"], "the controller was stopped by hil run, before the plant's end"


def test_sigkill_to_hil_run_takes_its_nodes_with_it(tmp_path):
    out = tmp_path / "run"
    p = _start(out, "--scenario", "paper-0.9-0.3", "--controller", "lqr", "--mode", "realtime", "--duration", "30")
    _wait_running(out, p)
    inner = [pid for pid, line in _processes_of(out).items() if "hil.cli run" in line]
    for pid in inner:  # the outer hil run and the one in the private namespace
        os.kill(pid, signal.SIGKILL)
    deadline = time.monotonic() + 30
    while _processes_of(out) and time.monotonic() < deadline:
        time.sleep(0.2)
    p.communicate(timeout=30)
    assert not _processes_of(out), f"nodes outlived a SIGKILLed hil run: {_processes_of(out)}"


def test_a_dead_controller_is_named_and_the_plant_aborts_in_lockstep(tmp_path):
    out = tmp_path / "run"
    p = _start(out, "--scenario", "paper-0.9-0.3", "--controller", "lqr")
    _wait_running(out, p, simulated_s=2.0)
    os.kill(_pid(out, "controller"), signal.SIGKILL)
    t0 = time.monotonic()
    _, stderr = p.communicate(timeout=120)
    assert p.returncode == 1, stderr[-800:]
    assert "node controller ended before the run did (killed by SIGKILL)" in stderr, stderr[-800:]
    metrics = _complete(out, "node_lost")
    plant = json.loads((out / "nodes" / "plant.json").read_text())
    # hil run sees the exit and has the plant end the run at once, before its peer time-out (5 s)
    assert plant["end_reason"] == "aborted" and plant["abort_cause"] == "stopped", plant["abort_cause"]
    assert time.monotonic() - t0 < 15, "a dead peer is seen in seconds, not tens of seconds"
    assert "controller" in metrics["status_reason"] and not _processes_of(out)


def test_a_dead_brake_ecu_leaves_the_rudder_to_the_controller_in_real_time(tmp_path):
    out = tmp_path / "run"
    p = _start(out, "--scenario", _short(tmp_path, 8.0), "--controller", "lqr", "--mode", "realtime")
    _wait_running(out, p, simulated_s=2.0)
    os.kill(_pid(out, "brake-ecu"), signal.SIGKILL)
    _, stderr = p.communicate(timeout=120)
    assert p.returncode == 1 and "node brake-ecu ended before the run did (killed by SIGKILL)" in stderr, stderr[-800:]
    metrics = _complete(out, "node_lost")
    assert metrics["end_reason"] == "max_time", "the plant finished the run on its safe default"
    plant = json.loads((out / "nodes" / "plant.json").read_text())
    assert plant["command_timeouts"]["brakes"] >= 1, plant["command_timeouts"]
    flags = [float(line.rsplit(",", 1)[1]) for line in (out / "timeseries.csv").read_text().splitlines()[-50:]]
    assert all(f == 2.0 for f in flags), f"at the end only the brake path is on its safe default: {set(flags)}"
    ctrl = json.loads((out / "nodes" / "ctrl.json").read_text())
    assert ctrl["brake_status_lost_periods"] > 100, "the controller notices BRAKE_STATUS is gone"


def test_a_second_run_into_the_same_folder_reports_only_its_own_nodes(tmp_path):
    out = tmp_path / "reused"
    short = _short(tmp_path, 1.0)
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
    cmd = [sys.executable, "-m", "hil.cli", "sil", "--scenario", _short(tmp_path, 0.5), "--out", str(out)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "--force" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    p = subprocess.run([*cmd, "--force"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert (out / "notes.txt").read_text() == "my notes" and (out / "metrics.json").exists()


@pytest.mark.parametrize("extra, key", [
    (["--duration", "-1"], "--duration"), (["--duration", "0"], "--duration"), (["--duration", "nan"], "--duration"),
    (["--startup-timeout", "0"], "--startup-timeout"),
])  # fmt: skip
def test_absurd_run_options_are_refused_before_anything_runs(tmp_path, extra, key):
    out = tmp_path / "o"
    p = subprocess.run([sys.executable, "-m", "hil.cli", "run", "--out", str(out), *extra], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and key in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not out.exists()


def test_an_unwritable_out_is_one_line_and_loses_nothing(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for out in (blocker / "run", Path("/proc/hil-run")):
        p = subprocess.run([sys.executable, "-m", "hil.cli", "sil", "--scenario", "paper-0.9-0.3", "--out", str(out)],
                           capture_output=True, text=True, timeout=60)  # fmt: skip
        assert p.returncode == 2 and "--out" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    for cmd in (["compare", "--dask", "local:0"], ["sweep-m", "--dask", "local:0"]):
        p = subprocess.run([sys.executable, "-m", "hil.cli", *cmd, "--out", str(tmp_path / "w")], capture_output=True, text=True, timeout=60)
        assert p.returncode == 2 and "--dask" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
        assert not (tmp_path / "w").exists()
