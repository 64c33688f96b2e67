"""``hil review``: open a run's recording in rerun's viewer, on its default layout."""

from __future__ import annotations

import argparse
import shlex
import subprocess
from pathlib import Path

from hil.commands.snapshot import recording_of


def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "review",
        parents=[common],
        help="open a run's recording in rerun's viewer (or print the command where there is no display)",
        description="Open DIR/recording.rrd in rerun's viewer with the layout stored in it: the runway seen "
        "from above, the study's panels (a)-(g), the controller's estimate, plan and events and, for bus runs, "
        "the CAN frames and timing, all on one timeline (sim_time). Without a display it prints the command "
        "to run where there is one (and hil snapshot makes a PNG here).",
    )
    p.add_argument("run", type=Path, metavar="DIR", help="a run folder holding recording.rrd, or an .rrd file")
    p.add_argument("--print", action="store_true", help="only print the command")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hil.recording.render import has_display, open_command

    rrd = recording_of(args.run)
    cmd = open_command(rrd.resolve())
    if args.print or not has_display():
        why = "" if args.print else "no display here (DISPLAY and WAYLAND_DISPLAY unset); on a machine with one, run:\n"
        print(f"{why}  {shlex.join(cmd)}\nor, without a display: hil snapshot {shlex.quote(str(args.run))} --png run.png")
        return 0
    return subprocess.call(cmd)
