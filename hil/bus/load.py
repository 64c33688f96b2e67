"""Bus load: the worst case a DBC asks of the bus, and the load measured in a bus log (``hil busload``).

Bits per classical frame with n data bytes, worst-case bit stuffing and the 3-bit interframe
space included (can-utils ``canframelen.h``, after Davis et al. 2007): 55 + 10 n for an 11-bit
id, 80 + 10 n for a 29-bit id; 135 bits for an 8-byte standard frame. Load = sum of bits x rate
over the bitrate. The worst case is what the ICD must fit (under 25 % at 500 kbit/s); a
measured log is judged with the same formula, so the two figures compare like for like.

A CAN FD frame (ISO 11898-1:2015) is counted in bit times of the nominal rate: the arbitration
phase (17 bits for an 11-bit id, 36 for a 29-bit one, with worst-case stuffing) and the tail
(ACK, EOF, interframe space: 12 bits) at the nominal rate; ESI, DLC, the data, the stuff count
and the 17- or 21-bit CRC with its fixed stuff bits at the data rate when the bit-rate switch is
on (the DBC's "BaudrateCANFD", 2 Mbit/s where it states none), else at the nominal rate too.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import can
from cantools.database.can import Database

from hil.errors import ConfigError

BITRATES = (500_000, 1_000_000)  # bit/s: the rig's bus, and the fastest classical CAN
DATA_BITRATE = 2_000_000  # bit/s: an FD data phase where the DBC states no BaudrateCANFD


def frame_bits(dlc: int, extended: bool = False) -> int:
    """Worst-case bits on the wire for one classical frame, interframe space included."""
    n = min(max(dlc, 0), 8)  # classical CAN carries 8 bytes for DLC 8..15
    return (80 if extended else 55) + 10 * n


def fd_frame_bits(n: int, extended: bool = False) -> tuple[int, int]:
    """Worst-case bits of one CAN FD frame of ``n`` bytes: (at the nominal rate, in the data
    phase). Without the bit-rate switch both go at the nominal rate."""
    arb = 36 if extended else 17  # SOF, id (SRR, IDE, 18 more bits), RRS, IDE/FDF, res, BRS
    arb += (arb - 1) // 4  # dynamic stuffing, worst case
    data = 1 + 4 + 8 * n  # ESI, DLC, the bytes
    data += (data - 1) // 4
    crc = 17 if n <= 16 else 21
    data += 4 + crc + -(-(4 + crc) // 4) + 1  # stuff count, CRC, its fixed stuff bits, CRC delimiter
    return arb + 2 + 7 + 3, data  # ACK slot and delimiter, EOF, interframe space


def nominal_bits(nominal: int, data_phase: int, brs: bool, bitrate: float, data_bitrate: float) -> float:
    """A frame's time on the wire in bit times of ``bitrate``."""
    return nominal + data_phase * (bitrate / data_bitrate if brs else 1.0)

@dataclass(frozen=True)
class LoadRow:
    """One message of the worst case: ``rate_hz`` None (and load 0) if it has no cycle time."""

    name: str
    frame_id: int
    dlc: int
    bits: float  # in bit times of the nominal bitrate (an FD frame's data phase scaled)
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


def worst_case_load(db: Database, bitrate: float, data_bitrate: float | None = None) -> tuple[float, list[LoadRow]]:
    """Total worst-case load as a fraction of ``bitrate``, and one row per DBC message; FD frames'
    data phases at ``data_bitrate`` (default: the DBC's BaudrateCANFD, else ``DATA_BITRATE``)."""
    from hil.bus.dbc import bit_rate_switch

    data_bitrate = data_bitrate or _fd_rate(db)
    rows = []
    for m in db.messages:
        if m.is_fd:
            bits = nominal_bits(*fd_frame_bits(m.length, m.is_extended_frame), bit_rate_switch(m), bitrate, data_bitrate)
        else:
            bits = frame_bits(m.length, m.is_extended_frame)
        rate = 1000.0 / m.cycle_time if m.cycle_time else None
        bps = bits * rate if rate else 0.0
        rows.append(LoadRow(m.name, m.frame_id, m.length, bits, rate, bps, bps / bitrate))
    return sum(r.load for r in rows), rows


def _fd_rate(db: Database) -> float:
    attr = (getattr(db, "dbc", None) and db.dbc.attributes or {}).get("BaudrateCANFD")
    return float(attr.value) if attr is not None else float(DATA_BITRATE)


def read_log(log_path: Path) -> tuple[dict, float]:
    """Per (id, extended): frames, worst-case bits at the nominal rate, and an FD frame's
    data-phase bits where it switched the bit rate; and the log's duration in seconds."""
    if not log_path.is_file():
        raise ConfigError(str(log_path), "file", "an existing CAN log file", "no such file")
    frames: dict[tuple[int, bool], list[int]] = defaultdict(lambda: [0, 0, 0])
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
                if msg.is_fd:
                    nominal, data_phase = fd_frame_bits(msg.dlc, msg.is_extended_id)
                    entry[1] += nominal if msg.bitrate_switch else nominal + data_phase
                    entry[2] += data_phase if msg.bitrate_switch else 0
                else:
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
    ratio = bitrate / _fd_rate(db)
    rows = []
    for key in sorted(set(frames) | set(by_key)):
        count, nominal, data_phase = frames.get(key, (0, 0, 0))
        bits = nominal + data_phase * ratio
        m = by_key.get(key)
        dbc_rate = 1000.0 / m.cycle_time if m is not None and m.cycle_time else None
        bps = bits / duration
        name = m.name if m is not None else None
        rows.append(MeasuredRow(name, key[0], count, count / duration, dbc_rate, bps, bps / bitrate, duration))
    return sum(r.load for r in rows), rows
