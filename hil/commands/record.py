"""``hil record``: tap the bus and write every frame to a candump, ASC, BLF or MF4 log (the
recorder node, ``hil.nodes.recorder``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hil.commands._args import add_bus_argument
from hil.bus.adapters import fd_spec
from hil.bus.codec import load_codec
from hil.bus.dbc import DEFAULT_DBC
from hil.bus.transport import describe, open_bus, parse_bus_spec
from hil.errors import BusError, ConfigError, RunIOError
from hil.nodes.channel import say
from hil.nodes.lifetime import StopRequest
from hil.nodes.node import Heartbeat
from hil.nodes.recorder import READY, check_out, end_condition, live_path, log_channel, open_writer, record


def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "record",
        parents=[common],
        help="write every frame on the bus to a candump, ASC, BLF or MF4 log",
        description="Tap the bus and write every frame to --out (format by extension: "
        ".log candump -L, .asc, .blf, .mf4) until SIGINT/SIGTERM, --duration, or the end-of-run frame "
        "(a sound PLANT_STATUS with Phase >= 2). An .mf4 (ASAM MDF 4, the DBC embedded) is made at the end "
        "from a candump .log of the same name written as the frames come, which survives a kill "
        "(hil export --mf4 remakes the MF4 from it).",
    )
    add_bus_argument(p, help="the bus to record")
    p.add_argument("--out", type=Path, required=True, help="log file to write (.log, .asc, .blf or .mf4)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--until", choices=("run-end", "never"), default=None,
                   help="run-end (default): stop after a PLANT_STATUS with Phase >= 2 (STOPPED) whose DLC and CRC are "
                        "good, decoded with --dbc/--signal-map; never: only SIGINT/SIGTERM or --duration")  # fmt: skip
    p.add_argument("--until-id", default=None, metavar="none", help="'none': the same as --until never (kept for scripts)")
    p.add_argument("--dbc", type=Path, default=DEFAULT_DBC,
                   help="the rig's DBC, to decode PLANT_STATUS (default: the rig's dbc/aog.dbc, shipped with the package)")  # fmt: skip
    p.add_argument("--signal-map", type=Path, default=None, metavar="FILE", help="the rig's signal map onto another DBC, if it runs on one")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.duration is not None and not args.duration > 0:
        raise ConfigError("--duration", "seconds", "a number > 0", args.duration)
    mapped = None if args.signal_map is None else load_codec(args.dbc, args.signal_map)
    until = end_condition(args.until, args.until_id, lambda: mapped if mapped is not None else load_codec(args.dbc, args.signal_map))
    spec = parse_bus_spec(args.bus)
    if mapped is not None:  # a supplier's CAN FD messages: the tap must see them
        spec = fd_spec(spec, mapped)
    check_out(args.out)  # before the bus opens; the file only once it has
    with StopRequest() as stop:
        with open_bus(spec) as bus:
            writer = open_writer(live_path(args.out))
            try:
                # the channel carries READY alone: the launcher's select() cannot see a second line
                # already sitting in its reader's buffer.
                print(f"hil record: {describe(spec)} -> {args.out}", file=sys.stderr, flush=True)
                say(READY)
                heartbeat = Heartbeat()
                result = record(bus, writer, channel=log_channel(spec), until=until, duration_s=args.duration,
                                stop=stop.is_set, beat=lambda frames: heartbeat(frames, 0.0))  # fmt: skip
            except BusError:
                raise
            except OSError as exc:  # the disk, not the bus: name the file
                raise RunIOError(live_path(args.out), exc) from None
            finally:
                try:
                    writer.stop()
                except OSError as exc:  # its last buffer, on a disk that is full
                    raise RunIOError(live_path(args.out), exc) from None
    if live_path(args.out) != args.out:
        from hil.artefacts.mf4 import write_mf4, write_wire_dbc

        # under a map, the bus as it ran: beside the file and in it
        dbc = args.dbc if mapped is None else write_wire_dbc(mapped, args.out.with_suffix(".dbc"))
        write_mf4(live_path(args.out), args.out, dbc)
    print(f"hil record: {result.frames} frames written to {args.out} ({result.reason} after "
          f"{result.seconds:.1f} s, {result.bad} bad frames skipped"
          f"{f', {until.rejected} corrupt PLANT_STATUS not taken as the end' if until is not None and until.rejected else ''})")  # fmt: skip
    return 0
