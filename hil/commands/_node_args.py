"""Arguments and start-up shared by the node subcommands (plant, controller, brake-ecu)."""

from __future__ import annotations

import math
from contextlib import contextmanager
from pathlib import Path

from hil.bus.transport import open_bus, parse_bus_spec
from hil.bus.codec import RigCodec, load_codec
from hil.bus.dbc import DEFAULT_DBC
from hil.bus.ranges import check_ranges
from hil.errors import ConfigError
from hil.nodes.base import STARTUP_TIMEOUT_S
from hil.scenario import Scenario

MODES = ("lockstep", "realtime")


def add_node_arguments(p, *, out_help: str) -> None:
    p.add_argument("--bus", default="auto", help="socketcan:CHANNEL, udp_multicast[:GROUP], virtual:NAME or auto (default: auto)")
    p.add_argument("--scenario", required=True, help="built-in scenario name or TOML file")
    p.add_argument("--mode", choices=MODES, default="lockstep", help="lockstep (deterministic) or realtime (wall clock)")
    p.add_argument("--dbc", type=Path, default=DEFAULT_DBC,
                   help="the interface control document (default: the rig's dbc/aog.dbc, shipped with the package)")  # fmt: skip
    p.add_argument("--signal-map", type=Path, default=None, metavar="FILE",
                   help="TOML map of the rig's messages onto another DBC, e.g. a brake ECU supplier's (README: signal maps)")  # fmt: skip
    p.add_argument("--out", type=Path, required=True, help=out_help)
    p.add_argument("--startup-timeout", type=float, default=STARTUP_TIMEOUT_S, metavar="S",
                   help=f"how long to wait at the start barrier for the other nodes (default: {STARTUP_TIMEOUT_S:.0f} s)")  # fmt: skip
    p.add_argument("--recording", type=Path, default=None, metavar="FILE",
                   help="write this node's signals to a rerun recording (.rrd); hil run merges the nodes' files")
    p.add_argument("--run-id", default=None, metavar="ID",
                   help="the run's id (hil run passes it): stamps every file the node writes, and is the recording id")


def recording_arg(args) -> tuple[Path, str] | None:
    """(file, recording id) for a node that records, else None."""
    if args.recording is None:
        return None
    if args.recording.suffix != ".rrd":
        raise ConfigError("--recording", "file", "a .rrd file", str(args.recording))
    from hil.runs.recording.stream import new_recording_id

    args.recording.parent.mkdir(parents=True, exist_ok=True)
    if args.run_id is None:
        args.run_id = new_recording_id()
    return args.recording, args.run_id


def check_bus_scenario(scenario: Scenario, codec: RigCodec) -> None:
    """On a bus one control period is one sensor and command cycle: the plant matches commands
    to sensors period by period, and the receivers judge age by the DBC's cycle times. And every
    value the scenario's physics sends must fit the DBC's ranges (``hil.bus.ranges``): a brake
    torque beyond them would stop the controller on its first frame."""
    cycle = codec.cycle_time_s("WHEEL_SPEEDS")
    if abs(scenario.control_period_s - cycle) > 1e-9:
        raise ConfigError(scenario.source, "sim.control_period_s", f"the DBC's sensor cycle, {cycle:g} s, for a bus run", scenario.control_period_s)
    check_ranges(codec, scenario)


def check_startup_timeout(seconds: float, option: str = "--startup-timeout") -> None:
    if not 0.0 < seconds < math.inf:
        raise ConfigError(option, "seconds", "a number of seconds > 0", seconds)


@contextmanager
def node_bus(args, scenario: Scenario):
    """The codec and an open bus, closed however the node ends."""
    check_startup_timeout(args.startup_timeout)
    spec = parse_bus_spec(args.bus)
    codec = load_codec(args.dbc, args.signal_map)
    check_bus_scenario(scenario, codec)
    bus = open_bus(spec)
    try:
        yield codec, bus
    finally:
        bus.shutdown()
