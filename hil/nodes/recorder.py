"""The recorder node: tap the bus and write every frame to a log file (``hil record``).

The format follows the file's extension through python-can's writers: ``.log`` (candump -L,
what can-utils and cantools read), ``.asc`` (Vector ASCII) or ``.blf`` (Vector binary).
Recording stops on SIGINT or SIGTERM, after ``--duration``, or, at the normal end of a rig run,
on a PLANT_STATUS frame that decodes through the rig's codec (DLC, CRC and range good; the
DBC and signal map the rig runs on) with Phase 2 (STOPPED) or more (``RunEnded``). Matching
raw bytes instead would let one corrupt frame end a recording, and would break under a signal
map that moves PLANT_STATUS.
"""

from __future__ import annotations

import logging
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import can

from hil.bus.codec import RigCodec, frame_key
from hil.bus.signals import Phase
from hil.bus.transport import BusSpec
from hil.errors import BusError, ConfigError

log = logging.getLogger(__name__)

SUFFIXES = (".log", ".asc", ".blf", ".mf4")  # .mf4: made at the end from a candump .log beside it (hil.artefacts.mf4)
FLUSH_S = 0.5  # a run killed hard loses at most this much of a text log
POLL_S = 0.1  # how long a signal or the deadline may wait for recv to return
READY = "READY"  # the launcher starts the next node on this line: frames sent before are lost
MAX_CONSECUTIVE_ERRORS = 1000  # a dead bus fails fast instead of spinning; a bad frame is one


class RunEnded:
    """``until`` for ``record``: True for a sound PLANT_STATUS (through ``codec``: DLC, CRC,
    range) whose Phase says the run has ended. Never raises; other frames cost one id lookup."""

    def __init__(self, codec: RigCodec | None = None):
        self.codec = codec or RigCodec()
        self.frame_id = self.codec.frame_id("PLANT_STATUS")
        self.rejected = 0  # PLANT_STATUS frames that failed the codec's checks

    def __call__(self, msg: can.Message) -> bool:
        if frame_key(msg) != self.frame_id or msg.is_error_frame or msg.is_remote_frame:
            return False
        dec = self.codec.decode(msg)
        if not dec.ok:
            self.rejected += dec.name is not None
            return False
        return dec.name == "PLANT_STATUS" and dec.values["Phase"] >= Phase.STOPPED


@dataclass(frozen=True)
class RecordResult:
    frames: int  # written to the file
    bad: int  # receive or write failures, skipped
    reason: str  # "run ended", "duration" or "stopped"
    seconds: float


def log_channel(spec: BusSpec) -> str:
    """The channel name written per frame: alphanumeric and ending in a digit, so candump
    readers (cantools' pattern is ``[a-zA-Z0-9]+``) and ASC/BLF channel numbers accept it."""
    if spec.interface == "socketcan":
        name = re.sub(r"[^A-Za-z0-9]", "", spec.channel)
        return name if name[-1:].isdigit() else "can0"
    return "udp0" if spec.interface == "udp_multicast" else "virtual0"


def check_out(path: Path, source: str = "--out") -> None:
    if path.suffix.lower() not in SUFFIXES:
        raise ConfigError(source, "suffix", f"one of {', '.join(SUFFIXES)}", path.name)


def live_path(path: Path) -> Path:
    """The file the frames go to as they come: the path itself, or for an MF4 (which python-can
    writes only when stopped) the candump log beside it, from which the MF4 is made at the end."""
    return path.with_suffix(".log") if path.suffix.lower() == ".mf4" else path


def open_writer(path: Path, source: str = "--out") -> can.Listener:
    check_out(path, source)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        return can.Logger(path)
    except (OSError, ValueError) as exc:
        raise ConfigError(source, "file", "a writable log file", f"{path} ({exc})") from None


def _flush(writer) -> None:
    # Text writers buffer in their file object; BLF also keeps up to one container in memory
    # until it is full or stop() is called.
    file = getattr(writer, "file", None)
    if file is not None and hasattr(file, "flush"):
        file.flush()


def _failed(bad: int, failures: int, exc: Exception) -> tuple[int, int]:
    if bad == 0:
        log.warning("skipping a frame that could not be recorded: %s", exc)
    if failures + 1 >= MAX_CONSECUTIVE_ERRORS:
        raise BusError(f"{failures + 1} receive or write failures in a row, last: {exc}") from exc
    return bad + 1, failures + 1


def record(
    bus: can.BusABC,
    writer: can.Listener,
    *,
    channel: str | None = None,
    until: Callable[[can.Message], bool] | None = None,
    duration_s: float | None = None,
    stop: Callable[[], bool] = lambda: False,
    beat: Callable[[int], None] = lambda frames: None,
) -> RecordResult:
    """Write every frame ``bus`` receives to ``writer`` until ``until(frame)`` (the frame is
    written; e.g. ``RunEnded(codec)``; None: never), ``duration_s`` has passed, or ``stop()``
    is true; ``beat(frames)`` once a turn of the loop (hil run's heartbeat). Does not close either.

    A frame that cannot be received or written is counted in ``bad`` and skipped; BusError
    after MAX_CONSECUTIVE_ERRORS failures in a row, since then the bus itself is gone.
    """
    start = time.monotonic()
    deadline = None if duration_s is None else start + duration_s
    frames = bad = failures = 0
    next_flush = start + FLUSH_S
    reason = "stopped"
    while not stop():
        beat(frames)
        now = time.monotonic()
        if deadline is not None and now >= deadline:
            reason = "duration"
            break
        if now >= next_flush:
            _flush(writer)
            next_flush = now + FLUSH_S
        try:
            msg = bus.recv(POLL_S if deadline is None else min(POLL_S, deadline - now))
        except Exception as exc:  # noqa: BLE001 - an undecodable datagram must not end the recording
            bad, failures = _failed(bad, failures, exc)
            continue
        if msg is None:
            continue
        if channel is not None:
            msg.channel = channel
        try:
            writer.on_message_received(msg)
        except OSError:
            raise  # the disk is at fault, not the frame
        except Exception as exc:  # noqa: BLE001 - nor a frame a writer cannot format
            bad, failures = _failed(bad, failures, exc)
            continue
        failures = 0
        frames += 1
        if until is not None and until(msg):
            reason = "run ended"
            break
    return RecordResult(frames, bad, reason, time.monotonic() - start)


def end_condition(until: str | None, until_id: str | None, codec_of: Callable[[], RigCodec]) -> RunEnded | None:
    """The end condition of ``hil record --until/--until-id``; ``codec_of`` is called only
    when one is needed."""
    if until_id is not None:
        if until_id.strip().lower() != "none":
            raise ConfigError("--until-id", "id", "none (the end of a run is a PLANT_STATUS decoded through the codec: --until run-end)", until_id)
        if until == "run-end":
            raise ConfigError("--until-id", "id", "no --until-id with --until run-end", until_id)
        until = "never"
    return None if until == "never" else RunEnded(codec_of())
