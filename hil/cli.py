"""``hil``: the rig's command line. One module per subcommand in ``hil/commands``."""

from __future__ import annotations

import argparse
import sys

from hil.errors import HilError


def _commands():
    from hil.commands import (bench, brake_ecu, busload, check, compare, controller, faults, plant, record, review, run,
                              sil, snapshot, sweep, sweep_m)  # fmt: skip

    return [run, sil, compare, sweep, sweep_m, review, snapshot, plant, controller, brake_ecu, record, check, busload, bench, faults]


def build_parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", help="show a traceback on errors")
    parser = argparse.ArgumentParser(
        prog="hil",
        description="Hardware-in-the-loop CAN test rig for aircraft runway-deceleration lateral control "
        "(Dai et al., Aerospace Science and Technology 95, 2019).",
        parents=[common],
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for mod in _commands():
        mod.add_subparser(sub, common)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except HilError as exc:
        if args.debug:
            raise
        print(f"hil {args.command}: error: {exc}", file=sys.stderr)
        return getattr(exc, "exit_code", 2)  # 2: bad input; a run that ran and failed says its own
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
