"""``lqr``: the study's receding-horizon finite LQR, eq. (30)-(33).

Each period the reference model is rebuilt at the present ground speed and frozen over the
horizon; the Riccati recursion runs backward from the terminal weight S over Hp steps and the
first gain is applied. Freezing the speed is the method's known weakness (Section 4.6): the
further a step lies in the horizon, the more the real, slower aircraft differs from it.

The horizon is 1 s (Hp = 100; the study gives none). At 0.5 s, as this law first had it, it
steered the wrong way once the aircraft was off the centre line: the rudder pushes the tail
sideways, so a deflection moves the aircraft toward the side it points away from at once,
while the heading it makes pays off in lateral position only after about a second. Seen over
0.5 s only the first effect counts: 5 m left of the centre line on 0.9/0.3 the law held 5 deg
of rudder to the left (yawing away) and asked the brakes to turn it back; when those did not
deliver the moment (the old brakes assumed each gear on its own half) it drifted off, and on a
uniform runway it took the whole run to come back from 4 m. From 1 s on the rudder's sign is
right at every speed (tests/campaigns/test_envelope.py starts it off-centre on one surface); 2 s and
more, with the speed frozen, over-steer and leave the runway on the hard splits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.base import ControllerContext
from controllers.estimator import LateralEstimate
from controllers.lateral import LateralController, Weights
from controllers.types import Fault
from plant.jit import njit


@dataclass(frozen=True)
class LqrTuning:
    horizon_steps: int = 100  # Hp; 1 s at 100 Hz (why not 0.5 s or 2 s: the module docstring)
    terminal_weight: str = "q"  # S = Q ("q") or S = 0 ("zero")


def finite_horizon_gain(ad: np.ndarray, bd: np.ndarray, q: np.ndarray, r: np.ndarray, s: np.ndarray, steps: int) -> np.ndarray:
    """K_0 of the backward Riccati recursion, eq. (32)-(33), from P_Hp = S.

    Written as K = (R + B'PB)^-1 B'PA, which equals eq. (32)'s R^-1 B'(P^-1 + B R^-1 B')^-1 A
    (matrix inversion lemma) without inverting P, singular when S = 0. Compiled
    (``_riccati``): the recursion is fifty 5x5 steps a period, which numpy spent about 0.7 ms
    on in call overhead alone.
    """
    f = np.ascontiguousarray
    return _riccati(f(ad, dtype=float), f(bd, dtype=float), f(q, dtype=float), f(r, dtype=float), f(s, dtype=float), int(steps))


@njit
def _mm(a, b):
    """a @ b by plain loops: for 2x5 and 5x5 matrices faster than a BLAS call's set-up."""
    n, m, l = a.shape[0], a.shape[1], b.shape[1]
    out = np.zeros((n, l))
    for i in range(n):
        for k in range(m):
            aik = a[i, k]
            for j in range(l):
                out[i, j] += aik * b[k, j]
    return out


@njit
def _solve(a, b):
    """a^-1 b by Gaussian elimination with partial pivoting (LAPACK's gesv, for the 2x2 a)."""
    a, x = a.copy(), b.copy()
    n = a.shape[0]
    for c in range(n):
        piv = c
        for i in range(c + 1, n):
            if abs(a[i, c]) > abs(a[piv, c]):
                piv = i
        if piv != c:
            for j in range(n):
                a[c, j], a[piv, j] = a[piv, j], a[c, j]
            for j in range(x.shape[1]):
                x[c, j], x[piv, j] = x[piv, j], x[c, j]
        for i in range(c + 1, n):
            f = a[i, c] / a[c, c]
            for j in range(c, n):
                a[i, j] -= f * a[c, j]
            for j in range(x.shape[1]):
                x[i, j] -= f * x[c, j]
    for c in range(n - 1, -1, -1):
        for j in range(x.shape[1]):
            acc = x[c, j]
            for i in range(c + 1, n):
                acc -= a[c, i] * x[i, j]
            x[c, j] = acc / a[c, c]
    return x


@njit
def _riccati(ad, bd, q, r, s, steps):
    p = s.copy()
    bt = np.ascontiguousarray(bd.T)
    at = np.ascontiguousarray(ad.T)
    k = np.zeros((bd.shape[1], ad.shape[0]))
    for _ in range(steps):
        bp = _mm(bt, p)
        k = _solve(r + _mm(bp, bd), _mm(bp, ad))
        p = q + _mm(_mm(at, p), ad - _mm(bd, k))
        p = 0.5 * (p + p.T)
    return k


class RecedingHorizonLqr(LateralController):
    name = "lqr"

    def __init__(self, ctx: ControllerContext, weights: Weights = Weights(), tuning: LqrTuning = LqrTuning(), *,
                 study_brakes: bool | None = None):
        super().__init__(ctx, weights, study_brakes=study_brakes)
        self.tuning = tuning
        self._q = weights.qx()
        self._r = weights.r()
        self._s = self._q if tuning.terminal_weight == "q" else np.zeros_like(self._q)

    def gain(self, vx_mps: float) -> np.ndarray:
        ad, bd = self.design.discrete(vx_mps, self.ts)
        return finite_horizon_gain(ad, bd, self._q, self._r, self._s, self.tuning.horizon_steps)

    def law(self, x: np.ndarray, vx_mps: float, est: LateralEstimate) -> tuple[float, float, Fault]:
        u = -self.gain(vx_mps) @ x
        return float(u[0]), float(u[1]), Fault.NONE
