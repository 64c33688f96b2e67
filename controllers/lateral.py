"""What ``lqr``, ``mpc-paper``, ``mpc`` and ``pilot`` share: the estimator, the integral of
lateral position, the braking function, the safe state, and one set of weights.

A subclass fills one hook, ``law(x, vx, estimate) -> (delta_r, Mt)``: the policy around it
(estimation, limits, braking, invalid inputs) stays here, the same for every method.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from controllers.base import ControllerContext
from controllers.braking import BrakingFunction, safe_command
from controllers.estimator import LateralEstimate, LateralEstimator
from controllers.none import braking_for
from controllers.refmodel import C_D, DesignModel
from controllers.types import Command, Diagnostics, Fault, Measurement


@dataclass(frozen=True)
class Weights:
    """Shared by ``lqr``, ``mpc-paper`` and ``mpc``: each output and input is divided by the size
    one would accept (Bryson's rule), so the weights read in physical terms."""

    yaw_rate_radps: float = math.radians(1.0)
    lateral_m: float = 0.5
    heading_rad: float = math.radians(1.0)
    lateral_integral_ms: float = 5.0
    rudder_rad: float = math.radians(20.0)
    yaw_moment_Nm: float = 3e5

    def qz(self) -> np.ndarray:
        """Output weight on z = [r, y, theta, y_int]."""
        return np.diag(1.0 / np.square([self.yaw_rate_radps, self.lateral_m, self.heading_rad, self.lateral_integral_ms]))

    def qx(self) -> np.ndarray:
        """The same weight on the state x = [vy, r, y, theta, y_int]."""
        return C_D.T @ self.qz() @ C_D

    def r(self) -> np.ndarray:
        """Input weight on u = [delta_r, Mt]."""
        return np.diag(1.0 / np.square([self.rudder_rad, self.yaw_moment_Nm]))


class LateralController(ABC):
    name = "lateral"
    # the study's eq. (20) brakes (the pilot, a model of the study's human) rather than the
    # rig's, which deliver Mt* as the gears' yaw moment (controllers/braking.py)
    study_brakes = False

    def __init__(self, ctx: ControllerContext, weights: Weights = Weights(), *, study_brakes: bool | None = None):
        """``study_brakes``: True runs the study's eq. (20) brakes, False the rig's, None the
        controller's own choice (``study_brakes`` of its class)."""
        self.ctx = ctx
        self.weights = weights
        if study_brakes is not None:
            self.study_brakes = bool(study_brakes)
        self.ts = ctx.control_period_s
        self.design = DesignModel.from_aircraft(ctx.aircraft, ctx.target_decel_mps2)
        self.estimator = LateralEstimator(self.design, self.ts)
        self.braking: BrakingFunction = braking_for(ctx)
        self.rudder_limit_rad = ctx.aircraft.rudder.angle_limit_rad
        self.y_int = 0.0
        self.u_prev = np.zeros(2)
        self._last_estimate: LateralEstimate | None = None

    def diagnostics(self) -> Diagnostics:
        """What the last step knew (built on demand: only a recorded run asks); a predicting
        controller adds its plan."""
        est = self._last_estimate
        if est is None:
            return Diagnostics()
        return Diagnostics(est.vy_mps, est.yaw_rate_radps, est.y_m, est.heading_rad,
                           est.yaw_moment_disturbance_Nm, est.side_force_disturbance_N)  # fmt: skip

    @abstractmethod
    def law(self, x: np.ndarray, vx_mps: float, est: LateralEstimate) -> tuple[float, float, Fault]:
        """(delta_r [rad], Mt [N m], faults) for state x = [vy, r, y, theta, y_int]."""

    def step(self, t_s: float, meas: Measurement) -> Command:
        if not meas.valid:
            return self._safe(t_s, meas)
        applied = self.u_prev
        if not self.study_brakes:
            self.braking.observe(meas)  # the surface and load under each gear: the bounds below and the law's
            # the estimator is told the yaw moment the gears gave over the last period, not the
            # one asked: the hydraulics lag a command by a few tenths of a second, and a swing of
            # Mt* the brakes had not followed yet would read as a disturbance of that size
            applied = np.array([self.u_prev[0], self.braking.measured_yaw_moment_Nm(meas)])
        est = self.estimator.step(meas, applied)
        self.y_int += meas.lateral_position_m * self.ts
        x = np.array([est.vy_mps, est.yaw_rate_radps, est.y_m, est.heading_rad, self.y_int])
        delta, mt, faults = self.law(x, meas.ground_speed_mps, est)
        delta = min(max(delta, -self.rudder_limit_rad), self.rudder_limit_rad)
        # beyond these the braking function cannot give Mt anyway; clipping here keeps the
        # incremental laws from winding up against a limit they cannot see
        if self.study_brakes:  # the study's brakes read speed from the nose wheel (eq. 20)
            v_ref = meas.nose_wheel_speed_radps * self.ctx.aircraft.nose_gear.rolling_radius_m
            lo, hi = self.braking.study_bounds_Nm(v_ref)
            mt = min(max(mt, lo), hi)
            b = self.braking.study_step(t_s, meas, mt)
        else:
            lo, hi = self.braking.yaw_moment_bounds_Nm(meas.ground_speed_mps)
            mt = min(max(mt, lo), hi)
            b = self.braking.step(t_s, meas, mt)
        self.u_prev = np.array([delta, mt])
        self._last_estimate = est
        return Command(
            rudder_cmd_rad=delta,
            brake_left_Nm=b.left_Nm,
            brake_right_Nm=b.right_Nm,
            yaw_moment_cmd_Nm=mt,
            faults=faults,
            target_slip_left=b.target_slip_left,
            target_slip_right=b.target_slip_right,
            estimated_vy_mps=est.vy_mps,
            delivered_yaw_moment_Nm=b.delivered_yaw_moment_Nm,
            braking_given_up_N=b.given_up_N,
        )

    def _safe(self, t_s: float, meas: Measurement) -> Command:
        self.u_prev = np.zeros(2)
        self._last_estimate = None
        return safe_command(self.braking)
