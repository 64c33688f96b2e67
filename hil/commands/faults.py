"""``hil faults``: the fault campaign (``hil.campaigns.faultcases``; its judges,
``hil.campaigns.fault_judges``). Writes DIR/faults.json, DIR/faults.md and each case's run
folder DIR/CASE; runs in a private network namespace, re-executed under ``unshare -n`` as
``hil run`` is."""

from __future__ import annotations

import time
from pathlib import Path

from hil.campaigns.faultcases import case_names, markdown, run_fault_campaign
from hil.commands._args import add_controller_argument, controller_arg, private_netns
from hil.errors import ConfigError


def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "faults",
        parents=[common],
        help="run the fault campaign: injected faults, killed nodes, a babbling node; a table of what was detected",
        description="Run each fault case as a real hil run (udp_multicast in a private network namespace) and "
        "write DIR/faults.json, DIR/faults.md and each case's run folder under DIR. Exit 0 if every case met its "
        "expectation, else 1.",
    )
    p.add_argument("--out", type=Path, required=True, help="campaign folder to write")
    p.add_argument("--cases", default="all", help=f"comma-separated case names, or all: {', '.join(case_names())}")
    add_controller_argument(p, "mpc")
    p.add_argument("--scenario", default="paper-0.9-0.3", help="built-in scenario the cases start from (default: paper-0.9-0.3)")
    p.set_defaults(func=run)


def run(args) -> int:
    names = case_names()
    chosen = names if args.cases == "all" else [n.strip() for n in args.cases.split(",") if n.strip()]
    bad = [n for n in chosen if n not in names]
    if bad or not chosen:
        raise ConfigError("--cases", "case", f"all or names among {', '.join(names)}", args.cases)
    from hil.config.scenario import builtin_names

    if args.scenario not in builtin_names():
        raise ConfigError("--scenario", "scenario", f"a built-in scenario ({', '.join(builtin_names())})", args.scenario)
    controller_arg(args)
    if (code := private_netns(args)) is not None:
        return code
    from hil.kernels.warm import ensure_warm

    ensure_warm()  # a first run on these sources compiles before the first case, and says so
    t0 = time.monotonic()
    rows = run_fault_campaign(args.out, chosen, args.controller, args.scenario)
    print(markdown(rows))
    passed = sum(r["passed"] for r in rows)
    print(f"{passed}/{len(rows)} cases met their expectation in {time.monotonic() - t0:.0f} s -> "
          f"{args.out / 'faults.json'}, {args.out / 'faults.md'}")  # fmt: skip
    return 0 if passed == len(rows) else 1
