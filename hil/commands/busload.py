"""``hil busload``: worst-case bus load from the DBC, and the load measured in a bus log.

Bits per classical frame with n data bytes, worst-case bit stuffing and the 3-bit interframe
space included (can-utils ``canframelen.h``, after Davis et al. 2007): 55 + 10 n for an 11-bit
id, 80 + 10 n for a 29-bit id; 135 bits for an 8-byte standard frame. Load = sum of bits x rate
over the bitrate. The worst case is what the ICD must fit (under 25 % at 500 kbit/s); a
measured log is judged with the same formula, so the two figures compare like for like.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import can
from cantools.database.can import Database

from hil.bus.dbc import DEFAULT_DBC, load_database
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


def _read_log(log_path: Path) -> tuple[dict, float]:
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
    return _measured(*_read_log(Path(log_path)), db, bitrate)


def _measured(frames: dict, duration: float, db: Database, bitrate: float) -> tuple[float, list[MeasuredRow]]:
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


def _pct(fraction: float) -> str:
    return f"{100 * fraction:6.2f} %"


def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "busload",
        parents=[common],
        help="worst-case bus load of the DBC, and the load measured in a bus log",
        description="Print per message the worst-case bits per frame (can-utils canframelen.h: "
        "55 + 10 n for an 11-bit id with n data bytes, stuffing and interframe space included) x "
        "the DBC rate, and the total load at 500 kbit/s and 1 Mbit/s. With --log, also the load "
        "and frame rates measured in the log against the DBC's rates.",
    )
    p.add_argument("--dbc", type=Path, default=DEFAULT_DBC,
                   help="DBC file (default: the rig's dbc/aog.dbc, shipped with the package)")  # fmt: skip
    p.add_argument("--log", type=Path, default=None, help="a bus log python-can reads: candump .log, .asc, .blf, ...")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    db = load_database(args.dbc)
    print(f"{args.dbc}: worst case, 55 + 10 n bits per 11-bit frame (80 + 10 n for 29-bit)")
    _print_worst_case([worst_case_load(db, b) for b in BITRATES])
    if args.log is not None:
        frames, duration = _read_log(args.log)  # once: a whole run's log is large
        n = sum(count for count, _ in frames.values())
        print(f"{args.log}: measured, {n} frames over {duration:.3f} s")
        _print_measured([_measured(frames, duration, db, b) for b in BITRATES], n)
    return 0


def _loads(results, i: int | None = None) -> str:
    """Load columns, one per bitrate: row ``i`` of each result, or the totals."""
    return "  ".join(f"{_pct(total if i is None else rows[i].load):>9s}" for total, rows in results)


def _print_worst_case(results) -> None:
    rows = results[0][1]
    print(f"  {'id':>6s}  {'message':20s} {'dlc':>3s} {'bits':>4s} {'rate/Hz':>8s} {'bit/s':>9s}  {_load_heads()}")
    for i, r in enumerate(rows):
        rate = f"{r.rate_hz:8.1f}" if r.rate_hz else f"{'-':>8s}"
        print(f"  {r.frame_id:#6x}  {r.name:20s} {r.dlc:3d} {r.bits:4d} {rate} {r.bits_per_s:9.0f}  {_loads(results, i)}")
    bps = sum(r.bits_per_s for r in rows)
    print(f"  {'total':>6s}  {'':20s} {'':3s} {'':4s} {'':8s} {bps:9.0f}  {_loads(results)}")
    unrated = [r.name for r in rows if r.rate_hz is None]
    if unrated:
        print(f"  not counted (no GenMsgCycleTime): {', '.join(unrated)}")


def _print_measured(results, n_frames: int) -> None:
    rows = results[0][1]
    heads = f"{'frames':>7s} {'rate/Hz':>8s} {'dbc/Hz':>7s} {'ratio':>6s} {'bit/s':>9s}"
    print(f"  {'id':>6s}  {'message':20s} {heads}  {_load_heads()}")
    for i, r in enumerate(rows):
        dbc_rate = f"{r.dbc_rate_hz:7.1f}" if r.dbc_rate_hz else f"{'-':>7s}"
        ratio = f"{r.rate_hz / r.dbc_rate_hz:6.3f}" if r.dbc_rate_hz else f"{'-':>6s}"
        cols = f"{r.frames:7d} {r.rate_hz:8.1f} {dbc_rate} {ratio} {r.bits_per_s:9.0f}"
        print(f"  {r.frame_id:#6x}  {r.name or '(not in DBC)':20s} {cols}  {_loads(results, i)}")
    bps = sum(r.bits_per_s for r in rows)
    print(f"  {'total':>6s}  {'':20s} {n_frames:7d} {'':8s} {'':7s} {'':6s} {bps:9.0f}  {_loads(results)}")


def _load_heads() -> str:
    return "  ".join(f"{'load@' + _kbit(b):>9s}" for b in BITRATES)


def _kbit(bitrate: int) -> str:
    return f"{bitrate // 1_000_000}M" if bitrate % 1_000_000 == 0 else f"{bitrate // 1000}k"
