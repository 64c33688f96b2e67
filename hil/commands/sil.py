"""``hil sil``: one closed loop in one process, no bus, as fast as the machine goes."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from hil.artefacts.folder import check_writable
from hil.bus.codec import load_codec
from hil.bus.dbc import DEFAULT_DBC
from hil.commands._args import add_controller_argument, add_out_arguments, controller_arg, prepare_out
from hil.config.fault_plan import check_brakes
from hil.config.ranges import check_ranges
from hil.config.scenario import builtin_names, load_scenario
from hil.kernels.warm import ensure_warm
from hil.progress import Progress
from hil.plugins import build_controller
from hil.sil.loop import controller_context, run_sil
from hil.sil.outputs import write_run
from hil.artefacts.names import RunStatus

HEADLINE = ("left_runway", "exit_distance_m", "max_abs_lateral_m", "max_abs_heading_deg", "max_abs_rudder_deg",
            "min_tlc_s", "stop_distance_m", "mean_decel_mps2", "realtime_factor")  # fmt: skip


def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "sil",
        parents=[common],
        help="run a scenario in one process (software in the loop)",
        description="Run plant and controller in one process until the aircraft stops, leaves the "
        "runway by more than a runway width, passes the runway end, or max_time_s. Writes "
        "metrics.json, timeseries.csv and plot.png into --out.",
        epilog=f"built-in scenarios: {', '.join(builtin_names())}",
    )
    p.add_argument("--scenario", required=True, help="a built-in scenario name or a TOML file")
    add_controller_argument(p, "none")
    add_out_arguments(p, out_help="run folder to write (created if missing)")
    p.add_argument("--no-plot", action="store_true", help="skip plot.png (faster)")
    p.add_argument("--brakes", choices=("internal", "ecu"), default="internal",
                   help="internal: the plant's own brake model (default); ecu: the emulated brake ECU in the loop, "
                        "as hil run --brakes ecu")  # fmt: skip
    p.add_argument("--dbc", type=Path, default=DEFAULT_DBC,
                   help="the rig's DBC whose scaling quantises every value (default: the rig's dbc/aog.dbc, shipped with the package)")  # fmt: skip
    p.add_argument("--signal-map", type=Path, default=None, metavar="FILE",
                   help="TOML map of the rig's messages onto another DBC (docs/bus.md: signal maps); quantise by that DBC's scaling")  # fmt: skip
    p.set_defaults(func=run)


# which brakes ran, in a summary's words: the two commands' defaults differ (SIL: the
# controller's torques as they are; the rig: its brake ECU node), and each says how to get the other's
BRAKES_SAID = {
    "internal": "internal: the torques applied as commanded (hil sil's default; hil run --brakes internal for the same)",
    "ecu": "ecu: the emulated brake ECU between command and wheels (hil run's default; hil sil --brakes ecu for the same)",
    "external": "external: a brake ECU on the bus, started apart (hil brake-ecu --serve, or a real one)",
}


def print_headline(metrics: dict, stream=sys.stdout) -> None:
    for key in HEADLINE:
        v = metrics.get(key)
        print(f"  {key:22s} {v:.3f}" if isinstance(v, float) else f"  {key:22s} {v}", file=stream)


def run(args: argparse.Namespace) -> int:
    ctrl = controller_arg(args, bus=False)
    check_writable(args.out)
    scenario = load_scenario(args.scenario)
    codec = load_codec(args.dbc, args.signal_map)
    check_brakes(scenario.faults, args.brakes, scenario.source)  # before the folder: a brake failure needs --brakes ecu
    if not ctrl.builtin:
        build_controller(ctrl.spec, controller_context(scenario))  # a plugin that cannot be built: before the folder
    check_ranges(codec, scenario)  # a DBC too narrow for this scenario's physics is named, not run wrongly
    ensure_warm()  # a first run on these sources compiles before it starts, and says so
    run_id = prepare_out(args, shlex.join(["hil", *args.argv]))
    # a stop takes v0 / decel (the run may end sooner, off the runway)
    expected = min(scenario.max_time_s, scenario.plant.initial_speed_mps / scenario.target_decel_mps2)
    bar = Progress(expected, f"{scenario.name} / {ctrl.name}", unit="s simulated")
    try:
        result = run_sil(scenario, args.controller, codec=codec, brakes=args.brakes, diagnostics=True, progress=bar.update)
    finally:
        bar.close()
    files = write_run(result, args.out, run_id=run_id, plot=not args.no_plot)
    print(f"{scenario.name} / {ctrl.name}: {result.end_reason} -> {args.out}")
    print(f"  {'brakes':22s} {BRAKES_SAID[args.brakes]}")
    print_headline(result.metrics)
    if result.metrics.get("commands_limited"):
        print(f"  {'commands limited':22s} {result.metrics['commands_limited']} (periods sent clamped to the aircraft's limits)")
    for kind, path in files.items():
        print(f"  {kind:22s} {path}")
    if result.metrics["status"] != RunStatus.COMPLETED:
        print(f"hil sil: {result.metrics['status']}: {result.metrics['status_reason']}", file=sys.stderr)
        return 1
    return 0
