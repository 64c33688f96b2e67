"""``hil results``: docs/measured.md assembled from the runs' own artefacts
(``hil.artefacts.results_page``): any of ``hil compare`` folders (one or more), a ``hil sweep
envelope`` folder and a ``hil bench --json`` file, at least one; stamped with the commit, the
date and the files read, headed by the command that regenerates it. docs/results.md, the written
analysis, is not touched."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "results",
        parents=[common],
        help="assemble docs/measured.md from hil compare folders, a hil sweep envelope folder and/or a hil bench --json file",
        description="Write the page of measured figures from what the runs wrote, whichever of these are given "
        "(at least one): DIR/compare.md of a hil compare run (--compare, repeatable: a section each, in the "
        "order given), DIR/summary.md (and its heat maps) of a hil sweep envelope run, and a hil bench --json "
        "file. The page states the command that regenerates it (the command each run folder recorded, then "
        "this one), the git commit (git rev-parse --short HEAD, or 'unknown'), today's date and the files read. "
        "Nothing is run. Without --out the page goes to stdout.",
    )
    p.add_argument("--compare", type=Path, action="append", default=[], metavar="DIR",
                   help="a hil compare output folder (its compare.md); give it again for another")  # fmt: skip
    p.add_argument("--envelope", type=Path, default=None, metavar="DIR",
                   help="a hil sweep envelope output folder (its summary.md, exit_share.png, max_abs_lateral.png)")  # fmt: skip
    p.add_argument("--bench", type=Path, default=None, metavar="FILE", help="a hil bench --json file")
    p.add_argument("--out", type=Path, default=None, metavar="FILE",
                   help="write the page here (e.g. docs/measured.md) and copy the envelope's heat maps beside it")  # fmt: skip
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hil.artefacts.results_page import copy_figures, results_page

    page = results_page(args.compare, args.envelope, args.bench, out=args.out)
    if args.out is None:
        print(page, end="")
        return 0
    from hil.artefacts.folder import write_text

    write_text(page, args.out)
    figures = copy_figures(args.envelope, args.out.parent) if args.envelope is not None else []
    print(f"page: {args.out}" + "".join(f"\nfigure: {f}" for f in figures))
    return 0
