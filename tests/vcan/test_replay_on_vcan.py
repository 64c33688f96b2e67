"""Logs `hil record` wrote, replayed onto vcan0 by players that are not the rig's, and recorded
again by candump: the same frames in the same order."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.vcan.peers import CHANNEL, Candump, key, read_log

pytestmark = pytest.mark.vcan
PLAYER = "import sys; sys.modules['asammdf'] = None; sys.argv[0] = 'can.player'; from can.player import main; main()"


def _replay_and_compare(original, player_cmd, capture_path, *, error_frames: bool = True):
    """``error_frames=False``: the log's error frames are not expected back. python-can's player
    does not put them on the bus (seen in the VM: the run's one injected error frame missing from
    candump's capture of its replay, every data frame there); canplayer does."""
    sent = [key(m) for m in read_log(original) if error_frames or not m.is_error_frame]
    assert len(sent) > 500, f"{original.name}: only {len(sent)} frames to replay"
    with Candump(capture_path) as capture:
        p = subprocess.run(player_cmd, capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, f"{player_cmd[:4]}: exit {p.returncode}: {p.stderr[-1500:]}"
    got = [key(m) for m in capture.frames()]
    first = next((i for i, (a, b) in enumerate(zip(got, sent, strict=False)) if a != b), None)
    assert got == sent, f"{original.name}: replayed {len(sent)} frames, candump saw {len(got)}; first difference at {first}"


def test_canplayer_replays_the_candump_log(lockstep_run, tmp_path):
    log = lockstep_run.out / "bus.log"
    channel = log.read_text().split(None, 2)[1]  # the interface name the recorder wrote
    # -t: as fast as the 1 ms default gap allows, not in the run's (slow, emulated) time
    _replay_and_compare(log, ["canplayer", "-t", "-I", str(log), f"{CHANNEL}={channel}"], tmp_path / "replayed.log")


@pytest.mark.parametrize("suffix", ["asc", "blf"])
def test_python_can_player_replays_asc_and_blf(lockstep_run, tmp_path, suffix):
    (log,) = [p for p in lockstep_run.recordings if p.suffix == f".{suffix}"]
    # python-can's own player, its main() as `python -m can.player` runs it, with asammdf hidden:
    # it reads .asc and .blf here, and `import can` would otherwise load asammdf and pandas for
    # its MF4 reader, half a minute of the emulated CPU for nothing (docs/testing.md)
    cmd = [sys.executable, "-c", PLAYER, "-i", "socketcan", "-c", CHANNEL, "--ignore-timestamps", str(log)]
    _replay_and_compare(log, cmd, tmp_path / f"replayed-{suffix}.log", error_frames=False)
