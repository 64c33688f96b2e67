"""The compiled kernels give the results the pure-Python plant and controllers gave.

Two holds on them:
- against the past: ``tests/data/sil_golden.json`` holds the SIL metrics of every controller on
  five runways (the study's two and three it never ran), written by the pure-Python code before
  the kernels (``tests/data/make_sil_golden.py``). Every metric must match within
  ``REL`` relative or ``ABS`` absolute (in the metric's own unit: m, deg, N m), a time within one
  control period (an event may fall one period later), the end reason and runway exit exactly.
- against their own source: ``NUMBA_DISABLE_JIT=1`` runs each kernel as the Python it is written
  in; a short run of every controller that way must equal the compiled run to ``SOURCE_REL``.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controllers.base import controller_names
from hil.runs.sil import run_sil
from tests.data.make_sil_golden import scenarios

GOLDEN = json.loads((Path(__file__).parent / "data" / "sil_golden.json").read_text())
# The kernels sum some small matrix products in another order than numpy's BLAS did; over a
# run of thousands of periods that moves a metric by parts in 1e6 at most (measured: 6 mm of
# a 1308 m stop, the worst). REL and ABS leave room above that, far below any physical effect.
REL = 1e-4
ABS = 1e-3
SOURCE_REL = 1e-9
PERIOD_S = 0.01  # the scenarios' control period


def _differences(got: dict, want: dict) -> list[str]:
    bad = []
    for key, w in want.items():
        g = got.get(key)
        if isinstance(w, float) and isinstance(g, float):
            tol = PERIOD_S + 1e-9 if key.endswith("_time_s") else ABS
            if not math.isclose(g, w, rel_tol=REL, abs_tol=tol):
                bad.append(f"{key}: {g!r} against {w!r} before")
        elif g != w:
            bad.append(f"{key}: {g!r} against {w!r} before")
    return bad


@pytest.mark.slow
def test_every_controller_gives_what_the_pure_python_code_gave():
    bad = []
    for label, scenario in scenarios():
        for name in controller_names():
            got = run_sil(scenario, name).metrics
            bad += [f"{label}/{name}: {d}" for d in _differences(got, GOLDEN[f"{label}/{name}"])]
    assert not bad, "\n".join(bad)


_SOURCE_RUN = """
import json, sys
import numpy as np
from hil.campaign import parse_campaign
from hil.runs.sil import run_sil
from controllers.base import controller_names
case = parse_campaign({"base": "paper-0.9-0.3", "controllers": ["none"],
                       "set": {"sim.max_time_s": 1.0, "wind.crosswind_mps": 5.0, "model.weathercock": True}}, "t")
sc = case.cases[0].scenario
out = {n: {k: v.tolist() for k, v in run_sil(sc, n).series.items() if k != "solve_time_us"} for n in controller_names()}
json.dump(out, sys.stdout)
"""


def _short_runs(disable_jit: bool) -> dict:
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1" if disable_jit else "0"}
    p = subprocess.run([sys.executable, "-c", _SOURCE_RUN], capture_output=True, text=True, env=env, timeout=600,
                       cwd=Path(__file__).parent.parent)  # fmt: skip
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout)


@pytest.mark.slow
def test_compiled_kernels_equal_their_python_source():
    """One simulated second of every controller, with wind and weathercock (every branch of the
    plant step), compiled and as plain Python."""
    compiled, source = _short_runs(False), _short_runs(True)
    for name in controller_names():
        for col, want in source[name].items():
            got = np.array(compiled[name][col])
            np.testing.assert_allclose(got, np.array(want), rtol=SOURCE_REL, atol=1e-12, err_msg=f"{name}: {col}")
