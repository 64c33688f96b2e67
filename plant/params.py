"""Frozen parameter sets of the aircraft-on-ground plant.

Every value lives in a preset (``plant.presets``) next to its source; this module only says what
each field means and in which unit. All angles are radians, all forces newtons, unless a name
says otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from functools import cached_property


@dataclass(frozen=True)
class TyreCurve:
    """One pure-slip Magic Formula curve, eq. (8), per unit vertical load.

    ``F/Fz = D sin(C atan(B x - E (B x - atan(B x))))`` with ``D = mu0`` and
    ``B = stiffness_per_load / (C mu0)``. This is the paper's eq. (9)/(10) with the quadratic
    and exponential load terms set to zero, i.e. Pacejka's similarity method: force scales with
    the load, the shape does not change. No public aircraft-tyre fit gives those load terms.
    ``x`` is the slip ratio (longitudinal) or the slip angle in radians (lateral).
    """

    mu0: float  # peak of the curve, F/Fz, on the reference surface (eq. 13's mu0)
    shape_c: float  # C; below 2 so the curve never changes sign under eq. (13)'s slip stretch
    stiffness_per_load: float  # B C D: initial slope of F/Fz, per unit slip or per radian
    curvature_e: float  # E; at most 1

    @cached_property
    def stiffness_b(self) -> float:
        # cached: the tyre functions read it six times a physics step
        return self.stiffness_per_load / (self.shape_c * self.mu0)

    @property
    def peak_slip(self) -> float:
        """Slip at which F peaks on the reference surface (solves C * x_eff = pi/2)."""
        target = math.pi / (2.0 * self.shape_c)
        lo, hi = 0.0, 50.0
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            bx = mid
            x_eff = bx - self.curvature_e * (bx - math.atan(bx))
            if math.atan(x_eff) < target:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi) / self.stiffness_b


@dataclass(frozen=True)
class GearParams:
    """One landing gear of the three-wheel model (all its tyres lumped into one wheel)."""

    rolling_radius_m: float
    spin_inertia_kgm2: float  # all wheels of the gear together
    rolling_resistance: float  # f in eq. (5)
    max_brake_torque_Nm: float  # whole gear; 0 for an unbraked gear
    longitudinal: TyreCurve
    lateral: TyreCurve


@dataclass(frozen=True)
class RudderServoParams:
    """Rudder actuator of Fig. 4(a): a PID driving a second-order surface."""

    surface_inertia_kgm2: float
    hinge_damping_Nms: float  # viscous damping of surface and actuator, N m s/rad
    kp_Nm_per_rad: float
    ki_Nm_per_rad_s: float
    kd_Nms_per_rad: float  # on the measured surface rate, so a step gives no derivative kick
    torque_limit_Nm: float
    rate_limit_radps: float
    angle_limit_rad: float


@dataclass(frozen=True)
class BrakeActuatorParams:
    """Brake hydraulics of Fig. 4(b): first-order torque tracking with a rate limit."""

    time_constant_s: float
    rate_limit_Nmps: float


@dataclass(frozen=True)
class AircraftParams:
    """Rigid airframe on three gears: eq. (2)-(4) and (14). Geometry as in the paper's Fig. 2."""

    name: str
    mass_kg: float
    yaw_inertia_kgm2: float
    nose_to_cg_m: float  # a
    main_to_cg_m: float  # b
    half_track_m: float  # c
    cg_height_m: float  # h
    wing_area_m2: float  # S_w
    wingspan_m: float
    drag_coefficient: float  # C_d, ground roll configuration
    rudder_area_m2: float  # S_r
    rudder_arm_m: float  # b_r
    rudder_coefficient_per_rad: float  # C_delta_r, positive: rudder yaws the nose toward +y
    fin_sideforce_per_rad: float  # C_Y_beta on S_w, used only by the weathercock option
    weathercock_cn_per_rad: float  # C_n_beta on S_w * span, used only by the weathercock option
    nose_gear: GearParams
    main_gear: GearParams  # each of the two main gears
    rudder: RudderServoParams
    brakes: BrakeActuatorParams
    air_density_kgpm3: float = 1.225  # ISA sea level
    gravity_mps2: float = 9.80665

    @property
    def wheelbase_m(self) -> float:
        return self.nose_to_cg_m + self.main_to_cg_m

    def static_loads_N(self) -> tuple[float, float]:
        """(nose gear, each main gear) vertical load at rest."""
        w = self.mass_kg * self.gravity_mps2
        return w * self.main_to_cg_m / self.wheelbase_m, 0.5 * w * self.nose_to_cg_m / self.wheelbase_m


def overridable_fields() -> dict[str, type]:
    """Top-level numeric fields a scenario may override, with their type."""
    return {f.name: float for f in fields(AircraftParams) if f.type in ("float", float)}


def with_overrides(params: AircraftParams, overrides: dict[str, float]) -> AircraftParams:
    """A copy with top-level numeric fields replaced; unknown names raise KeyError."""
    allowed = overridable_fields()
    for key in overrides:
        if key not in allowed:
            raise KeyError(key)
    return replace(params, **{k: float(v) for k, v in overrides.items()})


@dataclass(frozen=True)
class SurfacePatch:
    """A stretch of runway with its own adhesion, from x_start_m to x_end_m along the runway."""

    x_start_m: float
    x_end_m: float
    mu_left: float
    mu_right: float


@dataclass(frozen=True)
class Runway:
    """A straight runway. +x along the runway, +y to the left of the centre line (ISO 8855)."""

    width_m: float
    length_m: float
    mu_left: float  # adhesion of the half with y > 0
    mu_right: float  # adhesion of the half with y < 0
    patches: tuple[SurfacePatch, ...] = field(default=())

    def mu_at(self, x_m: float, y_m: float) -> float:
        left = y_m >= 0.0
        for p in self.patches:
            if p.x_start_m <= x_m < p.x_end_m:
                return p.mu_left if left else p.mu_right
        return self.mu_left if left else self.mu_right


@dataclass(frozen=True)
class PlantConfig:
    """Everything the plant needs to start, fixed for a run."""

    aircraft: AircraftParams
    runway: Runway
    initial_speed_mps: float = 72.0  # touchdown speed of the paper, Section 3.3
    initial_lateral_m: float = 0.0  # CG offset from the centre line, +y left
    initial_heading_rad: float = 0.0  # +: nose toward +y (counter-clockwise seen from above)
    crosswind_mps: float = 0.0  # wind blowing toward +y
    weathercock: bool = False  # fin side force and yaw moment from sideslip; not in eq. (14)
    physics_dt_s: float = 0.001
