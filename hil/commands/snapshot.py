"""``hil snapshot``: a run's recording, in its default layout, as a PNG, without a display."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from hil.errors import ConfigError


def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "snapshot",
        parents=[common],
        help="render a run's recording (its default layout) to a PNG, no display needed",
        description="Open DIR/recording.rrd (or an .rrd file) in rerun's viewer, headless on Mesa's software "
        "Vulkan driver (Debian: mesa-vulkan-drivers libvulkan1), put the time cursor at --time, and save the "
        "picture: the runway view, the study's panels (a)-(g), the controller and, for bus runs, the CAN log.",
    )
    p.add_argument("run", type=Path, metavar="DIR", help="a run folder holding recording.rrd, or an .rrd file")
    p.add_argument("--png", type=Path, required=True, metavar="FILE", help="the picture to write")
    p.add_argument("--time", type=float, default=None, metavar="S", help="simulated time of the cursor (default: the end)")
    p.add_argument("--size", default="1800x1050", metavar="WxH", help="picture size in pixels (default: 1800x1050)")
    p.set_defaults(func=run)


def recording_of(path: Path, option: str = "DIR") -> Path:
    path = Path(path)
    rrd = path / "recording.rrd" if path.is_dir() else path
    if not rrd.is_file() or rrd.suffix != ".rrd":
        raise ConfigError(option, "run", "a run folder with recording.rrd, or an .rrd file", str(path))
    return rrd


def parse_size(text: str) -> tuple[int, int]:
    w, sep, h = text.lower().partition("x")
    if sep and w.isdigit() and h.isdigit() and 200 <= int(w) <= 8000 and 200 <= int(h) <= 8000:
        return int(w), int(h)
    raise ConfigError("--size", "WxH", "width x height in pixels, each 200-8000, e.g. 1800x1050", text)


def run(args: argparse.Namespace) -> int:
    rrd = recording_of(args.run)
    size = parse_size(args.size)
    if args.time is not None and not (math.isfinite(args.time) and args.time >= 0):
        raise ConfigError("--time", "seconds", "a simulated time >= 0", args.time)
    if args.png.suffix.lower() != ".png":
        raise ConfigError("--png", "file", "a .png file", str(args.png))
    from hil.recording.render import render

    png = render(rrd, args.png, time_s=args.time, size=size)
    print(f"hil snapshot: {rrd} -> {png}")
    return 0
