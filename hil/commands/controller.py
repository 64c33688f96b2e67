"""``hil controller``: a controller as a bus node."""

from __future__ import annotations

from hil.commands._args import add_controller_argument, add_node_arguments, controller_arg, node_bus, recording_arg
from hil.config.scenario import load_scenario
from hil.nodes.controller_node import ControllerNode


def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "controller",
        parents=[common],
        help="run a controller node: consumes sensor frames, emits commands",
        description="Estimator, controller and braking function: answer each period's sensor "
        "frames with RUDDER_CMD and BRAKE_TORQUE_CMD (same alive counter), and CTRL_STATUS every "
        "100 ms. Goes to the safe state when sensor frames are stale or invalid. The scenario gives "
        "the aircraft design model, target deceleration and the runway's adhesion.",
    )
    add_node_arguments(p, out_help="folder for nodes/ctrl.json (frame counts, solve times)")
    add_controller_argument(p, "mpc")
    p.set_defaults(func=run)


def run(args) -> int:
    controller_arg(args)
    scenario = load_scenario(args.scenario)
    with node_bus(args, scenario) as (codec, bus):
        node = ControllerNode(scenario, args.controller, bus, codec, realtime=args.mode == "realtime", out_dir=args.out,
                              startup_timeout_s=args.startup_timeout, recording=recording_arg(args))  # fmt: skip
        node.node.run_id = args.run_id
        node.node.install_signal_handlers()
        node.node.announce_ready()
        return node.run()
