"""``mpc-paper``: the study's weighted MPC, eq. (34)-(48), unconstrained.

Incremental augmented model (eq. 35-38): x_o = [dx_d(k), z_d(k)], input du_d(k), so the
optimiser moves the command rather than sets it, and a steady command costs nothing. That is
why it rejects the mu-split's steady yaw moment better than the LQR, which pays for every N m.

Prediction Y = F x_o + E U over Hp steps with Hc moves (eq. 39-41), weighted per step by
W(k) = (M + e^{-k t}) / (Hp M + sum_i e^{-i t}) (eq. 34), solved in closed form (eq. 48).

The symbol ``t`` in eq. (34): taken as the prediction step length in seconds (the control
period), so e^{-k t} is e to the minus the time of prediction step k and the weights fall by
e^{-Hp Ts} over the horizon at M = 0. The paper's sum-to-one weights are multiplied by Hp so that
they average 1 and the output weight means per step what it means in ``lqr``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.base import ControllerContext
from controllers.estimator import LateralEstimate
from controllers.lateral import LateralController, Weights
from controllers.refmodel import C_D, N_INPUTS, N_OUTPUTS, N_STATES
from controllers.types import Fault


@dataclass(frozen=True)
class MpcPaperTuning:
    prediction_steps: int = 50  # Hp; 0.5 s at 100 Hz, as the LQR's horizon
    control_steps: int = 5  # Hc
    weight_m: float = 0.0  # M of eq. (34); the study picks M = 0 (Section 5.1)
    weight_t_s: float | None = None  # t of eq. (34); None: the control period
    move_time_s: float = 0.5  # the shared input sizes, read for a move: full size within this time


def step_weights(hp: int, m: float, t: float) -> np.ndarray:
    """W(1..Hp) of eq. (34); they sum to 1."""
    e = np.exp(-t * np.arange(1, hp + 1))
    return (m + e) / (hp * m + e.sum())


class WeightedMpcProblem:
    """The prediction matrices and the closed-form solution, apart from the controller so that
    tests can check them against a plain least-squares solve."""

    def __init__(self, hp: int, hc: int, qz: np.ndarray, r_du: np.ndarray, weights: np.ndarray):
        self.hp, self.hc = hp, hc
        self.q_diag = np.concatenate([w * hp * np.diag(qz) for w in weights])  # lambda_yi^2, eq. (46)
        self.r_diag = np.tile(np.diag(r_du), hc)
        # E's block (i, j) is C_o A_o^(i-j) B_o for i >= j: gather from the Markov parameters
        idx = np.subtract.outer(np.arange(hp), np.arange(hc))
        self._lower = idx >= 0
        self._idx = np.where(self._lower, idx, 0)

    @staticmethod
    def augmented(ad: np.ndarray, bd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(A_o, B_o) of eq. (38)."""
        n, p = N_STATES, N_OUTPUTS
        ao = np.zeros((n + p, n + p))
        ao[:n, :n] = ad
        ao[n:, :n] = C_D @ ad
        ao[n:, n:] = np.eye(p)
        bo = np.vstack([bd, C_D @ bd])
        return ao, bo

    def prediction(self, ao: np.ndarray, bo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(F, E) of eq. (40)-(41)."""
        hp, p, m = self.hp, N_OUTPUTS, N_INPUTS
        co_pows = np.empty((hp + 1, p, ao.shape[0]))  # C_o A_o^i
        co_pows[0] = np.hstack([np.zeros((p, N_STATES)), np.eye(p)])
        for i in range(1, hp + 1):
            co_pows[i] = co_pows[i - 1] @ ao
        f = co_pows[1:].reshape(hp * p, -1)
        markov = co_pows[:hp] @ bo  # (hp, p, m): C_o A_o^i B_o
        blocks = markov[self._idx] * self._lower[:, :, None, None]  # (hp, hc, p, m)
        e = blocks.transpose(0, 2, 1, 3).reshape(hp * p, self.hc * m)
        return f, e

    def solve(self, f: np.ndarray, e: np.ndarray, xo: np.ndarray) -> np.ndarray:
        """U of eq. (48) for target T = 0: minimise |S_Q (E U - eps)|^2 + |S_R U|^2."""
        eps = -(f @ xo)
        eq = e.T * self.q_diag
        h = eq @ e
        h[np.diag_indices_from(h)] += self.r_diag
        return np.linalg.solve(h, eq @ eps)


class WeightedMpc(LateralController):
    name = "mpc-paper"

    def __init__(self, ctx: ControllerContext, weights: Weights = Weights(), tuning: MpcPaperTuning = MpcPaperTuning(), *,
                 study_brakes: bool | None = None):
        super().__init__(ctx, weights, study_brakes=study_brakes)
        self.tuning = tuning
        t = tuning.weight_t_s if tuning.weight_t_s is not None else ctx.control_period_s
        w = step_weights(tuning.prediction_steps, tuning.weight_m, t)
        # The shared input weight sizes u; the incremental form weighs the move du per period,
        # so a full-size input reached within move_time_s costs what a full-size u costs.
        r_du = weights.r() * (tuning.move_time_s / ctx.control_period_s) ** 2
        self.problem = WeightedMpcProblem(tuning.prediction_steps, tuning.control_steps, weights.qz(), r_du, w)
        self._x_prev: np.ndarray | None = None

    def law(self, x: np.ndarray, vx_mps: float, est: LateralEstimate) -> tuple[float, float, Fault]:
        dx = np.zeros(N_STATES) if self._x_prev is None else x - self._x_prev
        self._x_prev = x
        ad, bd = self.design.discrete(vx_mps, self.ts)
        ao, bo = self.problem.augmented(ad, bd)
        f, e = self.problem.prediction(ao, bo)
        u = self.problem.solve(f, e, np.concatenate([dx, C_D @ x]))
        delta = self.u_prev[0] + u[0]
        mt = self.u_prev[1] + u[1]
        return float(delta), float(mt), Fault.NONE
