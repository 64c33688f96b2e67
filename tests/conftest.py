"""Shared helpers: ``hil`` as a user runs it, scenarios built from dicts, and SIL runs cached
per session (each whole closed loop costs a fraction of a second, and several tests read the
same one)."""

from __future__ import annotations

import functools
import subprocess
import sys
from pathlib import Path

import pytest

from hil.config.scenario import Scenario, load_scenario, parse_scenario
from hil.sil.loop import RunResult, run_sil


def hil(*argv: str, timeout: float = 600, ok: bool = False, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """``hil ARGV`` in a child process, as a user runs it (this interpreter, ``-m hil.cli``).
    ``ok``: a non-zero exit fails the test with the command, its output and, where ARGV names
    ``--out``, the tail of each node's log there."""
    p = subprocess.run([sys.executable, "-m", "hil.cli", *argv], capture_output=True, text=True, timeout=timeout, cwd=cwd)
    if ok and p.returncode != 0:
        logs = ""
        if "--out" in argv:
            out = Path(argv[argv.index("--out") + 1])
            logs = "\n".join(f"--- {f.name}\n{f.read_text(errors='replace')[-2000:]}" for f in sorted(out.glob("logs/*.log")))
        pytest.fail(f"hil {' '.join(argv)}: exit {p.returncode}\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}\n{logs}")
    return p


def scenario_from(mu_left: float, mu_right: float, **tables) -> Scenario:
    data = {"surface": {"mu_left": mu_left, "mu_right": mu_right}}
    for table, values in tables.items():
        data.setdefault(table, {}).update(values)
    return parse_scenario(data, source=f"test:{mu_left}/{mu_right}")


@functools.lru_cache(maxsize=None)
def _cached(key: tuple) -> RunResult:
    kind, controller, *rest = key
    if kind == "builtin":
        return run_sil(load_scenario(rest[0]), controller)
    if kind == "study":  # a lateral controller on the study's eq. (20) brakes
        return run_sil(load_scenario(rest[0]), controller, controller_options={"study_brakes": True})
    mu_l, mu_r, frozen = rest
    tables: dict = {}
    for table, k, v in frozen:
        tables.setdefault(table, {})[k] = v
    return run_sil(scenario_from(mu_l, mu_r, **tables), controller)


def run_builtin(name: str, controller: str = "none") -> RunResult:
    return _cached(("builtin", controller, name))


def run_study(name: str, controller: str) -> RunResult:
    """The study's comparison as the study ran it: ``controller`` on the study's brakes."""
    return _cached(("study", controller, name))


def run_case(mu_left: float, mu_right: float, controller: str = "none", **tables) -> RunResult:
    frozen = tuple(sorted((t, k, v) for t, kv in tables.items() for k, v in kv.items()))
    return _cached(("case", controller, mu_left, mu_right, frozen))


@pytest.fixture
def fmt():
    """Format a metrics subset for assertion messages."""

    def _fmt(metrics: dict, *keys: str) -> str:
        return ", ".join(f"{k}={metrics[k]!r}" for k in keys)

    return _fmt
