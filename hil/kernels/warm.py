"""Compile every numba kernel once, into the on-disk cache (``python -m hil.kernels.warm``).

The first process on a machine that steps the plant or a controller compiles its kernels
(about 20 s for all of them, longer under emulation); every later one loads them from the cache
in a fraction of a second. ``./rig`` runs this after installing, so that the nodes of the first
``hil run``, which start together, do not each compile the same kernels at once; it also
removes the cache folders of earlier source versions (``plant/jit.py``).
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import replace
from pathlib import Path


def warm() -> float:
    """Compile every kernel any command can call; returns the wall time it took.

    The SIL loop of every controller, with the diagnostics a recorded run logs;
    the rig's brakes and the study's, and the ECU; and each node's own first step (``hil.nodes.warmup``) in lockstep and real
    time, on the wire's values: after this, no run adds to the cache (tests/kernels/test_warm.py).
    """
    from controllers.base import controller_names
    from hil.bus.codec import load_codec
    from hil.config.scenario import load_scenario
    from hil.nodes.warmup import controller_first_step, ecu_first_step, plant_first_step
    from hil.sil.loop import controller_context, run_sil

    t0 = time.perf_counter()
    scenario = load_scenario("paper-0.9-0.3")
    short = replace(scenario, max_time_s=0.05)
    codec = load_codec()
    for name in controller_names():
        run_sil(short, name, diagnostics=True)  # what a recorded run calls; an unrecorded one calls less
        if name != "none":  # hil compare --study-brakes: the study's eq. (20) brakes under each lateral law
            run_sil(short, name, diagnostics=True, controller_options={"study_brakes": True})
        for realtime in (False, True):
            ctx = replace(controller_context(scenario), realtime=realtime)
            controller_first_step(scenario, name, ctx, codec, diagnostics=True)
    run_sil(short, "none", brakes="ecu")
    run_sil(short, "none", wire=False)
    for realtime in (False, True):
        for brakes in ("internal", "ecu"):
            plant_first_step(scenario, realtime=realtime, brakes=brakes)
    ecu_first_step(scenario)
    return time.perf_counter() - t0


def marker() -> Path:
    """The file that says ``warm`` has filled the cache for these sources at this place: numba
    keys its entries by the source file's path, so a wheel's and a checkout's sharing one cache
    folder are warmed apart."""
    import hashlib

    import numba

    import plant.jit  # names the cache folder

    here = hashlib.sha1(str(Path(plant.jit.__file__).resolve().parent).encode()).hexdigest()[:8]
    return Path(numba.config.CACHE_DIR) / f"warm-{here}.done"


def ensure_warm(say=None) -> float | None:
    """Before a command's first run on this install: compile every kernel now, saying so once,
    so that the run's own figures (wall time, realtime_factor) are the run's and not the
    compiler's. The seconds it took, or None where there was nothing to do (the cache is warm,
    the JIT is off, or the cache cannot be written, where each process compiles for itself)."""
    import numba

    done = marker()
    if numba.config.DISABLE_JIT or done.exists():
        return None
    folder = done.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    if not os.access(folder, os.W_OK):
        return None
    say = say or (lambda text: print(text, file=sys.stderr, flush=True))
    say(f"hil: compiling the plant's and the controllers' kernels into {folder}: once for these sources, 20-60 s "
        "(later runs load them in a second)")  # fmt: skip
    took = warm()
    try:
        done.write_text(f"{took:.1f} s\n")
    except OSError:
        pass  # a full disk: the next run compiles nothing it has, and says this again
    say(f"hil: kernels compiled in {took:.0f} s, before the run: its figures do not include it")
    return took


def prune() -> list[str]:
    """Remove the cache folders of other source versions (plant/jit.py names each by its
    sources' fingerprint; an edited tree leaves the old one behind)."""
    import re
    import shutil

    import numba

    here = Path(numba.config.CACHE_DIR)
    removed = []
    for other in here.parent.iterdir() if here.parent.is_dir() else ():
        if other != here and other.is_dir() and re.fullmatch(r"[0-9a-f]{16}", other.name):
            shutil.rmtree(other, ignore_errors=True)
            removed.append(other.name)
    return removed


def main() -> int:
    took = warm()
    print(f"kernels ready in {took:.1f} s", file=sys.stderr)
    try:
        marker().write_text(f"{took:.1f} s\n")
    except OSError:
        pass  # a cache that cannot be written: each process compiles for itself
    removed = prune()
    if removed:
        print(f"removed {len(removed)} cache folder(s) of other source versions", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
