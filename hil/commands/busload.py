"""``hil busload``: worst-case bus load from the DBC, and the load measured in a bus log
(the formulas: ``hil.bus.load``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from hil.bus.dbc import DEFAULT_DBC, load_database
from hil.bus.load import BITRATES, measured, read_log, worst_case_load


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
        frames, duration = read_log(args.log)  # once: a whole run's log is large
        n = sum(entry[0] for entry in frames.values())
        print(f"{args.log}: measured, {n} frames over {duration:.3f} s")
        _print_measured([measured(frames, duration, db, b) for b in BITRATES], n)
    return 0


def _loads(results, i: int | None = None) -> str:
    """Load columns, one per bitrate: row ``i`` of each result, or the totals."""
    return "  ".join(f"{_pct(total if i is None else rows[i].load):>9s}" for total, rows in results)


def _print_worst_case(results) -> None:
    rows = results[0][1]
    print(f"  {'id':>6s}  {'message':20s} {'dlc':>3s} {'bits':>4s} {'rate/Hz':>8s} {'bit/s':>9s}  {_load_heads()}")
    for i, r in enumerate(rows):
        rate = f"{r.rate_hz:8.1f}" if r.rate_hz else f"{'-':>8s}"
        print(f"  {r.frame_id:#6x}  {r.name:20s} {r.dlc:3d} {r.bits:4.0f} {rate} {r.bits_per_s:9.0f}  {_loads(results, i)}")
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
