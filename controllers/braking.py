"""The braking function every controller shares: target deceleration and Mt* to brake torques.

The study's differential braking system (Fig. 4b, eq. 20) splits the force a target
deceleration needs between the main gears, shifts it by the yaw moment Mt*, and turns each
gear's force into a target slip ``s* = kappa F*/F_max s_peak``. Slip controllers on the measured
wheel speeds then set the brake torques.

Eq. (20) read literally (kappa = 1) maps force to slip linearly, while the tyre curve is steep at
small slip: the quick model braked at about 4.4 m/s^2 when 2 m/s^2 was asked. Here kappa is one
common scale for both gears, chosen each period so that the tyre model gives the needed force,
and trimmed by an integrator on the measured deceleration. Being common, it keeps eq. (20)'s
allocation: with eq. (13) the peak slip is proportional to mu, so both gears get the same target
slip on a mu-split. That is what makes the uncontrolled aircraft yaw on a mu-split in the study:
equal slip gives the high-mu side more force.

That allocation is ``study_step``: the study's brakes, which ``none`` (Mt* = 0) and the
study's human ``pilot`` (whose Mt* is pedal braking fighting the split's moment, as in the
study) run. The rig's automatic controllers get ``step``, which delivers Mt*:

- **Mt as the gears give it.** Eq. (20)'s slip allocation does not give the yaw moment it is
  asked for (on a split the braking yaw moment is far from zero at Mt* = 0), so the bounds a
  controller planned with were not the ones the plant obeyed. ``step`` allocates forces, not
  slips: each gear's force from the policy's split, its target slip from the tyre curve inverted
  at that gear's own surface and load (the surface from the measured lateral position and
  heading: once the aircraft has drifted, both main gears may be on one half; the loads from the
  measured accelerations, as the plant transfers them), and an integrator closes the loop on
  the yaw moment the gears give, estimated from the measured wheel slips through the tyre model.
  The slips are read against the measured ground speed (RUNWAY_POSITION), not the nose
  wheel's: an unbraked nose wheel on a wet half in a sideslip spins down by several percent (its
  tyre's friction goes to cornering), and slips read against it were short by as much as a
  braked wheel's whole slip. The ground speed is the reference point's, the wheel rolls at the
  body-axis component: cos(sideslip) short, 0.14 % at 3 deg.
- **The policy between direction and deceleration** (``min_decel_mps2``, a scenario key): the
  yaw moment comes first, braking is given up for it down to that floor; 0, the default, keeps
  the runway first (what a pilot does: braking is reduced on the side that pulls), the target
  keeps the deceleration first. ``yaw_moment_bounds_Nm`` is what the gears can physically give
  under that policy (each gear's force within [0, mu Fz]); ``given_up_N`` how much braking a
  command costs.

Differences from the paper, and why: eq. (20) adds Mt*/c to one gear only, which changes the
deceleration with Mt*; here +Mt*/(2c) and -Mt*/(2c) go to the two gears so the deceleration
holds where friction allows. The adhesion of each half of the runway is assumed known, as in
the paper (Section 3.2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.braking_kernel import (BrakingNumbers, _deliver, _observe, _policy_split, _study_bounds, _study_step,
                                        measured_yaw_moment, needed_force, yaw_moment_bounds)  # fmt: skip
from controllers.types import Command, Fault, Measurement, Mode
from plant.flat import flatten
from plant.params import AircraftParams
from plant.tyre import curve_numbers, pure


@dataclass(frozen=True)
class BrakingConfig:
    target_decel_mps2: float
    mu_left: float  # adhesion under the left main gear, assumed estimated (paper, Section 3.2)
    mu_right: float
    control_period_s: float = 0.01
    slip_bandwidth_radps: float = 5.0  # integral slip loop; the wheel settles in ms, the loop need not
    slip_proportional: float = 0.3  # share of the slip-to-torque slope used as proportional gain
    decel_trim_per_s: float = 0.5  # integrator on the relative deceleration error
    min_slip_speed_mps: float = 3.0  # below this the wheel-speed slip is too coarse to control on
    min_decel_mps2: float = 0.0  # the policy: braking is given up for a yaw moment down to this floor
    yaw_loop_per_s: float = 2.0  # integral gain of the delivered yaw moment's loop (0.5 s time constant)
    # the rig's brakes hold each wheel's slip at most this share of the tyre's peak slip: the
    # stable side of the curve (past the peak, force falls as slip grows and a wheel with the
    # hydraulics' lag runs into a skid), at 98 % of the peak force, with side force to spare
    peak_slip_share: float = 0.8


# not frozen, as PlantInputs (plant/aircraft.py): built every control period
@dataclass(slots=True)
class BrakeCommand:
    left_Nm: float
    right_Nm: float
    target_slip_left: float
    target_slip_right: float
    delivered_yaw_moment_Nm: float = 0.0  # c (F_l - F_r), estimated from the measured slips
    given_up_N: float = 0.0  # braking force given up for the yaw moment (the policy's trade)


class BrakingFunction:
    def __init__(self, aircraft: AircraftParams, config: BrakingConfig):
        self.ac = aircraft
        self.cfg = config
        gear = aircraft.main_gear
        self._curve = curve_numbers(gear.longitudinal)  # as the compiled tyre kernel takes it
        self._peak0 = gear.longitudinal.peak_slip
        w = aircraft.mass_kg * aircraft.gravity_mps2
        # loads expected at the target deceleration (static split plus longitudinal transfer)
        fz_main = (w * aircraft.nose_to_cg_m - aircraft.mass_kg * config.target_decel_mps2 * aircraft.cg_height_m) / aircraft.wheelbase_m
        self._fz = 0.5 * fz_main
        self._fmax_l = config.mu_left * self._fz
        self._fmax_r = config.mu_right * self._fz
        self._speak_l = self._peak0 * config.mu_left / gear.longitudinal.mu0  # eq. (13)
        self._speak_r = self._peak0 * config.mu_right / gear.longitudinal.mu0
        self._drag_k = 0.5 * aircraft.air_density_kgpm3 * aircraft.drag_coefficient * aircraft.wing_area_m2
        self._rolling_N = gear.rolling_resistance * w
        slope = gear.rolling_radius_m * gear.longitudinal.stiffness_per_load * self._fz  # dT/ds, N m
        self._ki = config.slip_bandwidth_radps * slope
        self._kp = config.slip_proportional * slope
        self._last = BrakeCommand(0.0, 0.0, 0.0, 0.0)
        # the force at that share of the peak slip, over the peak's (the same on any mu: eq. 13)
        mu0 = gear.longitudinal.mu0
        usable = pure(*self._curve, config.peak_slip_share * self._peak0, 1.0, mu0) / mu0
        # everything the kernels read; the gear_* entries follow the aircraft (``observe``)
        k = flatten(BrakingNumbers(
            mass_kg=aircraft.mass_kg, decel_mps2=config.target_decel_mps2, drag_N_per_mps2=self._drag_k,
            rolling_N=self._rolling_N, fmax_left_N=self._fmax_l, fmax_right_N=self._fmax_r, fz_N=self._fz,
            half_track_m=aircraft.half_track_m, nose_radius_m=aircraft.nose_gear.rolling_radius_m,
            main_radius_m=gear.rolling_radius_m, peak_slip_left=self._speak_l, peak_slip_right=self._speak_r,
            mu_left=config.mu_left, mu_right=config.mu_right, dt_s=config.control_period_s,
            trim_rate_per_s=config.decel_trim_per_s, min_slip_speed_mps=config.min_slip_speed_mps, slip_ki_Nm=self._ki,
            slip_kp_Nm=self._kp, max_torque_Nm=gear.max_brake_torque_Nm, curve=self._curve,
            nose_to_cg_m=aircraft.nose_to_cg_m, main_to_cg_m=aircraft.main_to_cg_m, cg_height_m=aircraft.cg_height_m,
            gravity_mps2=aircraft.gravity_mps2, min_decel_mps2=config.min_decel_mps2, yaw_ki_per_s=config.yaw_loop_per_s,
            peak_slip0=self._peak0, slip_share=config.peak_slip_share, usable=usable,
            gear_fmax_left_N=usable * config.mu_left * self._fz, gear_fmax_right_N=usable * config.mu_right * self._fz,
            gear_fz_left_N=self._fz, gear_fz_right_N=self._fz, gear_mu_left=config.mu_left, gear_mu_right=config.mu_right,
        ))  # fmt: skip
        self._numbers = k
        # [left slip integrator, right slip integrator, deceleration trim, yaw-moment integrator]
        self._loops = np.zeros(4)

    @property
    def numbers(self) -> np.ndarray:
        """What the kernels read (``BrakingNumbers`` flattened, ``B_*``), as they take it."""
        return self._numbers

    def observe(self, meas: Measurement) -> None:
        """Where each main gear is and what it carries, from this period's measurement: the
        surface under it (lateral position and heading), its load (the accelerations' transfer),
        hence the most braking force it can give. ``yaw_moment_bounds_Nm`` and ``step`` use it."""
        _observe(self._numbers, meas.lateral_position_m, meas.heading_rad, meas.longitudinal_accel_mps2,
                 meas.lateral_accel_mps2)  # fmt: skip

    def yaw_moment_bounds_Nm(self, v_ref_mps: float) -> tuple[float, float]:
        """(lowest, highest) braking yaw moment the main gears can give at this speed, each
        gear's force within [0, mu Fz] on the surface under it, braking given up down to the
        policy's floor at most; widened to include 0 (symmetric braking is always allowed)."""
        return yaw_moment_bounds(self._numbers, v_ref_mps)

    def split(self, need_N: float, yaw_moment_Nm: float) -> tuple[float, float]:
        """(left, right) braking force for a total ``need_N`` and a yaw moment c (F_l - F_r),
        under the policy: the difference d = Mt/c is clipped to what friction and the floor
        allow, then the total is the need or the largest total that difference leaves,
        whichever is smaller (but at least |d|, so neither force goes negative)."""
        return _policy_split(self._numbers, need_N, yaw_moment_Nm / self.ac.half_track_m)

    def needed_force_N(self, v_ref_mps: float) -> float:
        """Braking force of both main gears that gives the target deceleration at this speed."""
        return needed_force(self._numbers, v_ref_mps)

    def measured_yaw_moment_Nm(self, meas: Measurement) -> float:
        """The yaw moment the main gears give now, from the measured wheel slips through the tyre
        model on the surfaces and loads ``observe`` found: what the last command delivered."""
        return measured_yaw_moment(self._numbers, meas.ground_speed_mps, meas.left_wheel_speed_radps,
                                   meas.right_wheel_speed_radps, meas.yaw_rate_radps)  # fmt: skip

    def step(self, t_s: float, meas: Measurement, yaw_moment_cmd_Nm: float) -> BrakeCommand:
        """This period's torques delivering ``yaw_moment_cmd_Nm`` (call ``observe`` first): the
        policy's force split, shifted by the yaw-moment loop; each gear's target slip from the
        tyre curve at its surface and load; a feed-forward torque R F and PI slip loops on the
        measured wheel speeds against the measured ground speed (held below
        ``min_slip_speed_mps``, where wheel-speed slip is too coarse). Compiled: ``_deliver``."""
        t_l, t_r, s_l, s_r, m_est, given_up = _deliver(
            self._numbers, self._loops, meas.ground_speed_mps, meas.left_wheel_speed_radps,
            meas.right_wheel_speed_radps, meas.yaw_rate_radps, meas.longitudinal_accel_mps2, yaw_moment_cmd_Nm)  # fmt: skip
        self._last = BrakeCommand(t_l, t_r, s_l, s_r, m_est, given_up)
        return self._last

    def study_step(self, t_s: float, meas: Measurement, yaw_moment_cmd_Nm: float = 0.0) -> BrakeCommand:
        """The study's brakes: eq. (20), Mt* shifting the force split (within
        ``study_bounds_Nm``), both gears at one slip scale kappa (``_kappa``) with the deceleration
        trim, each side's force from the runway half it is assigned, a feed-forward torque from
        the tyre model at the target slip, and the same PI slip loops. On a split this yaws the
        aircraft at Mt* = 0: the disturbance the study's pilot fights. Compiled: ``_study_step``."""
        t_l, t_r, s_l, s_r = _study_step(self._numbers, self._loops, meas.nose_wheel_speed_radps, meas.left_wheel_speed_radps,
                                         meas.right_wheel_speed_radps, meas.yaw_rate_radps, meas.longitudinal_accel_mps2,
                                         yaw_moment_cmd_Nm)  # fmt: skip
        self._last = BrakeCommand(t_l, t_r, s_l, s_r)
        return self._last

    def study_bounds_Nm(self, v_ref_mps: float) -> tuple[float, float]:
        """The Mt* eq. (20)'s split can shift while the total stays what the target deceleration
        needs, each side's force within [0, mu Fz] of its runway half; widened to include 0."""
        return _study_bounds(self._numbers, v_ref_mps)

    def safe(self) -> BrakeCommand:
        """Measurements not to be trusted: both gears at the mean of the last good torques.

        Symmetric, so it yaws the aircraft no more than the runway does; nothing integrates
        (the slip loops and the deceleration trim hold), since the inputs they would integrate
        are the untrusted ones. ``step`` resumes from where they stood."""
        mean = 0.5 * (self._last.left_Nm + self._last.right_Nm)
        return BrakeCommand(left_Nm=mean, right_Nm=mean, target_slip_left=0.0, target_slip_right=0.0)


def safe_command(braking: BrakingFunction) -> Command:
    """Inputs not valid: rudder neutral, Mt* = 0, both brakes at the mean of the last good pair."""
    b = braking.safe()
    return Command(
        rudder_cmd_rad=0.0, brake_left_Nm=b.left_Nm, brake_right_Nm=b.right_Nm, yaw_moment_cmd_Nm=0.0,
        mode=Mode.SAFE, faults=Fault.SENSOR_INVALID,
    )  # fmt: skip
