"""Compile every numba kernel once, into the on-disk cache (``python -m hil.runs.warm``).

The first process on a machine that steps the plant or a controller compiles its kernels
(about 20 s for all of them, longer under emulation); every later one loads them from the cache
in a fraction of a second. ``./rig`` runs this after installing, so that the nodes of the first
``hil run``, which start together, do not each compile the same kernels at once; it also
removes the cache folders of earlier source versions (``plant/jit.py``).
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace


def warm() -> float:
    """Run every controller for a few periods; returns the wall time it took."""
    from controllers.base import controller_names
    from hil.runs.sil import run_sil
    from hil.scenario import load_scenario

    t0 = time.perf_counter()
    scenario = load_scenario("paper-0.9-0.3")
    short = replace(scenario, max_time_s=0.05)
    for name in controller_names():
        run_sil(short, name)
    run_sil(short, "none", brakes="ecu")
    return time.perf_counter() - t0


def prune() -> list[str]:
    """Remove the cache folders of other source versions (plant/jit.py names each by its
    sources' fingerprint; an edited tree leaves the old one behind)."""
    import re
    import shutil
    from pathlib import Path

    import numba

    here = Path(numba.config.CACHE_DIR)
    removed = []
    for other in here.parent.iterdir() if here.parent.is_dir() else ():
        if other != here and other.is_dir() and re.fullmatch(r"[0-9a-f]{16}", other.name):
            shutil.rmtree(other, ignore_errors=True)
            removed.append(other.name)
    return removed


def main() -> int:
    print(f"kernels ready in {warm():.1f} s", file=sys.stderr)
    removed = prune()
    if removed:
        print(f"removed {len(removed)} cache folder(s) of other source versions", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
