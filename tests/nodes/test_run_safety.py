"""``hil run`` never hangs and never lies: a disk that fills, two runs into one folder, a node
that is alive but silent. Each is a real ``hil run`` (nodes as processes on udp_multicast in a
private namespace) and a real failure: a 2 MiB tmpfs in a private mount namespace, a second
``hil run``, SIGSTOP to the controller.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from hil.bus.codec import load_codec
from hil.config.scenario import load_scenario
from hil.nodes.plant_node import PlantNode
from tests.conftest import HIL, hil, hil_start, pid_of, processes_naming
from tests.rig_events import watch_bus_log

pytestmark = [pytest.mark.bus, pytest.mark.slow]

RUN = [*HIL, "run", "--bus", "udp_multicast"]


def _shown(p) -> str:
    out, err = (p.stdout, p.stderr) if isinstance(p, subprocess.CompletedProcess) else p
    return f"--- stdout\n{out[-3000:]}\n--- stderr\n{err[-3000:]}"


def _leftovers(marker: str) -> list[str]:
    """Processes still running whose command line names ``marker`` (the run's folder)."""
    return [f"{pid}: {line}" for pid, line in processes_naming(marker).items()]


def _wait_for(predicate, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = predicate()
        if got:
            return got
        time.sleep(0.05)
    pytest.fail(f"{what}: not within {timeout_s:.0f} s")


# ---- a disk that fills ----------------------------------------------------------------------


def _mount_namespace() -> list[str]:
    """``unshare -m`` as root, ``unshare -rm`` as an ordinary user (a user namespace of its own,
    in which a tmpfs may be mounted): a private mount namespace for a small disk either way."""
    if shutil.which("unshare"):
        for flags in (["-m"], ["-r", "-m"]):
            if subprocess.run(["unshare", *flags, "true"], capture_output=True).returncode == 0:
                return ["unshare", *flags]
    pytest.skip("no private mount namespace here (unshare -m and -rm refused, or no unshare)")


def test_a_full_disk_ends_the_run_with_io_error_and_every_process_gone(tmp_path):
    unshare = _mount_namespace()
    mnt = tmp_path / "small"
    mnt.mkdir()
    out = mnt / "run"
    # a private mount namespace: the 2 MiB tmpfs exists for this shell and its children only,
    # and goes with them
    script = f'mount -t tmpfs -o size=2m tmpfs "{mnt}" || exit 99; exec "$@"'
    t0 = time.monotonic()
    p = subprocess.run([*unshare, "sh", "-c", script, "sh", *RUN, "--controller", "mpc", "--out", str(out)],
                       capture_output=True, text=True, timeout=400)  # fmt: skip
    wall = time.monotonic() - t0
    if p.returncode == 99:
        pytest.skip(f"cannot mount a tmpfs here: {p.stderr.strip()}")
    said = p.stdout + p.stderr
    # bound: start-up (~5 s), the run until the disk fills (40-55 s in all here) and the nodes'
    # grace periods (3-15 s each): far below this unless something waits for ever
    assert p.returncode == 1 and wall < 240, f"exit {p.returncode} after {wall:.0f} s\n{_shown(p)}"
    assert "[status io_error]" in p.stdout, _shown(p)
    assert "No space left on device (ENOSPC)" in said and f"cannot write {out}/" in said, _shown(p)
    assert "Traceback" not in said, _shown(p)
    assert "did not exit" not in said, f"a node hung writing its files until hil run stopped it\n{_shown(p)}"
    assert not _leftovers(str(out)), f"processes left behind: {_leftovers(str(out))}"
    # the tmpfs went with its namespace; what hil run said is all there is, and it named the files


def test_metrics_json_says_io_error_where_the_disk_fills_during_the_run(tmp_path):
    """hil run keeps room for its own last files: the nodes fill the disk, metrics.json still
    says what happened."""
    unshare = _mount_namespace()
    mnt = tmp_path / "small"
    mnt.mkdir()
    out = mnt / "run"
    keep = tmp_path / "kept"
    # copy what the tmpfs held out of the namespace before it goes
    script = (f'mount -t tmpfs -o size=3m tmpfs "{mnt}" || exit 99; "$@"; rc=$?; '
              f'cp "{out}/metrics.json" "{keep}.metrics.json" 2>/dev/null; exit $rc')  # fmt: skip
    p = subprocess.run([*unshare, "sh", "-c", script, "sh", *RUN, "--controller", "lqr", "--out", str(out)],
                       capture_output=True, text=True, timeout=400)  # fmt: skip
    if p.returncode == 99:
        pytest.skip(f"cannot mount a tmpfs here: {p.stderr.strip()}")
    assert p.returncode == 1, _shown(p)
    kept = Path(f"{keep}.metrics.json")
    assert kept.exists(), f"no metrics.json although hil run kept room for it\n{_shown(p)}"
    m = json.loads(kept.read_text())
    assert m["status"] == "io_error" and "No space left on device" in m["status_reason"], m
    assert not _leftovers(str(out)), _leftovers(str(out))


# ---- two runs, one folder -------------------------------------------------------------------


def test_a_second_run_into_a_folder_in_use_is_refused_and_the_first_loses_nothing(tmp_path):
    out = tmp_path / "shared"
    first = hil_start("run", "--bus", "udp_multicast", "--controller", "lqr", "--duration", "8", "--out", str(out))
    try:
        _wait_for(lambda: (out / ".hil-run.json").exists(), 120, "the first run's folder")
        marker = json.loads((out / ".hil-run.json").read_text())
        t0 = time.monotonic()
        second = hil("run", "--bus", "udp_multicast", "--controller", "mpc", "--duration", "8", "--out", str(out), timeout=120)
        refused_in = time.monotonic() - t0
        first_out = first.communicate(timeout=300)
    finally:
        if first.poll() is None:
            first.kill()
    lines = second.stderr.strip().splitlines()
    assert second.returncode == 2 and len(lines) == 1, f"second run: exit {second.returncode}\n{_shown(second)}"
    assert f"held by run {marker['run_id']}, pid " in lines[0] and str(out) in lines[0], lines[0]
    assert refused_in < 30, f"refused only after {refused_in:.1f} s"  # at once: before any node starts
    assert first.returncode == 0, f"the first run: exit {first.returncode}\n{_shown(first_out)}"
    m = json.loads((out / "metrics.json").read_text())
    assert m["run_id"] == marker["run_id"] and m["controller"] == "lqr" and m["status"] == "completed", m
    timing = json.loads((out / "timing.json").read_text())
    assert timing["run_id"] == marker["run_id"], timing["run_id"]
    assert not (out / "recordings" / "launcher.rrd").exists() or (out / "recording.rrd").exists()
    # the folder is free again once the run is over: a third run may use it
    hil("run", "--bus", "udp_multicast", "--controller", "none", "--duration", "1", "--out", str(out), timeout=300, ok=True)


# ---- a node alive but silent ----------------------------------------------------------------


@pytest.mark.parametrize("mode", [pytest.param("realtime", marks=pytest.mark.realtime), "lockstep"])
def test_a_stopped_controller_is_named_as_silent_not_as_dead(tmp_path, mode):
    out = tmp_path / mode
    run = hil_start("run", "--bus", "udp_multicast", "--mode", mode, "--controller", "lqr", "--duration", "10", "--out", str(out))
    try:
        # inside the run, by the plant's own report (SimTime 1 s on the bus), not a wall-clock
        # wait: a loaded host ran a lockstep run at 0.25 s simulated a second of the wall
        watch_bus_log(out, run, lambda ev: ev.rolling and ev.sim_time_s >= 1.0, timeout_s=300,
                      what="PLANT_STATUS ROLLING at SimTime 1 s")  # fmt: skip
        pid = pid_of(out, "controller", timeout_s=5)
        os.kill(pid, signal.SIGSTOP)
        stopped_at = time.monotonic()
        said = run.communicate(timeout=120)
        ended_in = time.monotonic() - stopped_at
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 1, f"exit {run.returncode}\n{_shown(said)}"
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "node_lost", m["status_reason"]
    reason = m["status_reason"]
    assert "node controller went silent" in reason and "process state T (stopped" in reason, reason
    assert "killed by SIGKILL" not in reason and "ended before the run did" not in reason, reason
    silent = m["silent_nodes"]
    assert [s["node"] for s in silent] == ["controller"] and silent[0]["frames_sent"] > 0, silent
    # it sent until the stop, 1 s or more into the run; the figure is its last heartbeat's (one
    # each 200 ms of the wall clock), which in real time lags the stop by 0.2 s at most, while a
    # lockstep run can cover a second or more in that time (a fresh clone's run stopped it with
    # the last heartbeat still at 0.0 s)
    lowest = 0.5 if mode == "realtime" else 0.0
    assert lowest <= silent[0]["last_sent_sim_s"] < 10.0, silent
    assert not _leftovers(str(out)), _leftovers(str(out))
    plant = json.loads((out / "nodes" / "plant.json").read_text())
    if mode == "realtime":
        # the plant went to its safe state: both command paths timed out (at least once: a
        # loaded host may have delayed a frame past 50 ms before the stop too)
        assert plant["command_timeouts"]["rudder"] >= 1 and plant["command_timeouts"]["brakes"] >= 1, plant["command_timeouts"]
        assert m["end_reason"] == "max_time", m["end_reason"]
    else:
        # lockstep cannot go on: hil run stops it once the silence is seen (3 s), not after
        # the plant's own 5 s peer time-out
        assert m["end_reason"] == "aborted", m["end_reason"]
        assert ended_in < 60, f"the run went on {ended_in:.0f} s after the stop"


def test_the_plant_names_the_silent_sender_not_only_the_messages():
    codec = load_codec()
    with can.Bus(interface="virtual", channel="silent-senders") as bus:
        node = PlantNode(load_scenario("paper-0.9-0.3"), bus, codec, brakes="ecu", out_dir=Path("/nonexistent"))
        said = node._silent_senders({"RUDDER_CMD", "BRAKE_TORQUE_CMD", "BRAKE_STATUS"})
    assert said == "nothing from BECU (BRAKE_STATUS), nor from CTRL (BRAKE_TORQUE_CMD, RUDDER_CMD)", said


# ---- a recording whose writer died ----------------------------------------------------------

# 96 MB to a 32 MiB tmpfs, flushed with a time-out far shorter than the write: the flush times
# out while rerun's writer still writes, then the writer dies on ENOSPC. rerun's __del__ on such
# a stream waits for ever (4 runs in 4 hung here before hil.recording.stream kept them).
_DEAD_WRITER = r"""
import gc, sys, time
import numpy as np
from hil.cli import end_process
from hil.errors import RunIOError
from hil.recording import stream
rec = None
t = np.arange(6_000_000) * 1e-3
try:
    rec = stream.Recording(sys.argv[1], stream.new_recording_id())
    rec.scalars("fill", t, t)
    rec.flush(timeout_s=1e-4)
    print("flushed")  # the writer kept up: nothing was tested
except RunIOError as exc:
    print("failed:", exc, flush=True)
rec = None
gc.collect()
print(f"collected; writer_failed={stream.writer_failed()}", flush=True)
end_process(0)
"""


@pytest.mark.parametrize("full_at_open", [False, True])
def test_a_recording_whose_writer_died_can_be_dropped_and_its_process_ends(tmp_path, full_at_open):
    """The hang seen 1 run in several as hil run stuck in _gather on a full disk, made certain."""
    unshare = _mount_namespace()
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    fill = f'cat /dev/zero > "{mnt}/fill" 2>/dev/null; ' if full_at_open else ""
    script = f'mount -t tmpfs -o size=32m tmpfs "{mnt}" || exit 99; {fill}exec "$@"'
    child = [sys.executable, "-c", _DEAD_WRITER, str(mnt / "x.rrd")]
    try:
        p = subprocess.run([*unshare, "sh", "-c", script, "sh", *child], capture_output=True, text=True, timeout=90)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"the process hung once its recording failed\n{exc.stdout}\n{exc.stderr}")
    if p.returncode == 99:
        pytest.skip(f"cannot mount a tmpfs here: {p.stderr.strip()}")
    assert p.returncode == 0, _shown(p)
    if full_at_open:  # the disk was full before the recording opened: the error names the file and why
        assert "No space left on device" in p.stdout, _shown(p)
    assert f"failed: cannot write {mnt}/x.rrd" in p.stdout and "collected; writer_failed=True" in p.stdout, _shown(p)
