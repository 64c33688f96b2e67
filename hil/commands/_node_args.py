"""Arguments and start-up shared by the node subcommands (plant, controller, brake-ecu)."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

from hil.bus import open_bus, parse_bus_spec
from hil.codec import RigCodec
from hil.dbc import DEFAULT_DBC, load_database

MODES = ("lockstep", "realtime")


def add_node_arguments(p, *, out_help: str) -> None:
    p.add_argument("--bus", default="auto", help="socketcan:CHANNEL, udp_multicast[:GROUP], virtual:NAME or auto (default: auto)")
    p.add_argument("--scenario", required=True, help="built-in scenario name or TOML file")
    p.add_argument("--mode", choices=MODES, default="lockstep", help="lockstep (deterministic) or realtime (wall clock)")
    p.add_argument("--dbc", type=Path, default=DEFAULT_DBC, help="the interface control document (default: dbc/aog.dbc)")
    p.add_argument("--out", type=Path, required=True, help=out_help)


@contextmanager
def node_bus(args):
    """The codec and an open bus, closed however the node ends."""
    spec = parse_bus_spec(args.bus)
    codec = RigCodec(load_database(args.dbc))
    bus = open_bus(spec)
    try:
        yield codec, bus
    finally:
        bus.shutdown()
