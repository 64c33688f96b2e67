"""Bus load: the worst case a DBC asks of the bus, and the load measured in a bus log (``hil busload``).

Bits per classical frame with n data bytes, worst-case bit stuffing and the 3-bit interframe
space included (can-utils ``canframelen.h``, after Davis et al. 2007): 55 + 10 n for an 11-bit
id, 80 + 10 n for a 29-bit id; 135 bits for an 8-byte standard frame. Load = sum of bits x rate
over the bitrate. The worst case is what the ICD must fit (under 25 % at 500 kbit/s); a
measured log is judged with the same formula, so the two figures compare like for like.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import can
from cantools.database.can import Database

from hil.errors import ConfigError

BITRATES = (500_000, 1_000_000)  # bit/s: the rig's bus, and the fastest classical CAN


def frame_bits(dlc: int, extended: bool = False) -> int:
    """Worst-case bits on the wire for one classical frame, interframe space included."""
    n = min(max(dlc, 0), 8)  # classical CAN carries 8 bytes for DLC 8..15
    return (80 if extended else 55) + 10 * n


@dataclass(frozen=True)
class LoadRow:
    """One message of the worst case: ``rate_hz`` None (and load 0) if it has no cycle time."""

    name: str
    frame_id: int
    dlc: int
    bits: int
    rate_hz: float | None
    bits_per_s: float
    load: float  # fraction of the bitrate


@dataclass(frozen=True)
class MeasuredRow:
    """One id seen in a log (``name`` None if the DBC lacks it) or in the DBC but not the log."""

    name: str | None
    frame_id: int
    frames: int
    rate_hz: float  # frames / the log's duration
    dbc_rate_hz: float | None
    bits_per_s: float
    load: float  # fraction of the bitrate
    duration_s: float  # the whole log's span, first to last frame


def worst_case_load(db: Database, bitrate: float) -> tuple[float, list[LoadRow]]:
    """Total worst-case load as a fraction of ``bitrate``, and one row per DBC message."""
    rows = []
    for m in db.messages:
        if m.is_fd:
            raise ConfigError(m.name, "frame", "a classical CAN frame (the bit formula is for those)", "CAN FD")
        bits = frame_bits(m.length, m.is_extended_frame)
        rate = 1000.0 / m.cycle_time if m.cycle_time else None
        bps = bits * rate if rate else 0.0
        rows.append(LoadRow(m.name, m.frame_id, m.length, bits, rate, bps, bps / bitrate))
    return sum(r.load for r in rows), rows


def read_log(log_path: Path) -> tuple[dict, float]:
    """Frames and worst-case bits per (id, extended), and the log's duration in seconds."""
    if not log_path.is_file():
        raise ConfigError(str(log_path), "file", "an existing CAN log file", "no such file")
    frames: dict[tuple[int, bool], list[int]] = defaultdict(lambda: [0, 0])
    t_min, t_max = float("inf"), float("-inf")
    try:
        reader = can.LogReader(log_path)
    except Exception as exc:  # ValueError for an unknown suffix; an open or header error else
        raise ConfigError(str(log_path), "format", "a log python-can reads (.log candump, .asc, .blf, .csv, .trc)",
                          f"{log_path.suffix}: {exc}") from exc  # fmt: skip
    try:
        with reader:
            for msg in reader:
                if msg.is_error_frame:
                    continue  # not a frame any node sent: no id, no rate
                entry = frames[(msg.arbitration_id, msg.is_extended_id)]
                entry[0] += 1
                entry[1] += frame_bits(0 if msg.is_remote_frame else msg.dlc, msg.is_extended_id)
                t_min, t_max = min(t_min, msg.timestamp), max(t_max, msg.timestamp)
    except Exception as exc:  # the readers raise assorted errors on corrupt input
        raise ConfigError(str(log_path), "frames", "frames python-can can parse", str(exc)) from exc
    duration = t_max - t_min
    if not frames or not duration > 0:
        n = sum(e[0] for e in frames.values())
        raise ConfigError(str(log_path), "frames", "frames spanning a positive time", f"{n} frame(s)")
    return frames, duration


def measured_load(log_path: str | Path, db: Database, bitrate: float) -> tuple[float, list[MeasuredRow]]:
    """Load measured in a log (frames per id over the log's duration, bits by each frame's DLC)
    as a fraction of ``bitrate``, and one row per id in the log or the DBC.

    The duration is first to last frame, so a periodic stream of N frames reads N/(N-1) of its
    rate: 1 % high for a 1 s log of a 100 Hz message, negligible for a whole run.
    """
    return measured(*read_log(Path(log_path)), db, bitrate)


def measured(frames: dict, duration: float, db: Database, bitrate: float) -> tuple[float, list[MeasuredRow]]:
    by_key = {(m.frame_id, m.is_extended_frame): m for m in db.messages}
    rows = []
    for key in sorted(set(frames) | set(by_key)):
        count, bits = frames.get(key, (0, 0))
        m = by_key.get(key)
        dbc_rate = 1000.0 / m.cycle_time if m is not None and m.cycle_time else None
        bps = bits / duration
        name = m.name if m is not None else None
        rows.append(MeasuredRow(name, key[0], count, count / duration, dbc_rate, bps, bps / bitrate, duration))
    return sum(r.load for r in rows), rows
