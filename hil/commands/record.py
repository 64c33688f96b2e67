"""``hil record``: tap the bus and write every frame to a candump, ASC or BLF log (the recorder
node, ``hil.nodes.recorder``)."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

from hil.bus.transport import describe, open_bus, parse_bus_spec
from hil.errors import ConfigError
from hil.nodes.recorder import READY, EndCondition, check_out, log_channel, open_writer, record


def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "record",
        parents=[common],
        help="write every frame on the bus to a candump, ASC or BLF log",
        description="Tap the bus and write every frame to --out (format by extension: "
        ".log candump -L, .asc, .blf) until SIGINT/SIGTERM, --duration, or the end-of-run frame.",
    )
    p.add_argument("--bus", default="auto", help="socketcan:CHANNEL, udp_multicast[:GROUP], virtual:NAME or auto (default)")
    p.add_argument("--out", type=Path, required=True, help="log file to write (.log, .asc or .blf)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--until-id", default="140", metavar="HEX",
                   help="stop after a frame with this id whose --until-byte matches (default 140, PLANT_STATUS); "
                   "'none': never")  # fmt: skip
    p.add_argument("--until-byte", default="3:0x0f:2", metavar="INDEX:MASK:MIN",
                   help="match when data[INDEX] & MASK >= MIN (default 3:0x0f:2, Phase >= 2)")  # fmt: skip
    p.set_defaults(func=run)


def parse_until(until_id: str, until_byte: str) -> EndCondition | None:
    if until_id.strip().lower() == "none":
        return None
    try:
        frame_id = int(until_id, 16)
    except ValueError:
        frame_id = -1
    if not 0 <= frame_id <= 0x7FF:
        raise ConfigError("--until-id", "id", "a standard (11-bit) id in hex, e.g. 140, or none", until_id)
    try:
        index, mask, minimum = (int(part, 0) for part in until_byte.split(":"))
    except ValueError:
        index = mask = minimum = -1
    if not (0 <= index <= 7 and 0 <= mask <= 0xFF and 0 <= minimum <= 0xFF):
        raise ConfigError("--until-byte", "match", "INDEX:MASK:MIN with INDEX 0-7, MASK and MIN 0-255", until_byte)
    return EndCondition(frame_id, index, mask, minimum)


def run(args: argparse.Namespace) -> int:
    if args.duration is not None and not args.duration > 0:
        raise ConfigError("--duration", "seconds", "a number > 0", args.duration)
    until = parse_until(args.until_id, args.until_byte)
    spec = parse_bus_spec(args.bus)
    check_out(args.out)  # before the bus opens; the file only once it has
    stopping = threading.Event()
    restore = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            restore[sig] = signal.signal(sig, lambda s, f: stopping.set())
    try:
        with open_bus(spec) as bus:
            writer = open_writer(args.out)
            try:
                # stdout carries READY alone: the launcher's select() cannot see a second line
                # already sitting in its reader's buffer.
                print(f"hil record: {describe(spec)} -> {args.out}", file=sys.stderr, flush=True)
                print(READY, flush=True)
                result = record(bus, writer, channel=log_channel(spec), until=until,
                                duration_s=args.duration, stop=stopping.is_set)  # fmt: skip
            finally:
                writer.stop()
    finally:
        for sig, handler in restore.items():
            signal.signal(sig, handler)
    print(f"hil record: {result.frames} frames written to {args.out} ({result.reason} after "
          f"{result.seconds:.1f} s, {result.bad} bad frames skipped)")  # fmt: skip
    return 0
