"""The compiled kernels give the results the pure-Python plant and controllers gave, and every
controller gives what it gave when its reference was written.

Three holds:
- against the past: ``tests/data/sil_golden.json`` holds the SIL metrics of every controller on
  five runways (the study's two and three it never ran), written by the pure-Python code before
  the kernels (``tests/data/make_sil_golden.py``). The controllers on the study's brakes,
  ``none`` and ``pilot``, must still give what they gave.
- against the reference: since then the rig's brakes deliver Mt* and ``lqr`` looks 1 s ahead
  (controllers/braking.py, controllers/lqr.py); ``tests/data/sil_reference.json`` holds
  ``lqr``, ``mpc-paper`` and ``mpc`` on the same five runways, written by the code at the commit
  it names. A change that moves them must rewrite that file (``--reference``), visibly.
- against their own source: ``NUMBA_DISABLE_JIT=1`` runs each kernel as the Python it is written
  in; a short run of every controller that way must equal the compiled run to ``SOURCE_REL``.

Every metric must match within a relative and an absolute tolerance (in the metric's own unit:
m, deg, N m), a time within one control period (an event may fall one period later), the end
reason and runway exit exactly; a failure lists every difference, the largest first.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from hil.sil.loop import run_sil
from tests.conftest import REPO
from tests.data.make_sil_golden import scenarios

GOLDEN = json.loads((REPO / "tests" / "data" / "sil_golden.json").read_text())
REFERENCE = json.loads((REPO / "tests" / "data" / "sil_reference.json").read_text())
# The kernels sum some small matrix products in another order than numpy's BLAS did; over a
# run of thousands of periods that moves a metric by parts in 1e6 at most (measured: 6 mm of
# a 1308 m stop, the worst). REL and ABS leave room above that, far below any physical effect.
REL = 1e-4
ABS = 1e-3
# The MPCs' loops have bounds (the yaw moment's, the rudder's) that a rounding difference of
# 1e-16 can move a period across (see _KERNEL_RUN below); on another CPU the compiled code may
# round otherwise, so their tolerance leaves room for that, still far below a change of the law.
MPC_REL = 5e-3
MPC_ABS = 1e-2
SOURCE_REL = 1e-9
PERIOD_S = 0.01  # the scenarios' control period


def _differences(got: dict, want: dict, rel: float = REL, abs_: float = ABS) -> list[tuple[float, str]]:
    """(relative size, text) of every metric outside the tolerance; an exact one counts as inf."""
    bad = []
    for key, w in want.items():
        g = got.get(key)
        if isinstance(w, float) and isinstance(g, float):
            tol = PERIOD_S + 1e-9 if key.endswith("_time_s") else abs_
            if not math.isclose(g, w, rel_tol=rel, abs_tol=tol):
                size = abs(g - w) / max(abs(w), tol)
                bad.append((size, f"{key}: {g!r} against {w!r} (relative {abs(g - w) / abs(w) if w else math.inf:.2e})"))
        elif g != w:
            bad.append((math.inf, f"{key}: {g!r} against {w!r}"))
    return bad


REFERENCES = {  # controller -> (reference, rel, abs)
    "none": (GOLDEN, REL, ABS),
    "pilot": (GOLDEN, REL, ABS),
    "lqr": (REFERENCE["metrics"], REL, ABS),
    "mpc-paper": (REFERENCE["metrics"], MPC_REL, MPC_ABS),
    "mpc": (REFERENCE["metrics"], MPC_REL, MPC_ABS),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", REFERENCES)
def test_every_controller_gives_what_its_reference_holds(name):
    ref, rel, abs_ = REFERENCES[name]
    bad = []
    for label, scenario in scenarios():
        got = run_sil(scenario, name).metrics
        bad += [(size, f"{label}/{name}: {text}") for size, text in _differences(got, ref[f"{label}/{name}"], rel, abs_)]
    bad.sort(key=lambda b: -b[0])
    source = "sil_golden.json (pure Python, 83a3dd2)" if ref is GOLDEN else f"sil_reference.json ({REFERENCE['written_at']})"
    assert not bad, f"{len(bad)} metrics differ from {source}, the largest first:\n" + "\n".join(text for _, text in bad)


_SOURCE_RUN = """
import json, sys
import numpy as np
from hil.config.campaign import parse_campaign
from hil.sil.loop import run_sil
case = parse_campaign({"base": "paper-0.9-0.3", "controllers": ["none"],
                       "set": {"sim.max_time_s": 1.0, "wind.crosswind_mps": 5.0, "model.weathercock": True}}, "t")
sc = case.cases[0].scenario
out = {n: {k: v.tolist() for k, v in run_sil(sc, n).series.items() if k != "solve_time_us"} for n in sys.argv[1:]}
json.dump(out, sys.stdout)
"""

# The braking and QP kernels on random inputs, each output as a list: a closed loop of mpc or
# mpc-paper is the wrong place to compare them, since a rounding difference of 1e-16 that moves
# a yaw moment across its bound flips the loop's anti-windup branch and the runs part by a
# percent. Here every call is compared on its own.
_KERNEL_RUN = """
import json
import numpy as np
from hil.sil.loop import controller_context
from hil.config.scenario import load_scenario
from controllers.base import make_controller
from controllers import braking_kernel as B, mpc_qp
from controllers.estimator import LateralEstimate
rng = np.random.default_rng(11)
mpc = make_controller("mpc", controller_context(load_scenario("paper-0.9-0.3")))
k = mpc.braking.numbers
out = []
for _ in range(200):
    y, hdg, ax, ay = rng.uniform(-12, 12), rng.uniform(-0.2, 0.2), rng.uniform(-4, 0), rng.uniform(-2, 2)
    B._observe(k, y, hdg, ax, ay)
    v, mt = rng.uniform(1, 80), rng.uniform(-1e6, 1e6)
    loops = rng.uniform(-1e4, 1e4, 4); loops[2] = rng.uniform(-0.4, 0.9)
    w = v / 0.35 * (1 - rng.uniform(0, 0.1, 3))
    out.append([*B.yaw_moment_bounds(k, v), *B._policy_split(k, B.needed_force(k, v), mt / 3.8),
                *B._deliver(k, loops, v, w[1], w[2], rng.uniform(-0.1, 0.1), ax, mt), *loops,
                *B._study_step(k, loops, w[0], w[1], w[2], rng.uniform(-0.1, 0.1), ax, mt)])
    x = rng.normal(0, [0.3, 0.02, 2.0, 0.03, 5.0])
    est = LateralEstimate(x[0], x[1], x[2], x[3], rng.normal(0, 3e4), rng.normal(0, 3e3))
    mpc.u_prev = rng.normal(0, [0.1, 1e5])
    px, q, lo, hi = mpc.qp(x, v, est)
    out.append([*px, *q, *lo, *hi])
    out.append(mpc_qp.predict(mpc._resp, x, rng.normal(0, 1e4, mpc.n_var), 1e4, 1e3, mpc.block_of_step).ravel().tolist())
print(json.dumps(out))
"""


def _run(code: str, disable_jit: bool, *args: str):
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1" if disable_jit else "0"}
    p = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, timeout=600,
                       cwd=REPO)  # fmt: skip
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout)


@pytest.mark.slow
def test_compiled_kernels_equal_their_python_source_in_closed_loop():
    """One simulated second, with wind and weathercock (every branch of the plant step), of the
    controllers whose loop has no bound to flip on: compiled and as plain Python."""
    names = ("none", "pilot", "lqr")
    compiled, source = _run(_SOURCE_RUN, False, *names), _run(_SOURCE_RUN, True, *names)
    for name in names:
        for col, want in source[name].items():
            got = np.array(compiled[name][col])
            np.testing.assert_allclose(got, np.array(want), rtol=SOURCE_REL, atol=1e-12, err_msg=f"{name}: {col}")


@pytest.mark.slow
def test_braking_and_qp_kernels_equal_their_python_source():
    compiled, source = _run(_KERNEL_RUN, False), _run(_KERNEL_RUN, True)
    assert len(compiled) == len(source) == 600
    for i, (got, want) in enumerate(zip(compiled, source, strict=False)):
        np.testing.assert_allclose(np.array(got), np.array(want), rtol=SOURCE_REL, atol=1e-9, err_msg=f"call {i}")
