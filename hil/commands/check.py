"""``hil check``: listen to a bus and judge every message of the DBC: cycle time, CRC, counter,
jitter (``hil.bus.health``). Exit 0 healthy, 1 on a violation, 2 on bad input."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from hil.bus.adapters import fd_spec
from hil.bus.codec import load_codec
from hil.bus.dbc import DEFAULT_DBC
from hil.bus.health import DEFAULT_TOLERANCE, BusCheck, CheckConfig, listen, table
from hil.bus.transport import open_bus, parse_bus_spec
from hil.commands._args import add_bus_argument, private_netns
from hil.errors import ConfigError
from hil.nodes.lifetime import StopRequest



def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "check",
        parents=[common],
        help="listen to a bus and check every DBC message's cycle time, CRC and counter",
        description="Listen for --duration and report per message of the DBC (with --signal-map: of the "
        "mapped DBC) whether it arrives at its GenMsgCycleTime within --tolerance, with good DLC, CRC and "
        "alive counter, and its period jitter (p50/p99/max of abs(period - cycle)). A table on stdout, "
        "JSON with --json. Exit 0 if every message is healthy, 1 on any violation (missing, rate off, "
        "CRC, DLC or counter errors), 2 on bad input. On udp_multicast it listens inside a private "
        "network namespace, as hil run does (unshare -n as root, unshare -rn as an ordinary user).",
    )
    add_bus_argument(p, help="the bus to listen to")
    p.add_argument("--duration", type=float, default=5.0, metavar="S", help="seconds to listen (default: 5)")
    p.add_argument("--dbc", type=Path, default=DEFAULT_DBC,
                   help="the rig's DBC (default: dbc/aog.dbc, shipped with the package)")  # fmt: skip
    p.add_argument("--signal-map", type=Path, default=None, metavar="FILE", help="TOML map of the rig's messages onto another DBC")
    p.add_argument("--tolerance", type=float, default=DEFAULT_TOLERANCE * 100, metavar="PCT",
                   help=f"allowed error of the mean period against the cycle time, percent (default: {DEFAULT_TOLERANCE * 100:g})")  # fmt: skip
    p.add_argument("--messages", default=None, metavar="LIST",
                   help="comma-separated rig message names to judge (default: all), e.g. BRAKE_STATUS with only the ECU powered")  # fmt: skip
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write the report as JSON")
    p.set_defaults(func=run)


def _config(args) -> CheckConfig:
    names = tuple(n.strip() for n in args.messages.split(",") if n.strip()) if args.messages is not None else ()
    if args.messages is not None and not names:
        raise ConfigError("--messages", "messages", "comma-separated message names", args.messages)
    return CheckConfig(duration_s=args.duration, tolerance=args.tolerance / 100.0, messages=names)


def run(args: argparse.Namespace) -> int:
    # every input is judged before a namespace or a socket is made
    config = _config(args)
    codec = load_codec(args.dbc, args.signal_map)
    check = BusCheck(codec, config)
    spec = fd_spec(parse_bus_spec(args.bus), codec)
    if args.json is not None and not args.json.parent.is_dir():
        raise ConfigError("--json", "file", "a file in an existing folder", str(args.json))
    if spec.interface == "udp_multicast":
        if (code := private_netns(args)) is not None:
            return code
    with StopRequest() as stop, open_bus(spec) as bus:
        # said once the bus is open: a frame sent from now on is judged (Ctrl-C ends it early, the report still printed)
        print(f"hil check: listening on {spec} for {config.duration_s:g} s", file=sys.stderr, flush=True)
        listen(bus, check, config.duration_s, time.monotonic, stop.is_set)
    report = check.report(str(spec))
    print(table(report), flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(report.to_dict(), indent=2) + "\n")
    return 0 if report.ok else 1


