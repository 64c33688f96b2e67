"""``hil plant``: the aircraft as a bus node."""

from __future__ import annotations

from hil.commands._args import add_node_arguments, node_bus, recording_arg
from hil.config.scenario import load_scenario
from hil.nodes.node import PEER_LOST_EXIT
from hil.nodes.plant_node import PlantNode


def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "plant",
        parents=[common],
        help="run the plant node: publishes sensor frames, applies commands",
        description="Integrate the aircraft, publish WHEEL_SPEEDS, INERTIAL, RUNWAY_POSITION and "
        "PLANT_STATUS at their DBC cycle times, apply RUDDER_CMD and the brake torques (its own brake "
        "model, or BRAKE_STATUS of a brake ECU). Writes metrics.json, timeseries.csv and "
        "nodes/plant.json into --out, and announces the end of the run in PLANT_STATUS.",
    )
    add_node_arguments(p, out_help="run folder to write")
    p.add_argument("--brakes", choices=("internal", "ecu"), default="internal",
                   help="internal: the plant's own hydraulics track BRAKE_TORQUE_CMD; ecu: apply BRAKE_STATUS (default: internal)")  # fmt: skip
    p.add_argument("--restbus", action="store_true", help="wait at the start barrier for the restbus node too (hil run passes it)")
    p.add_argument("--duration", type=float, default=None, help="end after this many simulated seconds (default: the scenario's max_time_s)")
    p.set_defaults(func=run)


def run(args) -> int:
    scenario = load_scenario(args.scenario)
    with node_bus(args, scenario) as (codec, bus):
        node = PlantNode(scenario, bus, codec, brakes=args.brakes, out_dir=args.out, duration_s=args.duration,
                         startup_timeout_s=args.startup_timeout, recording=recording_arg(args), restbus=args.restbus)  # fmt: skip
        node.node.run_id = args.run_id
        node.node.install_signal_handlers()
        node.node.announce_ready()
        reason = node.run_lockstep() if args.mode == "lockstep" else node.run_realtime()
    if reason != "aborted":
        return 0
    return 1 if node.node.stopping else PEER_LOST_EXIT
