"""The command line's shared pieces: the node subcommands' arguments and start-up (plant,
controller, brake-ecu), and every command's ``--out``/``--force``."""

from __future__ import annotations

import math
from contextlib import contextmanager
from pathlib import Path

from hil.artefacts.folder import new_run_id, prepare
from hil.bus.codec import RigCodec, load_codec
from hil.bus.dbc import DEFAULT_DBC
from hil.bus.netns import in_private_netns, reexec_in_private_netns, setup_loopback_multicast
from hil.bus.transport import open_bus, parse_bus_spec
from hil.config.fault_plan import check_restbus
from hil.config.ranges import check_ranges
from hil.config.scenario import Scenario
from hil.errors import ConfigError
from hil.nodes.node import STARTUP_TIMEOUT_S
from hil.plugins import ControllerSpec, registered, resolve

MODES = ("lockstep", "realtime")
CONTROLLER_FORMS = ("a built-in or installed name, module:Class, path/to/file.py:Class (docs/controllers.md), or in hil sil "
                    "track:DIR (the oracle's trajectory in DIR, docs/oracle.md)")


BUS_FORMS = ("socketcan:CHANNEL, udp_multicast[:GROUP], virtual:NAME, INTERFACE:CHANNEL[,key=value...] for any python-can "
             "adapter (pcan:PCAN_USBBUS1,bitrate=500000), context:NAME (a can.conf section) or auto")  # fmt: skip
_CAN_OPTIONS = ("interface", "channel", "bitrate", "fd", "data_bitrate", "timing", "bus_kwargs")  # python-can's dests


def add_bus_argument(p, default: str = "auto", help: str = "") -> None:
    """``--bus`` and python-can's own bus options (-i/-c/-b/--fd/--data-bitrate/--bus-kwargs), its long
    form: ``fold_bus_options`` makes one spec of them."""
    import can.cli

    p.add_argument("--bus", default=default, help=f"{help or 'the bus'}: {BUS_FORMS} (default: {default}; docs/bus.md)")
    p.set_defaults(bus_default=default)
    can.cli.add_bus_arguments(p, group_title="python-can's bus options (instead of --bus, or adding to it)")


def fold_bus_options(args) -> None:
    """python-can's options into ``args.bus``, the spec every node is handed; a bitrate other than
    the DBC's is refused here, before anything opens (one line, exit 2)."""
    from hil.bus.adapters import check_bitrate, options_from

    given = {k: getattr(args, k) for k in _CAN_OPTIONS if k in vars(args)}
    if "bus" not in vars(args):
        return
    if "timing" in given:
        raise ConfigError("--timing", "timing", "-b BITRATE (and --data-bitrate): bit timing is not handed on to the nodes",
                          " ".join(map(str, args.argv)))  # fmt: skip
    if "interface" in given:
        if args.bus != args.bus_default:
            raise ConfigError("--bus", "bus", "either --bus or -i/-c, not both", args.bus)
        if "channel" not in given:
            raise ConfigError("-c", "channel", f"a channel for -i {given['interface']} (e.g. -c can0, -c PCAN_USBBUS1)", None)
        base = parse_bus_spec(f"{given['interface']}:{given['channel']}", "-c", "channel")
    elif "channel" in given:
        raise ConfigError("-c", "channel", "-i INTERFACE with it (or --bus INTERFACE:CHANNEL)", given["channel"])
    else:
        base = parse_bus_spec(args.bus)
    extra = {**given.pop("bus_kwargs", {}), **{k: v for k, v in given.items() if k not in ("interface", "channel")}}
    if extra or "interface" in given:
        spec = type(base)(base.interface, base.channel, options_from({**dict(base.options), **extra}, "--bus-kwargs", "bus"))
        args.bus = str(spec)
    else:
        spec = base if base.options else None
    if spec is not None:
        check_bitrate(spec, getattr(args, "dbc", None) or DEFAULT_DBC, "-b" if "bitrate" in extra else "--bus")


def add_controller_argument(p, default: str, external: bool = False) -> None:
    names = ", ".join(registered())
    outside = "; or external: no controller node, one started apart on the bus" if external else ""
    p.add_argument("--controller", default=default, metavar="CONTROLLER",
                   help=f"{CONTROLLER_FORMS}; here: {names}{outside} (default: {default})")  # fmt: skip


def controller_arg(args, bus: bool = True) -> ControllerSpec:
    """``--controller``, resolved (one line and exit 2 if it names no controller); ``args.controller``
    becomes the form another process resolves the same way (a file's absolute path). On a ``bus``,
    a controller that reads the plant's own state (``full_state``: ``track:DIR``) is refused."""
    found = resolve(args.controller)
    if bus and getattr(found.cls, "full_state", False):
        raise ConfigError("--controller", "controller", "a controller that reads the bus (track:DIR reads the plant's "
                          "state, which no frame carries: run it with hil sil)", args.controller)  # fmt: skip
    args.controller = found.spec
    return found


def controller_list(text: str, option: str = "--controllers") -> list[ControllerSpec]:
    """A comma-separated list of controllers, each resolved, none twice."""
    specs = [resolve(c.strip(), option) for c in text.split(",") if c.strip()]
    if not specs:
        raise ConfigError(option, "controllers", f"at least one controller: {CONTROLLER_FORMS}", text)
    names = [s.name for s in specs]
    if len(set(names)) != len(names):
        raise ConfigError(option, "controllers", "each controller once", text)
    return specs


def add_node_arguments(p, *, out_help: str) -> None:
    add_bus_argument(p)
    p.add_argument("--scenario", required=True, help="built-in scenario name or TOML file")
    p.add_argument("--mode", choices=MODES, default="lockstep", help="lockstep (deterministic) or realtime (wall clock)")
    p.add_argument("--dbc", type=Path, default=DEFAULT_DBC,
                   help="the interface control document (default: the rig's dbc/aog.dbc, shipped with the package)")  # fmt: skip
    p.add_argument("--signal-map", type=Path, default=None, metavar="FILE",
                   help="TOML map of the rig's messages onto another DBC, e.g. a brake ECU supplier's (docs/bus.md: signal maps)")  # fmt: skip
    p.add_argument("--out", type=Path, required=True, help=out_help)
    p.add_argument("--startup-timeout", type=float, default=STARTUP_TIMEOUT_S, metavar="S",
                   help=f"how long to wait at the start barrier for the other nodes (default: {STARTUP_TIMEOUT_S:.0f} s)")  # fmt: skip
    p.add_argument("--recording", type=Path, default=None, metavar="FILE",
                   help="write this node's signals to a rerun recording (.rrd); hil run merges the nodes' files")
    p.add_argument("--run-id", default=None, metavar="ID",
                   help="the run's id (hil run passes it): stamps every file the node writes, and is the recording id")
    p.add_argument("--live", default=None, metavar="URL",
                   help="also stream this node's signals to a rerun viewer or proxy as they come (rerun+http://HOST:PORT/proxy, "
                   "or [HOST:]PORT); one that goes away costs the node nothing (docs/recording.md#watching-a-run-live)")  # fmt: skip


def recording_arg(args) -> tuple[Path | None, str, str | None] | None:
    """(file or None, recording id, live URL or None) for a node that records or streams live
    (``hil.recording.stream.Recording``'s arguments), else None."""
    live = getattr(args, "live", None)
    if args.recording is None and live is None:
        return None
    if args.recording is not None and args.recording.suffix != ".rrd":
        raise ConfigError("--recording", "file", "a .rrd file", str(args.recording))
    from hil.recording.live import node_url
    from hil.recording.stream import new_recording_id

    live = None if live is None else node_url(live)
    if args.recording is not None:
        args.recording.parent.mkdir(parents=True, exist_ok=True)
    if args.run_id is None:
        args.run_id = new_recording_id()
    return args.recording, args.run_id, live


def check_bus_scenario(scenario: Scenario, codec: RigCodec) -> None:
    """On a bus one control period is one sensor and command cycle: the plant matches commands
    to sensors period by period, and the receivers judge age by the DBC's cycle times. And every
    value the scenario's physics sends must fit the DBC's ranges (``hil.config.ranges``): a brake
    torque beyond them would stop the controller on its first frame."""
    cycle = codec.cycle_time_s("WHEEL_SPEEDS")
    if abs(scenario.control_period_s - cycle) > 1e-9:
        raise ConfigError(scenario.source, "sim.control_period_s", f"the DBC's sensor cycle, {cycle:g} s, for a bus run", scenario.control_period_s)
    check_ranges(codec, scenario)
    check_restbus(scenario.faults, codec, scenario.source)  # [[faults.restbus]] against this run's map


def check_startup_timeout(seconds: float, option: str = "--startup-timeout") -> None:
    if not 0.0 < seconds < math.inf:
        raise ConfigError(option, "seconds", "a number of seconds > 0", seconds)


@contextmanager
def node_bus(args, scenario: Scenario):
    """The codec and an open bus, closed however the node ends."""
    check_startup_timeout(args.startup_timeout)
    from hil.bus.adapters import fd_spec

    codec = load_codec(args.dbc, args.signal_map)
    spec = fd_spec(parse_bus_spec(args.bus), codec)
    check_bus_scenario(scenario, codec)
    bus = open_bus(spec)
    try:
        yield codec, bus
    finally:
        bus.shutdown()

def add_out_arguments(p, *, out_help: str = "run folder to write") -> None:
    p.add_argument("--out", type=Path, required=True, help=out_help)
    p.add_argument("--force", action="store_true",
                   help="use --out even if it holds files hil did not write (only the names a run writes are replaced)")


def prepare_out(args, command: str) -> str:
    """Prepare ``args.out`` for a new run (``--force`` as given); returns the run's id."""
    run_id = new_run_id()
    prepare(args.out, run_id=run_id, command=command, force=getattr(args, "force", False))
    return run_id


def private_netns(args, relay=None) -> int | None:
    """udp_multicast runs in a private network namespace only: None when this process is in one
    (its loopback multicast set up), else the exit status of this same command, run again in a
    new one (``args.argv``: what the command line said, ``hil.cli.main``). ``relay``: a callable
    giving the ``hil.bus.netns.PortForward`` that joins a port here to the new one (a live
    view), made only when there is a new one to make."""
    if not in_private_netns():
        return reexec_in_private_netns(args.argv, relay=None if relay is None else relay())
    setup_loopback_multicast()
    return None


def add_dask_argument(p) -> None:
    p.add_argument("--dask", default=None, metavar="local:N|tcp://HOST:PORT",
                   help="local:N starts N worker processes here (default: the CPU count); "
                   "tcp://HOST:PORT uses a running scheduler")  # fmt: skip
