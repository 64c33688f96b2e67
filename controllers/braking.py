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

Differences from the paper, and why: eq. (20) adds Mt*/c to one gear only, which changes the
deceleration with Mt*; here +Mt*/(2c) and -Mt*/(2c) go to the two gears so the deceleration
holds. The adhesion of each side is assumed known, as in the paper (Section 3.2).
"""

from __future__ import annotations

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


@dataclass(frozen=True, slots=True)
class BrakeCommand:
    left_Nm: float
    right_Nm: float
    target_slip_left: float
    target_slip_right: float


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
        self._int_l = 0.0
        self._int_r = 0.0
        self._trim = 0.0
        self._last = BrakeCommand(0.0, 0.0, 0.0, 0.0)
        # everything the kernels read, in the order of the B_* indices
        self._numbers = np.array([
            aircraft.mass_kg, config.target_decel_mps2, self._drag_k, self._rolling_N, self._fmax_l, self._fmax_r,
            aircraft.half_track_m, aircraft.nose_gear.rolling_radius_m, gear.rolling_radius_m, self._speak_l,
            self._speak_r, self._fz, config.mu_left, config.mu_right, config.control_period_s, config.decel_trim_per_s,
            config.min_slip_speed_mps, self._ki, self._kp, gear.max_brake_torque_Nm, *self._curve,
        ])  # fmt: skip
        self._loops = np.zeros(3)  # [left slip integrator, right slip integrator, deceleration trim]

    def yaw_moment_bounds_Nm(self, v_ref_mps: float) -> tuple[float, float]:
        """(lowest, highest) Mt the split gives while the total braking force stays what the
        target deceleration needs, each gear's force within [0, mu Fz]; widened to include 0.

        Where the low side cannot carry half the force, keeping the deceleration would force a
        yaw moment toward the dry side: the aircraft would be steered off to keep braking. So
        0 (symmetric braking, less deceleration) is always allowed; ``split`` gives direction
        priority over deceleration.
        """
        return yaw_moment_bounds(self.numbers, v_ref_mps)

    @property
    def numbers(self) -> np.ndarray:
        """What ``yaw_moment_bounds`` needs, as the compiled kernels take it."""
        return self._numbers

    def split(self, need_N: float, yaw_moment_Nm: float) -> tuple[float, float]:
        """(left, right) braking force for a total ``need_N`` and a yaw moment c (F_l - F_r).

        The yaw moment comes first: the difference d = Mt/c is clipped to what friction allows,
        then the total is the need or the largest total that difference leaves, whichever is
        smaller (but at least |d|, so neither force goes negative)."""
        return _split(self._numbers, need_N, yaw_moment_Nm)

    def needed_force_N(self, v_ref_mps: float) -> float:
        """Braking force of both main gears that gives the target deceleration at this speed."""
        return needed_force(self._numbers, v_ref_mps)

    def _force(self, slip: float, mu: float) -> float:
        return _force(self._numbers, slip, mu)

    def step(self, t_s: float, meas: Measurement, yaw_moment_cmd_Nm: float) -> BrakeCommand:
        """This period's torques: the force split of ``split``, eq. (20)'s target slips scaled by
        kappa (``_kappa``) and the deceleration trim, a feed-forward torque from the tyre model
        at the target slip, and PI slip loops on the measured wheel speeds (held below
        ``min_slip_speed_mps``, where wheel-speed slip is too coarse). Compiled: ``_step``."""
        t_l, t_r, s_l, s_r = _step(self._numbers, self._loops, meas.nose_wheel_speed_radps, meas.left_wheel_speed_radps,
                                   meas.right_wheel_speed_radps, meas.yaw_rate_radps, meas.longitudinal_accel_mps2,
                                   yaw_moment_cmd_Nm)  # fmt: skip
        self._last = BrakeCommand(left_Nm=t_l, right_Nm=t_r, target_slip_left=s_l, target_slip_right=s_r)
        return self._last

    def safe(self) -> BrakeCommand:
        """Measurements not to be trusted: both gears at the mean of the last good torques.

        Symmetric, so it yaws the aircraft no more than the runway does; nothing integrates
        (the slip loops and the deceleration trim hold), since the inputs they would integrate
        are the untrusted ones. ``step`` resumes from where they stood."""
        mean = 0.5 * (self._last.left_Nm + self._last.right_Nm)
        return BrakeCommand(left_Nm=mean, right_Nm=mean, target_slip_left=0.0, target_slip_right=0.0)

    def _kappa(self, base_l: float, base_r: float, need: float) -> float:
        """The common slip scale at which the tyre model gives the needed total force."""
        return _kappa(self._numbers, base_l, base_r, need)


# BrakingFunction.numbers, by name
(B_MASS, B_DECEL, B_DRAG, B_ROLLING, B_FMAX_L, B_FMAX_R, B_C, B_R_NOSE, B_R_MAIN, B_SPEAK_L, B_SPEAK_R, B_FZ,
 B_MU_L, B_MU_R, B_DT, B_TRIM_RATE, B_MIN_SLIP_SPEED, B_KI, B_KP, B_T_MAX, B_CURVE) = range(21)  # fmt: skip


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
def _step(k, loops, nose_radps, left_radps, right_radps, yaw_rate_radps, long_accel_mps2, yaw_moment_cmd_Nm):
    """BrakingFunction.step on its numbers; ``loops`` (slip integrators, trim) in place.
    Returns (left torque, right torque, left target slip, right target slip)."""
    r_m, c, dt, t_max = k[B_R_MAIN], k[B_C], k[B_DT], k[B_T_MAX]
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
        yaw = c * yaw_rate_radps
        meas_l = 1.0 - left_radps * r_m / max(v_ref - yaw, 0.5)
        meas_r = 1.0 - right_radps * r_m / max(v_ref + yaw, 0.5)
        e_l, e_r = s_l - meas_l, s_r - meas_r
        loops[0] = min(max(loops[0] + k[B_KI] * e_l * dt, -t_max), t_max)
        loops[1] = min(max(loops[1] + k[B_KI] * e_r * dt, -t_max), t_max)
        t_l = ff_l + k[B_KP] * e_l + loops[0]
        t_r = ff_r + k[B_KP] * e_r + loops[1]
    else:
        t_l = ff_l + loops[0]
        t_r = ff_r + loops[1]
    return min(max(t_l, 0.0), t_max), min(max(t_r, 0.0), t_max), s_l, s_r


@njit
def needed_force(numbers, v_ref_mps):
    """BrakingFunction.needed_force_N on ``BrakingFunction.numbers``."""
    need = numbers[0] * numbers[1] - numbers[2] * v_ref_mps * v_ref_mps - numbers[3]
    return max(need, 0.0)


@njit
def yaw_moment_bounds(numbers, v_ref_mps):
    """BrakingFunction.yaw_moment_bounds_Nm on ``BrakingFunction.numbers``."""
    need = needed_force(numbers, v_ref_mps)
    fl, fr, c = numbers[4], numbers[5], numbers[6]
    if need <= fl + fr:  # d = F_l - F_r with F_l + F_r = need, both within [0, mu Fz]
        d_lo, d_hi = max(-need, need - 2.0 * fr), min(need, 2.0 * fl - need)
    else:  # friction cannot give the need: both at their peak
        d_lo = d_hi = fl - fr
    return c * min(d_lo, 0.0), c * max(d_hi, 0.0)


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
