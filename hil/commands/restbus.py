"""``hil restbus``: the rest of the aircraft's bus around the brake ECU, as a bus node."""

from __future__ import annotations

from hil.commands._args import add_node_arguments, node_bus
from hil.config.scenario import load_scenario
from hil.errors import ConfigError
from hil.nodes.restbus_node import RestbusNode


def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "restbus",
        parents=[common],
        help="run the restbus node: the aircraft's other computers as the supplier's DBC gives them",
        description="Send every message of the signal map's [restbus] (what the ECU under test receives and no rig "
        "node sends: weight on wheels, air data, the autobrake selection...) at its cycle time, with its counter and "
        "CRC, and the scenario's [[faults.restbus]], on the wall clock (--mode realtime). hil run starts it where the "
        "map has a [restbus]; in lockstep the plant sends the restbus itself (docs/bench.md).",
    )
    add_node_arguments(p, out_help="folder for nodes/rest.json")
    p.set_defaults(mode="realtime")  # the aircraft's bus keeps the wall clock
    p.set_defaults(func=run)


def run(args) -> int:
    if args.mode != "realtime":
        raise ConfigError("hil restbus", "--mode", "realtime: in lockstep the plant sends the restbus itself, before each "
                          "period's sensor frames (hil run --mode lockstep does)", args.mode)  # fmt: skip
    scenario = load_scenario(args.scenario)
    with node_bus(args, scenario) as (codec, bus):
        if not codec.restbus_names():
            raise ConfigError(str(args.signal_map or "--signal-map"), "restbus", "a signal map with a [restbus] that sends "
                              "something (docs/bench.md, the restbus)", "none")  # fmt: skip
        node = RestbusNode(scenario, bus, codec, out_dir=args.out)
        node.node.run_id = args.run_id
        node.node.install_signal_handlers()
        node.node.announce_ready()
        return node.run()
