"""``hil sweep``: a campaign (grid x Monte-Carlo x controllers) on dask.distributed, resumable."""

from __future__ import annotations

import argparse
import shlex
import signal
import sys
from pathlib import Path

from hil.artefacts.folder import check_writable
from hil.commands._args import add_dask_argument, add_out_arguments
from hil.config.campaign import load_campaign
from hil.errors import ConfigError


def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "sweep",
        parents=[common],
        help="run a campaign of SIL cases (grid x Monte-Carlo x controllers) on dask",
        description="Expand CAMPAIGN (a TOML file, or a builtin such as 'example') into cases, run "
        "those not yet in DIR/cases/ on dask.distributed, and write DIR/results.parquet, "
        "DIR/results.csv, DIR/summary.md and heat maps. Re-running on the same DIR resumes.",
    )
    p.add_argument("campaign", help="campaign TOML file or builtin name")
    add_out_arguments(p, out_help="campaign folder (resumed if it holds the same campaign)")
    p.add_argument("--oracle", action="store_true",
                   help="also solve hil oracle at every point (one more case a point, reused on resume): each "
                        "controller's gap to the physical limit, and why no controller keeps a point (docs/oracle.md)")  # fmt: skip
    p.add_argument("--oracle-max-iter", type=int, default=None, metavar="N",
                   help="with --oracle: IPOPT's iteration limit a point (default: 150)")
    add_dask_argument(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hil.campaigns.engine import parse_dask
    from hil.campaigns.grid import CASES, dominance, open_campaign_folder, run_campaign, write_outputs

    parse_dask(args.dask)  # a bad spec is refused before the campaign is expanded
    campaign = load_campaign(args.campaign)  # every case's scenario validated before anything runs
    if args.oracle_max_iter is not None and not args.oracle:
        raise ConfigError("--oracle-max-iter", "oracle_max_iter", "--oracle with it", args.oracle_max_iter)
    if args.oracle:
        from hil.campaigns.limit import MAX_ITER, with_oracle

        n = MAX_ITER if args.oracle_max_iter is None else args.oracle_max_iter
        if n < 1:
            raise ConfigError("--oracle-max-iter", "oracle_max_iter", "a whole number >= 1", n)
        campaign = with_oracle(campaign, n)
    out = check_writable(Path(args.out))
    from hil.kernels.warm import ensure_warm

    ensure_warm()  # a first run on these sources compiles before the workers start, and says so
    resumed = open_campaign_folder(out, campaign, force=args.force, command=shlex.join(["hil", *args.argv]))

    def stop(signum, frame):  # SIGTERM as Ctrl-C: the engine's workers are shut down on the way out
        raise KeyboardInterrupt(signum)

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        report = run_campaign(campaign, out, dask=args.dask)
    except KeyboardInterrupt as exc:
        signum = exc.args[0] if exc.args else signal.SIGINT
        done = sum(1 for c in campaign.cases if (out / CASES / f"{c.case_id}.json").exists())
        print(f"hil sweep: stopped by {signal.Signals(signum).name} with {done} of {len(campaign.cases)} cases on "
              f"disk in {out / CASES}; the same command resumes from there", file=sys.stderr)  # fmt: skip
        return 128 + signum
    finally:
        signal.signal(signal.SIGTERM, previous)
    paths = write_outputs(campaign, report, out)
    how = "resumed" if resumed else "new"
    print(f"{campaign.name}: {report.total} cases ({how}): ran {report.ran}, reused {report.reused}, "
          f"errors {report.errors} -> {out}")  # fmt: skip
    for name, path in paths.items():
        print(f"{name}: {path}")
    d = dominance([r for r in report.rows if r["controller"] != "oracle"])
    if d is not None:  # the envelope's check of mpc against the others (summary.md lists the points)
        verb = "point breaks" if d.broken == 1 else "points break"
        print(f"mpc against the others: {d.broken} {verb} a rule (rule 1: {len(d.lost)} lost where another "
              f"kept the runway; rule 2: {d.all_kept - len(d.worse)}/{d.all_kept} within {d.margin_m:g} m of the best)")  # fmt: skip
    return 0
