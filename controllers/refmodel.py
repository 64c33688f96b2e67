"""The controllers' reference model: the 2-DOF lateral model, eq. (21)-(23), augmented with
lateral position, heading and the integral of lateral position, eq. (24)-(26), and discretised
at the control period, eq. (27)-(29). Rebuilt at the current ground speed each step.

State x = [vy, r, y, theta, y_int] (m/s, rad/s, m, rad, m s); input u = [delta_r, Mt]
(rad, N m); output z = [r, y, theta, y_int] = C_d x.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from plant.jit import njit
from plant.params import AircraftParams

N_STATES = 5
N_INPUTS = 2
N_OUTPUTS = 4
MIN_SPEED_MPS = 3.0  # the model's 1/Vx terms are held here below this speed

C_D = np.array(
    [
        [0.0, 1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 1.0],
    ]
)  # eq. (29)


@dataclass(frozen=True)
class DesignModel:
    """Numbers of eq. (22)-(23) taken from the aircraft parameters."""

    mass_kg: float
    yaw_inertia_kgm2: float
    a_m: float
    b_m: float
    kf_N_per_rad: float  # nose gear cornering stiffness
    kr_N_per_rad: float  # both main gears together
    rudder_force_N_per_rad_m2s2: float  # C_dr S_r rho / 2: side force per rad per (m/s)^2
    rudder_arm_m: float

    @classmethod
    def from_aircraft(cls, ac: AircraftParams, decel_mps2: float) -> "DesignModel":
        """Cornering stiffness at the loads of steady braking at ``decel_mps2``.

        The tyre's lateral curve keeps its initial slope on every surface (eq. 13), so the
        stiffness is the same on both halves of a mu-split runway.
        """
        w = ac.mass_kg * ac.gravity_mps2
        transfer = ac.mass_kg * decel_mps2 * ac.cg_height_m / ac.wheelbase_m
        fz_nose = w * ac.main_to_cg_m / ac.wheelbase_m + transfer
        fz_mains = w * ac.nose_to_cg_m / ac.wheelbase_m - transfer
        return cls(
            mass_kg=ac.mass_kg,
            yaw_inertia_kgm2=ac.yaw_inertia_kgm2,
            a_m=ac.nose_to_cg_m,
            b_m=ac.main_to_cg_m,
            kf_N_per_rad=ac.nose_gear.lateral.stiffness_per_load * fz_nose,
            kr_N_per_rad=ac.main_gear.lateral.stiffness_per_load * fz_mains,
            rudder_force_N_per_rad_m2s2=0.5 * ac.rudder_coefficient_per_rad * ac.rudder_area_m2 * ac.air_density_kgpm3,
            rudder_arm_m=ac.rudder_arm_m,
        )

    @cached_property
    def numbers(self) -> np.ndarray:
        """The model as the compiled kernels take it (``continuous_matrices``)."""
        return np.array([self.mass_kg, self.yaw_inertia_kgm2, self.a_m, self.b_m, self.kf_N_per_rad, self.kr_N_per_rad,
                         self.rudder_force_N_per_rad_m2s2, self.rudder_arm_m])  # fmt: skip

    def continuous(self, vx_mps: float) -> tuple[np.ndarray, np.ndarray]:
        """(A_e, B_e) of eq. (25)-(26) at ground speed ``vx_mps``."""
        return continuous_matrices(self.numbers, float(vx_mps))

    def discrete(self, vx_mps: float, ts_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(A_d, B_d) of eq. (28): forward Euler at the control period, as the paper."""
        ae, be = self.continuous(vx_mps)
        return np.eye(N_STATES) + ts_s * ae, ts_s * be


@njit
def continuous_matrices(model, vx_mps):
    """(A_e, B_e) of eq. (25)-(26) at ground speed ``vx_mps``; ``model`` is DesignModel.numbers."""
    m, iz, a, b, kf, kr, rudder_force, rudder_arm = model[0], model[1], model[2], model[3], model[4], model[5], model[6], model[7]
    v = max(vx_mps, MIN_SPEED_MPS)
    ae = np.zeros((N_STATES, N_STATES))
    ae[0, 0] = -(kf + kr) / (m * v)
    ae[0, 1] = -(a * kf - b * kr) / (m * v) - v
    ae[1, 0] = -(a * kf - b * kr) / (iz * v)
    ae[1, 1] = -(a * a * kf + b * b * kr) / (iz * v)
    ae[2, 0] = 1.0
    ae[2, 3] = v  # small-angle runway kinematics: dy/dt = vy + Vx theta
    ae[3, 1] = 1.0
    ae[4, 2] = 1.0
    q = rudder_force * v * v
    be = np.zeros((N_STATES, N_INPUTS))
    be[0, 0] = -q / m
    be[1, 0] = q * rudder_arm / iz
    be[1, 1] = 1.0 / iz
    return ae, be
