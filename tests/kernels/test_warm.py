"""The warm-up covers everything: after ``python -m hil.kernels.warm``, a recorded ``hil sil`` and a
``hil run`` of every controller compile nothing (numba's index files are left as they were).

A kernel the warm-up missed is compiled by the first run that calls it, inside that run: the
first ``./rig main`` on a fresh clone once lost its lockstep run that way (the recorded plan,
``mpc_qp.predict``, compiled at the controller's first step, 18 s after it said it was ready).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numba
import pytest

import plant.jit  # noqa: F401 - sets numba's cache folder, as every process of the rig does
from controllers.base import controller_names
from tests.conftest import hil

pytestmark = [pytest.mark.slow, pytest.mark.bus]


def _index_files() -> dict[str, str]:
    """Every index file of the cache this checkout's processes use, by its content's hash (a
    newly compiled kernel adds a file or rewrites the index of its function)."""
    root = Path(numba.config.CACHE_DIR)
    return {str(p.relative_to(root)): hashlib.sha1(p.read_bytes()).hexdigest() for p in root.rglob("*.nbi")}


def _compiled_by(runs: list[tuple[str, ...]]) -> list[tuple[str, list[str]]]:
    """After the warm-up, each of ``runs`` in turn: (the run, the index files it changed) for
    every run that compiled something."""
    if os.environ.get("NUMBA_DISABLE_JIT") == "1":
        pytest.skip("NUMBA_DISABLE_JIT=1: nothing is compiled")
    subprocess.run([sys.executable, "-m", "hil.kernels.warm"], check=True, capture_output=True, timeout=600)
    before = _index_files()
    assert before, f"the warm-up left no index file in {numba.config.CACHE_DIR}"
    changed = []
    for argv in runs:
        hil(*argv, timeout=300, ok=True)
        after = _index_files()
        if after != before:
            changed.append((" ".join(argv[:5]), sorted(k for k in after.keys() | before.keys() if after.get(k) != before.get(k))))
            before = after
    return changed


def _said(changed) -> str:
    return "kernels compiled after the warm-up (run -> index files it changed):\n" + "\n".join(
        f"  hil {run}: {files}" for run, files in changed)


def test_after_the_warm_up_no_run_compiles_anything(tmp_path):
    runs = []
    for name in controller_names():
        runs.append(("sil", "--scenario", "paper-0.9-0.3", "--controller", name, "--no-plot", "--out", str(tmp_path / f"sil-{name}")))
        runs.append(("run", "--mode", "lockstep", "--duration", "1", "--controller", name, "--out", str(tmp_path / f"run-{name}")))
    runs.append(("sil", "--scenario", "paper-0.9-0.7", "--controller", "mpc", "--brakes", "ecu", "--no-plot", "--out", str(tmp_path / "sil-ecu")))
    runs.append(("run", "--mode", "lockstep", "--duration", "1", "--brakes", "internal", "--controller", "lqr", "--out", str(tmp_path / "int-lqr")))
    changed = _compiled_by(runs)
    assert not changed, _said(changed)
    assert (tmp_path / "sil-mpc" / "recording.rrd").stat().st_size > 0, "hil sil recorded nothing: its diagnostics were not exercised"


@pytest.mark.realtime
def test_after_the_warm_up_a_realtime_run_compiles_nothing(tmp_path):
    """The real-time node paths (one physics step a call, the controller's real-time context),
    apart from the lockstep ones above so that they run in the real-time pass."""
    changed = _compiled_by([("run", "--mode", "realtime", "--duration", "1", "--controller", "mpc", "--out", str(tmp_path / "rt-mpc"))])
    assert not changed, _said(changed)
