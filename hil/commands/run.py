"""``hil run``: the rig itself: plant, controller, (brake ECU) and recorder as processes on a bus."""

from __future__ import annotations

import json
import math
import os
import shlex
import sys
from pathlib import Path

from hil.artefacts.folder import WIRE_DBC, check_writable, held_lock, new_run_id, prepare
from hil.bus.adapters import fd_spec
from hil.bus.codec import load_codec
from hil.bus.dbc import DEFAULT_DBC
from hil.bus.netns import ENV_MARKER
from hil.bus.transport import parse_bus_spec
from hil.commands._args import (MODES, add_bus_argument, add_controller_argument, add_out_arguments, check_bus_scenario, check_startup_timeout,
                               controller_arg, private_netns)  # fmt: skip
from hil.commands.sil import BRAKES_SAID, print_headline
from hil.config.fault_plan import check_brakes, check_mode
from hil.config.restbus_dbc import map_text, parse_restbus, write_map
from hil.config.scenario import load_scenario
from hil.errors import ConfigError
from hil.kernels.warm import ensure_warm
from hil.nodes.launcher import EXTERNAL, NODES, SILENT_S, RunFailed, RunPlan, launch
from hil.nodes.node import STARTUP_TIMEOUT_S
from hil.recording.live import Endpoint, announce, check_free, parse_endpoint



def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "run",
        parents=[common],
        help="run the rig: plant, controller, brake ECU and recorder as processes on a CAN bus",
        description="Start the nodes as processes on --bus, wait for the run to end, and write into "
        "--out: metrics.json (as hil sil), plot.png, timing.json (frames sent/received/rejected per message, "
        "period jitter, sensor-to-command latency, deadline misses), bus.log (candump format), "
        "timeseries.csv, nodes/*.json and logs/*.log. On udp_multicast the run happens inside a "
        "private network namespace with only loopback (unshare -n as root, unshare -rn as an ordinary user).",
    )
    p.add_argument("--scenario", default="paper-0.9-0.3", help="built-in scenario name or TOML file (default: paper-0.9-0.3)")
    add_controller_argument(p, "mpc", external=True)
    add_bus_argument(p, help="the bus the nodes meet on (auto: vcan0 if up, else udp_multicast)")
    p.add_argument("--mode", choices=MODES, default="lockstep", help="lockstep (deterministic, default) or realtime (wall clock)")
    p.add_argument("--brakes", choices=("internal", "ecu", EXTERNAL), default="ecu",
                   help="ecu: emulated brake ECU node (default); internal: the plant's own brake model; external: no ECU "
                        "node, the plant waits at the start barrier for the brake ECU on the bus (a real one on can0, or "
                        "hil brake-ecu --serve started apart)")  # fmt: skip
    p.add_argument("--duration", type=float, default=None, help="end after this many simulated seconds")
    p.add_argument("--dbc", type=Path, default=DEFAULT_DBC,
                   help="the interface control document (default: the rig's dbc/aog.dbc, shipped with the package)")  # fmt: skip
    p.add_argument("--signal-map", type=Path, default=None, metavar="FILE",
                   help="TOML map of the rig's messages onto another DBC, passed to every node (docs/bus.md: signal maps)")  # fmt: skip
    p.add_argument("--live", nargs="?", const="", default=None, metavar="[HOST:]PORT",
                   help="watch the run as it goes: serve a live rerun view (default 127.0.0.1:9877, loopback only) and say "
                   "the viewer's command, rerun --connect rerun+http://127.0.0.1:9877/proxy; a viewer opened late sees the run "
                   "from its start; the recording files are written as ever (docs/recording.md#watching-a-run-live)")  # fmt: skip
    add_out_arguments(p)
    p.add_argument("--verbose", action="store_true",
                   help="also show what each node writes to its log (a plugin's print too) as it comes, behind the "
                        "node's name; the logs in --out/logs/ keep it either way")  # fmt: skip
    p.add_argument("--diag", choices=("read", "read-clear"), default=None,
                   help="at the run's end, read the brake ECU's DTCs over UDS (the rig's own ECU, or an external one) "
                        "into dtcs.json; read-clear then clears them and reads again (docs/ecu.md#diagnostics-dtcs-over-uds)")  # fmt: skip
    p.add_argument("--restbus", default="on", metavar="on|off|DBC[:NODE]",
                   help="on (default): where the signal map has a [restbus], the rig sends the rest of the ECU's bus "
                        "(weight on wheels, air data, autobrake...); off: none, as a bench without it; DBC[:NODE]: without "
                        "a map, every message of the aircraft's DBC that NODE (the ECU under test, default BECU) receives "
                        "and no rig node sends, on the rig's own ICD (the run writes restbus_map.toml; docs/bench.md)")  # fmt: skip
    p.add_argument("--no-plot", action="store_true",
                   help="skip plot.png (faster: on a slow PC the plot is the longest of the files written at the end)")  # fmt: skip
    p.add_argument("--startup-timeout", type=float, default=STARTUP_TIMEOUT_S, metavar="S",
                   help=f"how long the nodes wait for each other at the start barrier before the run is abandoned, naming who "
                   f"is missing (default: {STARTUP_TIMEOUT_S:.0f} s; run-time time-outs start after it)")  # fmt: skip
    p.add_argument("--silent-after", type=float, default=SILENT_S, metavar="S",
                   help=f"a node whose loop has not turned for S seconds of the run is named silent and the run stopped "
                   f"(default: {SILENT_S:g} s; raise it on an emulated or very slow CPU, where a loop can stall that long)")  # fmt: skip
    p.add_argument("--start-delay", action="append", default=[], metavar="NODE=S",
                   help=f"start NODE ({', '.join(NODES)}) S seconds after the others, to rehearse a slow machine; repeatable")  # fmt: skip
    p.epilog = ("exit status: 0 the run completed; 1 it did not (a node lost or silent, the plant aborted, a file the "
                "disk refused: metrics.json says status and why, where it could be written); 2 bad input or --out held "
                "by another run, before anything ran; 128+N stopped by signal N (130 Ctrl-C, 143 SIGTERM), the nodes "
                "stopped in order and the folder complete")
    p.set_defaults(func=run)


def run(args) -> int:
    name = args.controller if args.controller == EXTERNAL else controller_arg(args).name
    # a bad scenario, DBC or run folder fails here, before any process starts
    delays = parse_start_delays(args.start_delay)
    check_startup_timeout(args.startup_timeout)
    check_startup_timeout(args.silent_after, "--silent-after")
    check_duration(args.duration)
    check_writable(args.out)
    if args.diag and args.brakes == "internal":
        raise ConfigError("--diag", "diag", "--brakes ecu or external: the DTCs are the brake ECU's", f"--brakes {args.brakes}")
    scenario = load_scenario(args.scenario)
    restbus_text = _restbus_map(args)
    codec = load_codec(args.dbc, args.signal_map)
    check_bus_scenario(scenario, codec)
    check_mode(scenario.faults, args.mode, scenario.source)  # faults a lockstep run cannot take
    check_brakes(scenario.faults, args.brakes, scenario.source)  # a brake failure needs the emulated ECU
    spec = fd_spec(parse_bus_spec(args.bus), codec)  # every node opens the bus for CAN FD if the codec has any
    if spec.interface == "virtual":
        raise ConfigError("--bus", "bus", "a bus between processes (socketcan:..., udp_multicast, auto); virtual is in-process only", args.bus)
    live = None if args.live is None else parse_endpoint(args.live)
    if live is not None and not os.environ.get(ENV_MARKER):
        check_free(live)
    if spec.interface == "udp_multicast":
        if (code := private_netns(args, relay=None if live is None else lambda: relay_live(live))) is not None:
            return code
        if live is not None:  # the hil run outside listens where asked, and forwards into here
            live = Endpoint("127.0.0.1", live.port, relayed=True)
    bus = str(spec)  # resolved (auto, context:, -i/-c): every node opens this very bus
    if args.controller == EXTERNAL:
        print(f"hil run: --controller external: no controller node; the plant waits {args.startup_timeout:g} s at the start "
              f"barrier for yours on {bus} (docs/controllers.md#an-outside-controller)", file=sys.stderr, flush=True)  # fmt: skip
    if args.brakes == EXTERNAL:
        print(f"hil run: --brakes external: no brake ECU node; the plant waits {args.startup_timeout:g} s at the start "
              f"barrier for the ECU's BRAKE_STATUS on {bus} (docs/acceptance.md#against-a-brake-ecu-on-the-bus)",
              file=sys.stderr, flush=True)  # fmt: skip
    ensure_warm()  # a first run on these sources compiles before its nodes start, and says so
    run_id = new_run_id()
    prepare(args.out, run_id=run_id, command=shlex.join(["hil", *args.argv]), force=args.force)
    if restbus_text is not None:  # the nodes read the run's own copy: the folder says what it ran on
        args.signal_map = write_map(restbus_text, args.out)
    plan = RunPlan(args.scenario, args.controller, bus, args.mode, args.brakes, args.out, args.dbc, args.duration,
                   startup_timeout_s=args.startup_timeout, start_delays=delays, signal_map=args.signal_map,
                   run_id=run_id, lock_fd=held_lock(args.out), live=live, plot=not args.no_plot, silent_s=args.silent_after,
                   controller_name=name, verbose=args.verbose, diag=args.diag or "",
                   restbus=args.restbus != "off" and bool(codec.restbus_names()))  # fmt: skip
    try:
        result = launch(plan)
    except RunFailed as failed:
        report(args, bus, failed.result)
        raise
    report(args, bus, result)
    return 0


def _restbus_map(args) -> str | None:
    """``--restbus DBC[:NODE]``: the map it stands for (``hil.config.restbus_dbc``), checked now
    through a copy of it outside the run folder, which is not yet this run's; None for on/off."""
    import tempfile

    given = parse_restbus(args.restbus)
    if given is None:
        return None
    if args.signal_map is not None:
        raise ConfigError("--restbus", "DBC", "on or off with --signal-map (its [restbus] says what is sent)", args.restbus)
    text = map_text(*given)
    args.restbus_check = tempfile.TemporaryDirectory(prefix="hil-restbus-")  # lives as long as args
    args.signal_map = write_map(text, Path(args.restbus_check.name))
    return text


def _restbus_lines(args, out: Path) -> None:
    """Under a map with a [restbus]: what the restbus sent, and whether the brake ECU had to do
    without it (its degraded mode, and what it lacked), from the nodes' own files."""
    def read(name: str) -> dict:
        try:
            return json.loads((out / "nodes" / name).read_text())
        except (OSError, ValueError):
            return {}

    rest, becu = read("rest.json"), read("becu.json")
    if rest:
        cycles = ", ".join(f"{n} {c['cycle_ms']:g} ms" if "cycle_ms" in c else f"{n} on change"
                           for n, c in rest.get("restbus", {}).items())  # fmt: skip
        unsent = ", ".join(f"{n} ({k})" for n, k in rest.get("not_sent", {}).items())
        print(f"  {'restbus':22s} {sum(rest.get('sent', {}).values())} frames: {cycles}" + (f"; not sent: {unsent}" if unsent else ""))
    elif args.signal_map is not None and args.restbus == "off":
        print(f"  {'restbus':22s} off (--restbus off): the brake ECU hears only the rig's messages")
    if becu.get("degraded_periods"):
        lacking = ", ".join(f"{m} {n}" for m, n in becu.get("aircraft_data_lacking", {}).items())
        print(f"  {'BRAKE ECU DEGRADED':22s} {becu['degraded_periods']} of {becu.get('periods')} periods: symmetric braking, "
              f"DTC C1016; periods lacking {lacking}")  # fmt: skip


def report(args, bus: str, result: dict) -> None:
    """What a run gave, on stdout, also for a run that did not complete."""
    m, t = result["metrics"], result["timing"]
    print(f"{m.get('scenario', args.scenario)} / {m.get('controller', args.controller)} on {bus}, {args.mode}, brakes "
          f"{args.brakes}: {m.get('end_reason', 'no result')} -> {args.out}  [status {m['status']}]")  # fmt: skip
    print(f"  {'brakes':22s} {BRAKES_SAID.get(args.brakes, args.brakes)}")
    if "left_runway" in m:
        print_headline(m)
    lat = t.get("sensor_to_command_latency", {})
    if lat.get("n"):
        print(f"  {'latency p50/p99/max':22s} {lat['p50_ms']:.3f} / {lat['p99_ms']:.3f} / {lat['max_ms']:.3f} ms (sensor to command)")
    misses = t.get("plant_deadline_misses") if args.mode == "realtime" else "n/a in lockstep"
    print(f"  {'deadline misses':22s} {misses}")
    if args.mode == "realtime" and t.get("plant_realtime_priority") is False:
        print(f"  {'real-time priority':22s} none: SCHED_FIFO needs root (CAP_SYS_NICE); the deadlines above are the "
              "default scheduler's")  # fmt: skip
    _restbus_lines(args, Path(args.out))
    rejected = {n: r for n, e in t["per_message"].items() for r in [e["rejected"]] if any(r.values())}
    print(f"  {'rejected frames':22s} {rejected or 'none'}")
    saturated = {f"{n}: {sig}": c for n, h in t.get("bus_health", {}).items() for sig, c in (h.get("saturated") or {}).items()}
    if saturated:
        print(f"  {'saturated values':22s} {saturated} (frames sent with a value at its DBC range)")
    limited = m.get("commands_limited") or {}
    if limited:
        print(f"  {'commands limited':22s} {limited} (periods sent clamped to the aircraft's limits, COMMAND_LIMITED)")
    foreign = {n: h["foreign_senders"] for n, h in t.get("bus_health", {}).items() if h.get("foreign_senders")}
    if foreign:
        print(f"  {'FOREIGN SENDERS':22s} {foreign} (another node sends on a rig id)")
    out = Path(args.out)
    for name in ("metrics.json", "timing.json", "bus.log", "bus.mf4", WIRE_DBC, "timeseries.csv", "timeseries.parquet",
                 "plot.png"):  # fmt: skip
        if (out / name).exists():
            print(f"  {name:22s} {out / name}" + ("  (ASAM MDF 4, the DBC embedded)" if name == "bus.mf4" else ""))
    verified = "verified by rerun rrd verify" if result.get("recording_verified") else "NOT verified"
    print(f"  {'recording.rrd':22s} {result['recording']} ({verified}; hil review / hil snapshot {args.out})")
    for sub, what in (("nodes", "each node's own figures"), ("recordings", "each node's recording, merged above"),
                      ("logs", "each node's log")):  # fmt: skip
        names = sorted(p.name for p in (out / sub).iterdir() if p.is_file()) if (out / sub).is_dir() else []
        if names:
            print(f"  {sub + '/':22s} {out / sub}: {', '.join(names)} ({what})")




def relay_live(live: Endpoint):
    """The host's end of a live view whose run is in a private network namespace."""
    from hil.bus.netns import PortForward

    relay = PortForward(live.host, live.port)
    announce(live)
    return relay


def parse_start_delays(items: list[str]) -> tuple[tuple[str, float], ...]:
    delays = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            seconds = float(value)
        except ValueError:
            seconds = math.nan
        if not sep or name not in NODES or not 0.0 <= seconds < math.inf:
            raise ConfigError("--start-delay", "NODE=S", f"NODE one of {', '.join(NODES)} and S seconds >= 0", item)
        delays[name] = seconds
    return tuple(delays.items())


def check_duration(seconds: float | None, option: str = "--duration") -> None:
    if seconds is not None and not 0.0 < seconds < math.inf:
        raise ConfigError(option, "seconds", "a number of simulated seconds > 0", seconds)
