"""Shared helpers: ``hil`` as a user runs it, scenarios varied one way, and SIL runs cached
per session (each whole closed loop costs a fraction of a second, and several tests read the
same one)."""

from __future__ import annotations

import functools
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

if os.environ.get("HIL_VCAN_REQUIRED") == "1":  # the micro-VM's tier: nothing in it reads MF4 through python-can
    from hil.cli import _import_can_without_asammdf

    _import_can_without_asammdf()  # asammdf's import is minutes of that slow guest's start (docs/testing.md)

from hil.config.reader import dump_toml
from hil.config.scenario import Scenario, load_scenario, parse_scenario, varied
from hil.sil.loop import RunResult, run_sil
pytest_plugins = ["tests.suite_policy"]  # the suite's rules: required packages, CI's skips, real time alone, shared runs


REPO = Path(__file__).resolve().parents[1]  # the checkout: tests/ sits at its top


HIL = [sys.executable, "-m", "hil.cli"]  # hil as a user runs it, with this interpreter


# what draws plot.png unless told --no-plot: about 1.8 s of CPU a run (tests.fixed_cost's
# phases, plot_s), paid by the other worker in a parallel pass that keeps both cores busy
PLOTTING = ("run", "sil")


def hil(*argv: str, timeout: float = 600, ok: bool = False, cwd: Path | None = None, env: dict | None = None,
        plot: bool = False) -> subprocess.CompletedProcess:  # fmt: skip
    """``hil ARGV`` in a child process, run to its end. ``ok``: a non-zero exit fails the test
    with the command, its output and, where ARGV names ``--out``, the tail of each node's log.
    ``hil run`` and ``hil sil`` get ``--no-plot`` unless ``plot``: the tests that judge the
    figure (or its place among a run's files) ask for it."""
    _realtime_guard(argv)
    if argv and argv[0] in PLOTTING and not plot and "--no-plot" not in argv:
        argv = (*argv, "--no-plot")
    p = subprocess.run([*HIL, *argv], capture_output=True, text=True, timeout=timeout, cwd=cwd, env=env)
    if ok and p.returncode != 0:
        pytest.fail(f"hil {' '.join(argv)}: exit {p.returncode}\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}\n{node_logs(argv)}")
    return p


def hil_start(*argv: str, **popen) -> subprocess.Popen:
    """``hil ARGV`` started in the background (text; stdout and stderr piped unless ``popen``
    says otherwise): for the tests that act on a run while it runs."""
    _realtime_guard(argv)
    popen.setdefault("stdout", subprocess.PIPE)
    popen.setdefault("stderr", subprocess.PIPE)
    return subprocess.Popen([*HIL, *argv], text=True, **popen)


def _realtime_guard(argv) -> None:
    from tests.suite_policy import require_realtime_marker  # loaded by pytest_plugins, first

    require_realtime_marker(argv)


def node_logs(argv) -> str:
    """The tail of each node's log in the run folder ARGV's ``--out`` names (for a failure's message)."""
    if "--out" not in argv:
        return ""
    out = Path(argv[list(argv).index("--out") + 1])
    return "\n".join(f"--- {f.name}\n{f.read_text(errors='replace')[-2000:]}" for f in sorted(out.glob("logs/*.log")))


def processes_naming(marker) -> dict[int, str]:
    """Every ``hil`` process but this one whose command line names ``marker`` (a run's folder):
    a launcher and its nodes. A node forked from ``hil run`` has its launcher's command line and
    its own name (``hil.nodes.process.name_this_process``): its line says ``hil.cli ROLE``."""
    from hil.nodes.process import node_role

    found = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and int(d.name) != os.getpid():
            try:
                line = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if "hil.cli" in line and str(marker) in line:
                role = node_role(int(d.name))
                found[int(d.name)] = line if role is None or f"hil.cli {role} " in line else f"hil.cli {role} (forked by: {line})"
    return found


def pid_of(out, role: str, timeout_s: float = 120.0) -> int:
    """The process of node ``role`` (``controller``, ``plant``...) of the run into ``out``, once it is there."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for pid, line in processes_naming(out).items():
            if f"hil.cli {role} " in line:
                return pid
        time.sleep(0.1)
    raise AssertionError(f"no {role} process of {out} within {timeout_s} s")


def scenario_data(base: str | None = "paper-0.9-0.3", **dotted) -> dict:
    """The one way the tests vary a scenario: a builtin's tables (``base``; None: only what
    ``dotted`` sets, the rest the rig's defaults) with dotted keys set, as a campaign's ``set``
    names them (``"sim.max_time_s": 3.0``, ``"faults.seed": 1``, ``name``)."""
    return varied(base, dotted)


def scenario(base: str | None = "paper-0.9-0.3", **dotted) -> Scenario:
    """``scenario_data`` as a Scenario, through the rig's own validation."""
    return parse_scenario(scenario_data(base, **dotted), source=f"test:{base}:{dotted}")


def scenario_file(folder: Path, base: str | None = "paper-0.9-0.3", **dotted) -> Path:
    """``scenario_data`` as a TOML file in ``folder`` (for ``hil --scenario FILE``), named after
    its ``name`` key ("short" unless set)."""
    data = scenario_data(base, **{"name": "short", **dotted})
    path = Path(folder) / f"{data['name'].replace(' ', '-')}.toml"
    path.write_text(dump_toml(data))
    return path


def short_scenario(folder: Path, seconds: float, **dotted) -> Path:
    """The study's 0.9/0.3 runway cut to ``seconds`` of simulated time, as a file."""
    return scenario_file(folder, name=f"short{seconds:g}", **{"sim.max_time_s": seconds, **dotted})


@functools.lru_cache(maxsize=None)
def _cached(key: tuple) -> RunResult:
    kind, controller, *rest = key
    if kind == "builtin":
        return run_sil(load_scenario(rest[0]), controller)
    if kind == "study":  # a lateral controller on the study's eq. (20) brakes
        return run_sil(load_scenario(rest[0]), controller, controller_options={"study_brakes": True})
    mu_l, mu_r, frozen = rest
    dotted = {f"{table}.{k}": v for table, k, v in frozen}
    return run_sil(scenario(None, **{"surface.mu_left": mu_l, "surface.mu_right": mu_r}, **dotted), controller)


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
