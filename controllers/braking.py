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

import math
from dataclasses import dataclass

import numpy as np

from controllers.types import Command, Fault, Measurement, Mode
from plant.jit import njit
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
        # everything the kernels read, by the B_* indices; the B_GEAR_* entries follow the
        # aircraft (``observe``), the rest are fixed
        k = np.zeros(B_COUNT)
        k[B_MASS], k[B_DECEL], k[B_DRAG], k[B_ROLLING] = aircraft.mass_kg, config.target_decel_mps2, self._drag_k, self._rolling_N
        k[B_FMAX_L], k[B_FMAX_R], k[B_FZ], k[B_C] = self._fmax_l, self._fmax_r, self._fz, aircraft.half_track_m
        k[B_R_NOSE], k[B_R_MAIN] = aircraft.nose_gear.rolling_radius_m, gear.rolling_radius_m
        k[B_SPEAK_L], k[B_SPEAK_R], k[B_MU_L], k[B_MU_R] = self._speak_l, self._speak_r, config.mu_left, config.mu_right
        k[B_DT], k[B_TRIM_RATE], k[B_MIN_SLIP_SPEED] = config.control_period_s, config.decel_trim_per_s, config.min_slip_speed_mps
        k[B_KI], k[B_KP], k[B_T_MAX] = self._ki, self._kp, gear.max_brake_torque_Nm
        k[B_CURVE:B_CURVE + 4] = self._curve
        k[B_A], k[B_B], k[B_H], k[B_G] = aircraft.nose_to_cg_m, aircraft.main_to_cg_m, aircraft.cg_height_m, aircraft.gravity_mps2
        k[B_MIN_DECEL], k[B_YAW_KI], k[B_PEAK0] = config.min_decel_mps2, config.yaw_loop_per_s, self._peak0
        k[B_SLIP_SHARE] = config.peak_slip_share
        # the force at that share of the peak slip, over the peak's (the same on any mu: eq. 13)
        mu0 = gear.longitudinal.mu0
        k[B_USABLE] = pure(*self._curve, config.peak_slip_share * self._peak0, 1.0, mu0) / mu0
        k[B_GEAR_FMAX_L], k[B_GEAR_FMAX_R] = gear_most_N(k, config.mu_left, self._fz), gear_most_N(k, config.mu_right, self._fz)
        k[B_GEAR_FZ_L], k[B_GEAR_FZ_R] = self._fz, self._fz
        k[B_GEAR_MU_L], k[B_GEAR_MU_R] = config.mu_left, config.mu_right
        self._numbers = k
        # [left slip integrator, right slip integrator, deceleration trim, yaw-moment integrator]
        self._loops = np.zeros(4)

    @property
    def numbers(self) -> np.ndarray:
        """What the kernels read (``B_*``), as they take it."""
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


# BrakingFunction.numbers, by name
(B_MASS, B_DECEL, B_DRAG, B_ROLLING, B_FMAX_L, B_FMAX_R, B_C, B_R_NOSE, B_R_MAIN, B_SPEAK_L, B_SPEAK_R, B_FZ,
 B_MU_L, B_MU_R, B_DT, B_TRIM_RATE, B_MIN_SLIP_SPEED, B_KI, B_KP, B_T_MAX, B_CURVE) = range(21)  # fmt: skip
(B_A, B_B, B_H, B_G, B_MIN_DECEL, B_YAW_KI, B_PEAK0, B_SLIP_SHARE, B_USABLE,
 B_GEAR_FMAX_L, B_GEAR_FMAX_R, B_GEAR_FZ_L, B_GEAR_FZ_R, B_GEAR_MU_L, B_GEAR_MU_R) = range(B_CURVE + 4, B_CURVE + 19)  # fmt: skip
B_COUNT = B_GEAR_MU_R + 1


@njit
def needed_force(numbers, v_ref_mps):
    """BrakingFunction.needed_force_N on ``BrakingFunction.numbers``."""
    need = numbers[B_MASS] * numbers[B_DECEL] - numbers[B_DRAG] * v_ref_mps * v_ref_mps - numbers[B_ROLLING]
    return max(need, 0.0)


@njit
def _observe(k, y_m, heading_rad, ax_mps2, ay_mps2):
    m, a, b, c, h, g = k[B_MASS], k[B_A], k[B_B], k[B_C], k[B_H], k[B_G]
    fz_main = (m * g * a + m * ax_mps2 * h) / (a + b)  # the plant's load transfer (plant/kernel.py)
    roll = m * ay_mps2 * h / (2.0 * c)
    fz_l, fz_r = max(0.5 * fz_main - roll, 0.0), max(0.5 * fz_main + roll, 0.0)
    sin_h, cos_h = math.sin(heading_rad), math.cos(heading_rad)
    mu_l = k[B_MU_L] if y_m - b * sin_h + c * cos_h >= 0.0 else k[B_MU_R]  # the half under each gear
    mu_r = k[B_MU_L] if y_m - b * sin_h - c * cos_h >= 0.0 else k[B_MU_R]
    k[B_GEAR_FZ_L], k[B_GEAR_FZ_R], k[B_GEAR_MU_L], k[B_GEAR_MU_R] = fz_l, fz_r, mu_l, mu_r
    k[B_GEAR_FMAX_L], k[B_GEAR_FMAX_R] = gear_most_N(k, mu_l, fz_l), gear_most_N(k, mu_r, fz_r)


@njit
def gear_most_N(k, mu, fz):
    """The most braking force a main gear is asked for: its tyre's peak, mu Fz (eq. 13), at the
    slip the rig's brakes hold it to (``peak_slip_share``)."""
    return k[B_USABLE] * mu * fz


@njit
def _d_limits(k, need):
    """The force difference d = F_l - F_r the gears can give under the policy: each force in
    [0, mu Fz]; the total the difference leaves, min(2 F_l,max - d, 2 F_r,max + d), at least
    the floor (the floor, the need and symmetric braking's most, whichever is least: a moment
    gives up braking, friction's own shortfall is not its doing); and with the floor at the
    need (deceleration first) no more than the need either."""
    fl, fr = k[B_GEAR_FMAX_L], k[B_GEAR_FMAX_R]
    floor = min(k[B_MASS] * k[B_MIN_DECEL], need, 2.0 * min(fl, fr))
    d_lo, d_hi = max(-fr, floor - 2.0 * fr), min(fl, 2.0 * fl - floor)
    if k[B_MASS] * k[B_MIN_DECEL] >= need:
        d_lo, d_hi = max(d_lo, -need), min(d_hi, need)
    return d_lo, d_hi


@njit
def yaw_moment_bounds(numbers, v_ref_mps):
    """BrakingFunction.yaw_moment_bounds_Nm on ``BrakingFunction.numbers``."""
    d_lo, d_hi = _d_limits(numbers, needed_force(numbers, v_ref_mps))
    c = numbers[B_C]
    return c * min(d_lo, 0.0), c * max(d_hi, 0.0)


@njit
def _policy_split(k, need_N, d):
    d_lo, d_hi = _d_limits(k, need_N)
    d = min(max(d, min(d_lo, 0.0)), max(d_hi, 0.0))
    fl, fr = k[B_GEAR_FMAX_L], k[B_GEAR_FMAX_R]
    most = min(2.0 * fl - d, 2.0 * fr + d)  # the largest total this difference leaves
    total = max(min(need_N, most), abs(d))
    return 0.5 * (total + d), 0.5 * (total - d)


@njit
def _gear_force(k, slip, fz, mu):
    return pure(k[B_CURVE], k[B_CURVE + 1], k[B_CURVE + 2], k[B_CURVE + 3], slip, fz, mu)


@njit
def _slip_for(k, force, fz, mu):
    """The slip at which a gear on ``mu`` under load ``fz`` brakes with ``force``: the tyre curve
    inverted below the slip the brakes hold to (``peak_slip_share`` of the peak; eq. 13: the
    peak slip scales with mu), by bisection."""
    peak = k[B_SLIP_SHARE] * k[B_PEAK0] * mu / k[B_CURVE + 3]
    if force <= 0.0 or fz <= 0.0:
        return 0.0
    if force >= _gear_force(k, peak, fz, mu):
        return peak
    lo, hi = 0.0, peak
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if _gear_force(k, mid, fz, mu) < force:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@njit
def _slip_pi(k, loops, e_l, e_r):
    """The slip loops' PI torques on the slip errors; the integrators (``loops[0:2]``) in place,
    each within the brake's torque."""
    dt, t_max = k[B_DT], k[B_T_MAX]
    loops[0] = min(max(loops[0] + k[B_KI] * e_l * dt, -t_max), t_max)
    loops[1] = min(max(loops[1] + k[B_KI] * e_r * dt, -t_max), t_max)
    return k[B_KP] * e_l + loops[0], k[B_KP] * e_r + loops[1]


@njit
def _measured_slips(k, v_ref, left_radps, right_radps, yaw_rate_radps):
    """Each main gear's slip from its wheel speed, against the measured ground speed at the gear
    (``v_ref`` is the reference point's; the yaw rate moves each gear by c r)."""
    r_m, c = k[B_R_MAIN], k[B_C]
    yaw = c * yaw_rate_radps
    return 1.0 - left_radps * r_m / max(v_ref - yaw, 0.5), 1.0 - right_radps * r_m / max(v_ref + yaw, 0.5)


@njit
def _moment_from_slips(k, slip_l, slip_r):
    """c (F_l - F_r) the tyre model gives at these slips on the surfaces and loads observed."""
    return k[B_C] * (_gear_force(k, max(slip_l, 0.0), k[B_GEAR_FZ_L], k[B_GEAR_MU_L])
                     - _gear_force(k, max(slip_r, 0.0), k[B_GEAR_FZ_R], k[B_GEAR_MU_R]))  # fmt: skip


@njit
def measured_yaw_moment(k, ground_speed_mps, left_radps, right_radps, yaw_rate_radps):
    """The braking yaw moment the gears give now, from the measured wheel and ground speeds (0
    below the speed where slip is too coarse to read)."""
    if ground_speed_mps < k[B_MIN_SLIP_SPEED]:
        return 0.0
    slip_l, slip_r = _measured_slips(k, ground_speed_mps, left_radps, right_radps, yaw_rate_radps)
    return _moment_from_slips(k, slip_l, slip_r)


@njit
def _deliver(k, loops, ground_speed_mps, left_radps, right_radps, yaw_rate_radps, long_accel_mps2, yaw_moment_cmd_Nm):
    """BrakingFunction.step on its numbers; ``loops`` in place. Returns (left torque, right
    torque, left target slip, right target slip, delivered yaw moment estimate, force given up)."""
    r_m, c, dt, t_max = k[B_R_MAIN], k[B_C], k[B_DT], k[B_T_MAX]
    fz_l, fz_r, mu_l, mu_r = k[B_GEAR_FZ_L], k[B_GEAR_FZ_R], k[B_GEAR_MU_L], k[B_GEAR_MU_R]
    v_ref = ground_speed_mps
    need = needed_force(k, v_ref) * (1.0 + loops[2])
    f_l, f_r = _policy_split(k, need, (yaw_moment_cmd_Nm + loops[3]) / c)
    given_up = need - f_l - f_r
    given_up = given_up if given_up > 1e-9 * need else 0.0  # not the split's rounding
    s_l, s_r = _slip_for(k, f_l, fz_l, mu_l), _slip_for(k, f_r, fz_r, mu_r)
    t_l, t_r = r_m * f_l, r_m * f_r
    m_est = 0.0
    if v_ref >= k[B_MIN_SLIP_SPEED]:
        if given_up == 0.0:  # the trim holds the target; braking given up for direction is meant
            target = k[B_DECEL]
            loops[2] = min(max(loops[2] + k[B_TRIM_RATE] * (target + long_accel_mps2) / target * dt, -0.5), 1.0)
        meas_l, meas_r = _measured_slips(k, v_ref, left_radps, right_radps, yaw_rate_radps)
        pi_l, pi_r = _slip_pi(k, loops, s_l - meas_l, s_r - meas_r)
        t_l += pi_l
        t_r += pi_r
        # the yaw moment the gears give, from the measured slips through the tyre model; its
        # error integrates into the difference, held while the difference is at its limit
        m_est = _moment_from_slips(k, meas_l, meas_r)
        step = k[B_YAW_KI] * (yaw_moment_cmd_Nm - m_est) * dt
        d_lo, d_hi = _d_limits(k, need)
        d_now = (yaw_moment_cmd_Nm + loops[3]) / c
        if (step > 0.0 and d_now < d_hi) or (step < 0.0 and d_now > d_lo):
            loops[3] += step
        loops[3] = min(max(loops[3], -c * (k[B_GEAR_FMAX_L] + k[B_GEAR_FMAX_R])), c * (k[B_GEAR_FMAX_L] + k[B_GEAR_FMAX_R]))
    else:
        t_l += loops[0]
        t_r += loops[1]
    return min(max(t_l, 0.0), t_max), min(max(t_r, 0.0), t_max), s_l, s_r, m_est, given_up


@njit
def _study_bounds(k, v_ref_mps):
    need = needed_force(k, v_ref_mps)
    fl, fr = k[B_FMAX_L], k[B_FMAX_R]
    if need <= fl + fr:  # d = F_l - F_r with F_l + F_r = need, both within [0, mu Fz]
        d_lo, d_hi = max(-need, need - 2.0 * fr), min(need, 2.0 * fl - need)
    else:  # friction cannot give the need: both at their peak
        d_lo = d_hi = fl - fr
    return k[B_C] * min(d_lo, 0.0), k[B_C] * max(d_hi, 0.0)


@njit
def _split(k, need_N, yaw_moment_Nm):
    fl, fr = k[B_FMAX_L], k[B_FMAX_R]
    d = min(max(yaw_moment_Nm / k[B_C], -fr), fl)
    most = 2.0 * min(fr, fl - d) + d if d >= 0.0 else 2.0 * min(fl, fr + d) - d
    total = max(min(need_N, most), abs(d))
    return 0.5 * (total + d), 0.5 * (total - d)


@njit
def _force(k, slip, mu):
    return pure(k[B_CURVE], k[B_CURVE + 1], k[B_CURVE + 2], k[B_CURVE + 3], slip, k[B_FZ], mu)


@njit
def _kappa(k, base_l, base_r, need):
    if need <= 0.0:
        return 0.0
    return _bisect_kappa(k[B_CURVE], k[B_CURVE + 1], k[B_CURVE + 2], k[B_CURVE + 3], k[B_FZ], base_l, base_r,
                         k[B_SPEAK_L], k[B_SPEAK_R], k[B_MU_L], k[B_MU_R], need)  # fmt: skip


@njit
def _study_step(k, loops, nose_radps, left_radps, right_radps, yaw_rate_radps, long_accel_mps2, yaw_moment_cmd_Nm):
    """BrakingFunction.study_step on its numbers; ``loops`` (slip integrators, trim) in place.
    Returns (left torque, right torque, left target slip, right target slip)."""
    r_m, dt, t_max = k[B_R_MAIN], k[B_DT], k[B_T_MAX]
    v_ref = nose_radps * k[B_R_NOSE]  # nose wheels are unbraked
    need = needed_force(k, v_ref)
    f_l, f_r = _split(k, need, yaw_moment_cmd_Nm)
    base_l = f_l / k[B_FMAX_L] * k[B_SPEAK_L]  # eq. (20) with kappa = 1
    base_r = f_r / k[B_FMAX_R] * k[B_SPEAK_R]

    kappa = _kappa(k, base_l, base_r, need) * (1.0 + loops[2])
    s_l = min(kappa * base_l, k[B_SPEAK_L])
    s_r = min(kappa * base_r, k[B_SPEAK_R])
    ff_l = r_m * _force(k, s_l, k[B_MU_L])
    ff_r = r_m * _force(k, s_r, k[B_MU_R])

    if v_ref >= k[B_MIN_SLIP_SPEED]:
        decel = -long_accel_mps2
        target = k[B_DECEL]
        loops[2] += k[B_TRIM_RATE] * (target - decel) / target * dt
        loops[2] = min(max(loops[2], -0.5), 1.0)
        meas_l, meas_r = _measured_slips(k, v_ref, left_radps, right_radps, yaw_rate_radps)  # against the nose wheel
        pi_l, pi_r = _slip_pi(k, loops, s_l - meas_l, s_r - meas_r)
        t_l = ff_l + pi_l
        t_r = ff_r + pi_r
    else:
        t_l = ff_l + loops[0]
        t_r = ff_r + loops[1]
    return min(max(t_l, 0.0), t_max), min(max(t_r, 0.0), t_max), s_l, s_r


@njit
def _bisect_kappa(b, c, e, mu0, fz, base_l, base_r, speak_l, speak_r, mu_l, mu_r, need):
    """Bisection for kappa in [0, 3] (above 1: eq. (20) literally would under-brake, which it
    seldom does); 26 halvings resolve it to 4e-8, far below what a wheel's slip loop tracks."""
    lo, hi = 0.0, 3.0
    for _ in range(26):
        mid = 0.5 * (lo + hi)
        total = pure(b, c, e, mu0, min(mid * base_l, speak_l), fz, mu_l) + pure(b, c, e, mu0, min(mid * base_r, speak_r), fz, mu_r)
        if total < need:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def safe_command(braking: BrakingFunction) -> Command:
    """Inputs not valid: rudder neutral, Mt* = 0, both brakes at the mean of the last good pair."""
    b = braking.safe()
    return Command(
        rudder_cmd_rad=0.0, brake_left_Nm=b.left_Nm, brake_right_Nm=b.right_Nm, yaw_moment_cmd_Nm=0.0,
        mode=Mode.SAFE, faults=Fault.SENSOR_INVALID,
    )  # fmt: skip
