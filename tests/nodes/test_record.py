"""``hil record``: the end-of-run condition, files python-can reads back frame for frame, a
receive loop that survives bad frames, and clean stops on its own and on SIGTERM.

Run as a script, this file is also the program the namespace test runs (roles at the bottom).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import can
import pytest

from hil.bus.codec import RigCodec, load_codec
from hil.bus.dbc import shipped
from hil.bus.netns import run_in_private_netns
from hil.bus.transport import open_bus, parse_bus_spec
from hil.errors import BusError, ConfigError
from hil.nodes import recorder as rec

CODEC = RigCodec()
STATUS = {"SimTime": 12.5, "Phase": 0, "OnRunway": 1, "CommandTimeout": 0, "OverrunCount": 0}


def plant_status(phase: int, counter: int = 0, **kw) -> can.Message:
    """A PLANT_STATUS as the plant sends it: through the codec, CRC and all."""
    msg = CODEC.encode("PLANT_STATUS", {**STATUS, "Phase": phase}, counter)
    for k, v in kw.items():
        setattr(msg, k, v)
    return msg


def with_byte(msg: can.Message, index: int, xor: int) -> can.Message:
    data = bytearray(msg.data)
    data[index] ^= xor
    return can.Message(arbitration_id=msg.arbitration_id, data=bytes(data), is_extended_id=msg.is_extended_id)


def raw_phase(phase: int) -> can.Message:
    # what the old byte match took for the end: Phase in byte 3's low nibble, no valid CRC
    payload = (0x1234 | (phase & 0xF) << 24 | 0x5 << 28).to_bytes(8, "little")
    return can.Message(arbitration_id=0x140, data=payload, is_extended_id=False)


@pytest.mark.parametrize("msg, ended, rejected", [
    (plant_status(0), False, 0), (plant_status(1), False, 0), (plant_status(2), True, 0), (plant_status(3), True, 0),
    (plant_status(6), True, 0),
    (with_byte(plant_status(2), 7, 0x01), False, 1),  # Phase 2, CRC byte wrong
    (with_byte(plant_status(2), 0, 0x80), False, 1),  # Phase 2, a payload bit flipped: CRC no longer matches
    (raw_phase(2), False, 1), (raw_phase(15), False, 1),  # the old byte match's end frames
    (can.Message(arbitration_id=0x140, data=plant_status(2).data[:7], is_extended_id=False), False, 1),
    (can.Message(arbitration_id=0x140, data=b"", is_extended_id=False), False, 1),
    (can.Message(arbitration_id=0x141, data=plant_status(2).data, is_extended_id=False), False, 0),
    (can.Message(arbitration_id=0x140, data=plant_status(2).data, is_extended_id=True), False, 0),
    (can.Message(arbitration_id=0x140, is_remote_frame=True, dlc=8, is_extended_id=False), False, 0),
    (can.Message(arbitration_id=0x140, is_error_frame=True, data=plant_status(2).data), False, 0),
])  # fmt: skip
def test_run_ended_needs_a_sound_plant_status(msg, ended, rejected):
    until = rec.RunEnded(CODEC)
    assert (until(msg), until.rejected) == (ended, rejected)


def test_run_ended_follows_a_signal_map():
    codec = load_codec(None, shipped("examples/supplier_ecu.toml"))
    until = rec.RunEnded(codec)
    assert until(codec.encode("PLANT_STATUS", {**STATUS, "Phase": 2}, 0))
    assert not until(codec.encode("RUDDER_CMD", {"RudderAngleCmd": 0.0}, 0))


def test_until_options_parse_and_reject_junk():
    made = []
    codec_of = lambda: made.append(1) or CODEC  # noqa: E731
    assert isinstance(rec.end_condition(None, None, codec_of), rec.RunEnded) and made == [1]
    assert isinstance(rec.end_condition("run-end", None, codec_of), rec.RunEnded)
    assert rec.end_condition("never", None, codec_of) is None
    assert rec.end_condition(None, "none", codec_of) is None and rec.end_condition(None, " NONE ", codec_of) is None
    assert len(made) == 2, "no codec is loaded for --until never"
    for bad_id in ("140", "0x140", "zz", ""):
        with pytest.raises(ConfigError, match="^--until-id: "):
            rec.end_condition(None, bad_id, codec_of)
    with pytest.raises(ConfigError, match="^--until-id: "):
        rec.end_condition("run-end", "none", codec_of)


def assorted_frames(n: int = 300) -> list[can.Message]:
    frames = []
    for i in range(n):
        ext = i % 7 == 0
        frames.append(can.Message(
            arbitration_id=(0x1ABCDE00 + i) if ext else 0x100 + i % 0x600, is_extended_id=ext,
            is_remote_frame=i % 11 == 0, dlc=i % 9 if i % 11 == 0 else None,
            data=None if i % 11 == 0 else bytes((i + k) & 0xFF for k in range(i % 9)),
        ))  # fmt: skip
    return frames


def same_frames(got, sent, *, channel: str | None = None, remote_dlc: bool = True) -> None:
    assert len(got) == len(sent), f"read back {len(got)} frames, sent {len(sent)}"
    for i, (g, s) in enumerate(zip(got, sent, strict=False)):
        dlc = lambda m: m.dlc if remote_dlc or not m.is_remote_frame else None  # noqa: E731
        fields = lambda m, dlc=dlc: (m.arbitration_id, m.is_extended_id, m.is_remote_frame, dlc(m), bytes(m.data))  # noqa: E731
        assert fields(g) == fields(s), f"frame {i}: {g} != {s}"
        assert channel is None or g.channel == channel, f"frame {i}: channel {g.channel!r}"


def record_on_virtual(out: Path, frames: list[can.Message], after: list[can.Message] = (), **kw) -> rec.RecordResult:
    spec = parse_bus_spec(f"virtual:rec-{uuid.uuid4().hex[:8]}")
    with open_bus(spec) as tap, open_bus(spec) as sender:
        writer = rec.open_writer(out)
        for msg in [*frames, *after]:
            sender.send(msg)
        result = rec.record(tap, writer, channel=rec.log_channel(spec), **kw)
        writer.stop()
    return result


def test_candump_log_reads_back_frame_for_frame_and_stops_on_run_end(tmp_path):
    # a corrupt Phase-2 PLANT_STATUS (and the old byte pattern) must not end it; the sound one does
    sent = [*assorted_frames(), plant_status(1), with_byte(plant_status(2), 7, 0x01), raw_phase(2), plant_status(2)]
    out = tmp_path / "bus.log"
    # Frames after the end-of-run frame are already queued: they must not reach the file.
    result = record_on_virtual(out, sent, after=[plant_status(3), *assorted_frames(5)], until=rec.RunEnded(CODEC))
    assert (result.reason, result.frames, result.bad) == ("run ended", len(sent), 0)
    got = list(can.LogReader(out))
    # python-can 4.6 writes a remote frame as "ID#R" without its DLC (the rig sends none).
    same_frames(got, sent, channel="virtual0", remote_dlc=False)
    stamps = [m.timestamp for m in got]
    assert stamps == sorted(stamps) and stamps[0] > 1e9, "candump keeps absolute timestamps"
    first = out.read_text().splitlines()[0]
    assert first.startswith("(") and " virtual0 " in first, first


@pytest.mark.parametrize("suffix", [".asc", ".blf"])
def test_asc_and_blf_are_chosen_by_extension(tmp_path, suffix):
    sent = [*assorted_frames(50), plant_status(2)]
    result = record_on_virtual(tmp_path / f"bus{suffix}", sent, until=rec.RunEnded(CODEC))
    assert result.frames == len(sent)
    same_frames(list(can.LogReader(tmp_path / f"bus{suffix}")), sent)


def test_duration_stops_a_silent_bus(tmp_path):
    # judged on the recorder's own account of its listen (its deadline is checked every turn of
    # its loop), not on a clock this test reads: how long past 0.3 s it took is the host's
    result = record_on_virtual(tmp_path / "bus.log", [], duration_s=0.3)
    print(f"\nthe recorder listened {result.seconds:.3f} s for its 0.3 s")
    assert result.reason == "duration" and result.frames == 0 and result.seconds >= 0.3, result


class ScriptedBus(can.BusABC):
    """recv() hands out the scripted items in order, raising the exceptions among them."""

    def __init__(self, items):
        self.items = list(items)
        super().__init__(channel="scripted")

    def _recv_internal(self, timeout):
        if not self.items:
            return None, False
        item = self.items.pop(0)
        if isinstance(item, Exception):
            raise item
        return item, False

    def send(self, msg, timeout=None):
        raise NotImplementedError


class PickyWriter(can.Listener):
    def __init__(self):
        self.written = []

    def on_message_received(self, msg):
        if msg.arbitration_id == 0x666:
            raise ValueError("cannot format this frame")
        self.written.append(msg)


def test_bad_frames_are_counted_and_skipped():
    good = assorted_frames(20)
    items = [good[0], can.CanOperationError("could not unpack received message"), good[1],
             can.Message(arbitration_id=0x666), *good[2:], plant_status(2)]  # fmt: skip
    writer = PickyWriter()
    with ScriptedBus(items) as bus:
        result = rec.record(bus, writer, until=rec.RunEnded(CODEC))
    assert (result.reason, result.frames, result.bad) == ("run ended", 21, 2)
    same_frames(writer.written, [*good, plant_status(2)])


def test_a_dead_bus_is_a_bus_error_not_a_spin():
    with ScriptedBus([can.CanOperationError("interface down")] * rec.MAX_CONSECUTIVE_ERRORS) as bus:
        with pytest.raises(BusError, match="in a row"):
            rec.record(bus, PickyWriter())


@pytest.mark.parametrize("argv, where", [
    (["--out", "bus.pcap"], "--out"),
    (["--out", "bus.log", "--bus", "can0"], "--bus"),
    (["--out", "bus.log", "--duration", "0"], "--duration"),
    (["--out", "bus.log", "--until-id", "140"], "--until-id"),
    (["--out", "bus.log", "--signal-map", "nope.toml"], "nope.toml"),
])  # fmt: skip
def test_bad_options_are_one_line_and_write_nothing(tmp_path, argv, where):
    p = subprocess.run([sys.executable, "-m", "hil.cli", "record", *[str(tmp_path / a) if a.startswith("bus.") else a for a in argv]],
                       capture_output=True, text=True, timeout=60, cwd=tmp_path)  # fmt: skip
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and lines[0].startswith(f"hil record: error: {where}: "), p.stderr
    assert list(tmp_path.iterdir()) == []


def _hil_record(*argv: str) -> list[str]:
    # run as this file's role too, inside the namespace, where tests.conftest is not on the path
    return [sys.executable, "-m", "hil.cli", "record", *argv]


@pytest.mark.bus
@pytest.mark.parametrize("stop", ["sigterm", "run-end"])
def test_recorder_process_on_udp_multicast_stops_cleanly(tmp_path, stop):
    out = tmp_path / "bus.log"
    p = run_in_private_netns([sys.executable, __file__, stop, str(out)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, f"driver exit {p.returncode}\n{p.stdout}\n{p.stderr}"
    res = json.loads(p.stdout.strip().splitlines()[-1])
    print(f"\n{stop}: recorder exit {res['rc']}, {res['stdout'].strip().splitlines()[-1]}")
    assert res["rc"] == 0 and res["stdout"].splitlines()[0] == rec.READY, res
    expected = [frame(i) for i in range(res["sent"])] + ([plant_status(2)] if stop == "run-end" else [])
    assert f"{len(expected)} frames written" in res["stdout"]
    same_frames(list(can.LogReader(out)), expected, channel="udp0")


# ---- roles for the processes started inside the namespace (python tests/nodes/test_record.py ROLE) ----

SENT = 500


def frame(i: int) -> can.Message:
    return can.Message(arbitration_id=0x110, data=i.to_bytes(2, "little") + bytes(6), is_extended_id=False)


def _drive(stop: str, out: str) -> dict:
    child = subprocess.Popen(_hil_record("--bus", "udp_multicast", "--out", out, *(["--until-id", "none"] if stop == "sigterm" else [])),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    first = child.stdout.readline()  # READY: the bus and the file are open
    with open_bus(parse_bus_spec("udp_multicast")) as bus:
        for i in range(SENT):
            bus.send(frame(i))
        if stop == "run-end":
            bus.send(plant_status(2))
        else:
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and Path(out).read_text().count("\n") < SENT:
                time.sleep(0.05)  # the recorder flushes every FLUSH_S
            child.send_signal(signal.SIGTERM)
    rest, err = child.communicate(timeout=20)
    return {"rc": child.returncode, "stdout": first + rest, "stderr": err, "sent": SENT}


if __name__ == "__main__":
    print(json.dumps(_drive(sys.argv[1], sys.argv[2])), flush=True)
