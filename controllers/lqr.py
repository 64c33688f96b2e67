"""``lqr``: the study's receding-horizon finite LQR, eq. (30)-(33).

Each period the reference model is rebuilt at the present ground speed and frozen over the
horizon; the Riccati recursion runs backward from the terminal weight S over Hp steps and the
first gain is applied. Freezing the speed is the method's known weakness (Section 4.6): the
further a step lies in the horizon, the more the real, slower aircraft differs from it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.base import ControllerContext
from controllers.estimator import LateralEstimate
from controllers.lateral import LateralController, Weights
from controllers.types import Fault


@dataclass(frozen=True)
class LqrTuning:
    horizon_steps: int = 50  # Hp; 0.5 s at 100 Hz
    terminal_weight: str = "q"  # S = Q ("q") or S = 0 ("zero")


def finite_horizon_gain(ad: np.ndarray, bd: np.ndarray, q: np.ndarray, r: np.ndarray, s: np.ndarray, steps: int) -> np.ndarray:
    """K_0 of the backward Riccati recursion, eq. (32)-(33), from P_Hp = S.

    Written as K = (R + B'PB)^-1 B'PA, which equals eq. (32)'s R^-1 B'(P^-1 + B R^-1 B')^-1 A
    (matrix inversion lemma) without inverting P, singular when S = 0.
    """
    p = s
    k = np.zeros((bd.shape[1], ad.shape[0]))
    for _ in range(steps):
        bp = bd.T @ p
        k = np.linalg.solve(r + bp @ bd, bp @ ad)
        p = q + ad.T @ p @ (ad - bd @ k)
        p = 0.5 * (p + p.T)
    return k


class RecedingHorizonLqr(LateralController):
    name = "lqr"

    def __init__(self, ctx: ControllerContext, weights: Weights = Weights(), tuning: LqrTuning = LqrTuning()):
        super().__init__(ctx, weights)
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
