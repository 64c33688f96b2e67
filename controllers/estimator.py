"""Lateral-velocity estimator: a Kalman filter on the reference model, fed only by what the DBC
carries (yaw rate, lateral acceleration, lateral position, heading, ground speed).

No sensor measures lateral velocity, and every controller needs it; all use this one filter, so
the comparison between them is about the control law. Two random-walk disturbance states, a
yaw moment and a side force, absorb what the reference model lacks: the mu-split's braking yaw
moment (the braking function turns Mt* into torques through the tyre, not exactly), tyre
saturation, and wind.

State [vy, r, y, theta, dM, dF]; measurements [r, y, theta, ay] with ay = dvy/dt + Vx r.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.refmodel import DesignModel, continuous_matrices
from controllers.types import Measurement
from plant.jit import njit


@dataclass(frozen=True)
class EstimatorTuning:
    # process noise, standard deviation per control period
    vy_mps: float = 0.005
    yaw_rate_radps: float = 2e-4
    yaw_moment_Nm: float = 8e3
    side_force_N: float = 2e3
    # measurement noise, standard deviation (the DBC's resolution and typical sensor noise)
    meas_yaw_rate_radps: float = 1e-3
    meas_lateral_m: float = 0.01
    meas_heading_rad: float = 1e-3
    meas_lateral_accel_mps2: float = 0.05


# not frozen, as PlantInputs (plant/aircraft.py): built every control period
@dataclass(slots=True)
class LateralEstimate:
    vy_mps: float
    yaw_rate_radps: float
    y_m: float
    heading_rad: float
    yaw_moment_disturbance_Nm: float
    side_force_disturbance_N: float


class LateralEstimator:
    def __init__(self, model: DesignModel, ts_s: float, tuning: EstimatorTuning = EstimatorTuning()):
        self.model = model
        self.ts = ts_s
        t = tuning
        self._q = np.diag(np.square([t.vy_mps, t.yaw_rate_radps, 1e-4, 1e-6, t.yaw_moment_Nm, t.side_force_N]))
        self._r = np.diag(np.square([t.meas_yaw_rate_radps, t.meas_lateral_m, t.meas_heading_rad, t.meas_lateral_accel_mps2]))
        self.x = np.zeros(6)
        self.p = np.diag(np.square([0.5, 0.01, 0.05, 0.01, 2e5, 2e4]))
        self._started = False

    def step(self, meas: Measurement, u_prev: np.ndarray) -> LateralEstimate:
        """Update with this period's measurement; ``u_prev`` is [delta_r, Mt] applied since the last one."""
        z = np.array([meas.yaw_rate_radps, meas.lateral_position_m, meas.heading_rad, meas.lateral_accel_mps2])
        _kalman_step(self.model.numbers, self.ts, meas.ground_speed_mps, self._q, self._r, self.x, self.p, z,
                     np.asarray(u_prev, dtype=float), self._started)  # fmt: skip
        self._started = True
        return LateralEstimate(*self.x.tolist())


@njit
def _matrices(model, ts, vx):
    """(A_d, B_d, H, D) of the filter at ground speed ``vx``: the reference model's first four
    states with the two disturbances, forward Euler at the period; y = H x + D u."""
    ae, be = continuous_matrices(model, vx)
    m, iz = model[0], model[1]
    a = np.zeros((6, 6))
    a[:4, :4] = ae[:4, :4]
    a[1, 4] = 1.0 / iz
    a[0, 5] = 1.0 / m
    b = np.zeros((6, 2))
    b[:4] = be[:4]
    # measurement rows: r, y, theta, and ay = (row of dvy/dt) + Vx r
    h = np.zeros((4, 6))
    h[0, 1] = h[1, 2] = h[2, 3] = 1.0
    h[3] = a[0]
    h[3, 1] += max(vx, 0.0)
    d = np.zeros((4, 2))
    d[3] = b[0]
    return np.eye(6) + ts * a, ts * b, h, d


@njit
def _kalman_step(model, ts, vx, q, r, x, p, z, u_prev, started):
    """One predict-update of the filter; ``x`` and ``p`` in place. The first call only takes
    the measured states."""
    ad, bd, h, d = _matrices(model, ts, vx)
    if not started:
        x[1:4] = z[:3]
    else:
        x[:] = ad @ x + bd @ u_prev
        p[:, :] = ad @ p @ ad.T + q
    innov = z - (h @ x + d @ u_prev)
    s = h @ p @ h.T + r
    k = np.linalg.solve(s, h @ p).T
    x[:] = x + k @ innov
    # Joseph form, symmetric: (I - KH) P (I - KH)' + K R K' keeps P positive definite where
    # the short form (I - KH) P drifts off it in rounding, and the filter then diverges
    ikh = np.eye(6) - k @ h
    p[:, :] = ikh @ p @ ikh.T + k @ r @ k.T
    p[:, :] = 0.5 * (p + p.T)
