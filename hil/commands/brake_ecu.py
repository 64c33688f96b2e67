"""``hil brake-ecu``: the emulated brake ECU as a bus node."""

from __future__ import annotations

from hil.commands._args import add_node_arguments, node_bus, recording_arg
from hil.config.scenario import load_scenario
from hil.errors import ConfigError
from hil.nodes.ecu_node import BrakeEcuNode


def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "brake-ecu",
        parents=[common],
        help="run the emulated brake ECU node (what a real brake ECU replaces)",
        description="Track BRAKE_TORQUE_CMD with hydraulic lag and limits, run anti-skid on wheel "
        "slip, report BRAKE_STATUS. Holds symmetric braking and reports CMD_TIMEOUT when commands stop.",
    )
    add_node_arguments(p, out_help="folder for nodes/becu.json")
    p.add_argument("--serve", action="store_true",
                   help="stay on after a run and serve the next, until SIGTERM or Ctrl-C: the stand-in for a bench ECU "
                        "that hil run --brakes external (and hil test --ecu external) meets on the bus")  # fmt: skip
    p.add_argument("--linger", type=float, default=0.0, metavar="S",
                   help="after the run's end, go on answering a diagnostic tester for up to S seconds, or until SIGTERM "
                        "(hil run --diag passes it, to read the DTCs before it stops the ECU)")  # fmt: skip
    p.set_defaults(func=run)


def run(args) -> int:
    for option, value in (("--recording", args.recording), ("--live", args.live)):
        if args.serve and value is not None:  # one recording id cannot hold many runs' times
            raise ConfigError(option, option.lstrip("-"), f"no {option} with --serve (one recording cannot hold many runs' times)",
                              str(value))  # fmt: skip
    if not 0.0 <= args.linger <= 600.0:
        raise ConfigError("--linger", "linger", "seconds in [0, 600]", args.linger)
    scenario = load_scenario(args.scenario)
    with node_bus(args, scenario) as (codec, bus):
        node = BrakeEcuNode(scenario, bus, codec, realtime=args.mode == "realtime", out_dir=args.out,
                            startup_timeout_s=args.startup_timeout, recording=recording_arg(args), linger_s=args.linger)  # fmt: skip
        node.node.run_id = args.run_id
        node.node.install_signal_handlers()
        node.node.announce_ready()
        return node.run(serve=args.serve)
