"""``hil test``: a spec of requirements run on the rig and judged: verdicts, JUnit XML, a report."""

from __future__ import annotations

import argparse
import dataclasses
import shlex
from pathlib import Path

from hil.commands._args import add_bus_argument, add_dask_argument, add_out_arguments, prepare_out, private_netns
from hil.config.spec import MODES, Spec, load_spec
from hil.errors import ConfigError
from hil.kernels.warm import ensure_warm


def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "test",
        parents=[common],
        help="run a test spec: requirements with checks on the rig, verdicts, JUnit XML and a report",
        description="Run every check of SPEC (a TOML file of requirements, docs/acceptance.md) in --mode, judge its "
        "predicates on the run's metrics and time series, and write DIR/verdicts.json, DIR/report.md, "
        "DIR/report.html, a run folder per check under DIR/checks/, and --junit FILE. Exit 0 if every check "
        "passed (or was skipped), 1 if any failed or could not be judged, 2 for a bad spec.",
    )
    p.add_argument("spec", help="the spec's TOML file, or a built-in: acceptance (the rig's own claims)")
    add_out_arguments(p, out_help="folder for the verdicts, the report and each check's run folder")
    p.add_argument("--junit", type=Path, default=None, metavar="FILE", help="also write the verdicts as JUnit XML here")
    p.add_argument("--mode", choices=MODES, default="sil",
                   help="sil (default): every check in one process each, in parallel; lockstep or realtime: each check a "
                        "hil run on --bus")  # fmt: skip
    add_bus_argument(p, "udp_multicast", help="the bus of lockstep and realtime checks")
    p.add_argument("--ecu", choices=("emulated", "external"), default="emulated",
                   help="the brake ECU of checks with brakes = \"ecu\": emulated (default: the rig's own node) or external: "
                        "the one on --bus (a real ECU on can0, or hil brake-ecu --serve), each check a hil run --brakes "
                        "external; lockstep and realtime only")  # fmt: skip
    p.add_argument("--only", default=None, metavar="IDS",
                   help="run only these requirements (comma-separated ids, e.g. REQ-3,REQ-7); the others are left out of "
                        "the verdicts, the report and the JUnit file")  # fmt: skip
    add_dask_argument(p)
    p.set_defaults(func=run)


def only(spec: Spec, ids: str) -> Spec:
    """The spec cut to the requirements ``ids`` names, in the spec's order."""
    wanted = [i.strip() for i in ids.split(",") if i.strip()]
    known = [r.id for r in spec.requirements]
    unknown = [i for i in wanted if i not in known]
    if unknown or not wanted:
        raise ConfigError("--only", "only", f"requirement ids of {spec.source} ({', '.join(known)})", ids)
    return dataclasses.replace(spec, requirements=tuple(r for r in spec.requirements if r.id in wanted))


def run(args: argparse.Namespace) -> int:
    from hil.acceptance.outputs import counts, write_junit, write_report, write_verdicts
    from hil.acceptance.runner import run_spec
    from hil.campaigns.engine import parse_dask
    from hil.progress import Progress

    spec = load_spec(args.spec)  # every check's scenario name, controller and predicate, before anything runs
    if args.only is not None:
        spec = only(spec, args.only)
    parse_dask(args.dask)
    if args.ecu == "external" and args.mode == "sil":
        raise ConfigError("--ecu", "ecu", "--mode lockstep or realtime with --ecu external (an ECU on the bus)", args.mode)
    if args.junit is not None and args.junit.is_dir():
        raise ConfigError("--junit", "file", "a file to write", str(args.junit))
    if args.mode != "sil" and args.bus.startswith("udp_multicast") and (code := private_netns(args)) is not None:
        return code
    ensure_warm()  # a first run on these sources compiles before the checks start, and says so
    run_id = prepare_out(args, shlex.join(["hil", *args.argv]))
    out = Path(args.out)
    n_checks = sum(len(r.checks) for r in spec.requirements)
    bar = Progress(n_checks, f"{spec.name} ({args.mode})", unit="checks") if args.mode != "sil" else None
    try:
        verdicts = run_spec(spec, out, args.mode, bus=args.bus, dask=args.dask, progress=bar.update if bar else None,
                            ecu=args.ecu)  # fmt: skip
    finally:
        if bar:
            bar.close()
    write_verdicts(spec, verdicts, out / "verdicts.json", mode=args.mode, run_id=run_id)
    md, page = write_report(spec, verdicts, out, mode=args.mode, run_id=run_id)
    if args.junit is not None:
        write_junit(spec, verdicts, args.junit, mode=args.mode)
    for v in verdicts:
        print(f"  {v.verdict.upper():7s} {v.name}: {v.failures() or v.text}")
    n = counts(verdicts)
    print(f"{spec.name}: {n['pass']} passed, {n['fail']} failed, {n['error']} errors, {n['skipped']} skipped -> {md}, {page}"
          + (f", {args.junit}" if args.junit else ""))  # fmt: skip
    return 0 if n["fail"] == 0 and n["error"] == 0 else 1
