"""``hil export RUN``: a run folder's files in the field's formats, made again from what the run
left: ``bus.mf4`` (ASAM MDF 4, the DBC embedded) from ``bus.log`` and ``timeseries.parquet`` from
``timeseries.csv``. For a run that was killed before it wrote them, or one made by an older rig."""

from __future__ import annotations

import argparse
from pathlib import Path

from hil.artefacts.folder import WIRE_DBC
from hil.bus.dbc import DEFAULT_DBC
from hil.errors import ConfigError


def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "export",
        parents=[common],
        help="remake a run folder's bus.mf4 (from bus.log) and timeseries.parquet (from timeseries.csv)",
        description="Write RUN/bus.mf4 from the frames of RUN/bus.log (up to a last line cut short by a kill) "
        "with --dbc embedded, and RUN/timeseries.parquet from RUN/timeseries.csv. Without --mf4 or --parquet, "
        "both (each where its source exists). A folder a run is still writing is refused.",
    )
    p.add_argument("run", type=Path, metavar="RUN", help="a run folder (hil run's --out)")
    p.add_argument("--mf4", action="store_true", help="bus.mf4 from bus.log")
    p.add_argument("--parquet", action="store_true", help="timeseries.parquet from timeseries.csv")
    p.add_argument("--dbc", type=Path, default=None,
                   help="the DBC to embed in the MF4: the run's (default: RUN/bus.dbc, which a run under a signal map "
                        "leaves, else the rig's dbc/aog.dbc)")  # fmt: skip
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hil.artefacts.folder import check_writable

    if not args.run.is_dir():
        raise ConfigError("RUN", "run", "a run folder (hil run's --out)", str(args.run))
    check_writable(args.run, option="RUN")  # refuses a folder a running run holds
    both = not args.mf4 and not args.parquet  # neither asked: each whose source is there
    files = {"bus.mf4": ("bus.log", args.mf4), "timeseries.parquet": ("timeseries.csv", args.parquet)}
    wanted = [(name, source) for name, (source, asked) in files.items() if asked or (both and (args.run / source).exists())]
    if not wanted:
        raise ConfigError("RUN", "run", "a run folder with bus.log or timeseries.csv", str(args.run))
    for name, source in wanted:
        if not (args.run / source).exists():
            raise ConfigError("RUN", source, f"{source} in the run folder, to make {name} from", str(args.run / source))
    if args.dbc is None:
        args.dbc = args.run / WIRE_DBC if (args.run / WIRE_DBC).is_file() else DEFAULT_DBC
    if not args.dbc.is_file():
        raise ConfigError("--dbc", "file", "a DBC file", str(args.dbc))
    for name, source in wanted:
        if name == "bus.mf4":
            from hil.artefacts.mf4 import write_mf4

            n = write_mf4(args.run / source, args.run / name, args.dbc)
            print(f"hil export: {args.run / name}: {n} frames from {args.run / source}, {args.dbc.name} embedded")
        else:
            from hil.artefacts.folder import read_timeseries, write_timeseries

            series = read_timeseries(args.run / source)
            write_timeseries(series, args.run / source)  # the CSV again as it was, and the parquet beside it
            print(f"hil export: {args.run / name}: {len(series)} columns x {len(next(iter(series.values())))} rows")
    return 0
