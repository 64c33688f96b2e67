"""A short bus run's wall time, this tree against another commit, taking turns in one invocation.

    python -m tests.fixed_cost [REV] [--repeat N] [--seconds S]

``hil run`` (lockstep, lqr, the brake-ECU node, ``paper-0.9-0.3`` cut to S simulated seconds, so
nearly all of it is the run's fixed cost: processes, start barrier, end-of-run files) from a
``git worktree`` of REV (default HEAD) and from this tree, alternately, N times each (default 5),
on the same interpreter and packages; the medians, their ratio, and this tree's
``launcher_phases_s`` medians. The machine is shared: only the ratio of the paired runs means
much. Needs root or a user namespace for the bus (as every ``hil run`` on udp_multicast).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tests.conftest import REPO, short_scenario


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)  # every descendant waited for: hil run and its nodes
    return r.ru_utime + r.ru_stime


def one_run(tree: Path, scenario: Path, out: Path) -> tuple[float, float]:
    """(wall, CPU) seconds of one run: on a busy machine (the suite's parallel pass) the CPU is
    what a run costs the others."""
    env = {**os.environ, "PYTHONPATH": str(tree)}  # that tree's packages before the installed (editable) one
    cpu0 = _children_cpu_s()
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "hil.cli", "run", "--scenario", str(scenario), "--controller", "lqr",
                        "--brakes", "ecu", "--out", str(out), "--force"], cwd=tree, env=env, capture_output=True, text=True,
                       timeout=600)  # fmt: skip
    took = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"hil run from {tree}: exit {p.returncode}\n{p.stderr[-2000:]}")
    return took, _children_cpu_s() - cpu0


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.fixed_cost", description=__doc__.split("\n\n")[0])
    ap.add_argument("rev", nargs="?", default="HEAD")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=1.5)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="fixed-cost-") as tmp:
        tmp = Path(tmp)
        other = tmp / "other"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(other), args.rev], check=True, capture_output=True)
        try:
            scenario = short_scenario(tmp, args.seconds)
            # each tree's kernels compiled once before timing (numba keys its cache by source path)
            for tree in (other, REPO):
                subprocess.run([sys.executable, "-m", "hil.kernels.warm"], cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)},
                               check=True, capture_output=True)  # fmt: skip
            times: dict[str, list[float]] = {"other": [], "this": []}
            cpu: dict[str, list[float]] = {"other": [], "this": []}
            phases = []
            for k in range(args.repeat):
                for name, tree in (("other", other), ("this", REPO)):
                    wall_s, cpu_s = one_run(tree, scenario, tmp / f"run-{name}")
                    times[name].append(wall_s)
                    cpu[name].append(cpu_s)
                phases.append(json.loads((tmp / "run-this" / "timing.json").read_text()).get("launcher_phases_s", {}))
                print(f"repeat {k + 1}/{args.repeat}: {args.rev} {times['other'][-1]:.2f} s ({cpu['other'][-1]:.2f} s CPU), "
                      f"this tree {times['this'][-1]:.2f} s ({cpu['this'][-1]:.2f} s CPU)", file=sys.stderr)  # fmt: skip
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(other)], capture_output=True)
            shutil.rmtree(other, ignore_errors=True)
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"hil run, lockstep, lqr, brake ECU, {args.seconds:g} s simulated, {args.repeat} runs each, taking turns:")
    print(f"  {args.rev}: median {med['other']:.2f} s (min {min(times['other']):.2f}, max {max(times['other']):.2f})")
    print(f"  this tree: median {med['this']:.2f} s (min {min(times['this']):.2f}, max {max(times['this']):.2f})")
    print(f"  ratio this / {args.rev}: {med['this'] / med['other']:.2f} (median of the pairs: "
          f"{statistics.median(t / o for t, o in zip(times['this'], times['other'], strict=True)):.2f})")  # fmt: skip
    cmed = {k: statistics.median(v) for k, v in cpu.items()}
    print(f"  CPU (hil run and its nodes): {args.rev} median {cmed['other']:.2f} s, this tree {cmed['this']:.2f} s, "
          f"ratio {cmed['this'] / cmed['other']:.2f}")  # fmt: skip
    keys = sorted({k for p in phases for k in p})
    print("  this tree's phases (medians, s): " + ", ".join(f"{k} {statistics.median(p.get(k, 0) for p in phases):.2f}" for k in keys))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
