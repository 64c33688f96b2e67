"""The braking function's compiled half: its numbers as one flat array (``BrakingNumbers``,
``B_*``) and the kernels ``controllers.braking.BrakingFunction`` calls each period (the
policy's split, the slip loops, the study's eq. (20) brakes). See ``controllers/braking.py``
for the model and the policy."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from plant.flat import size, slots, wide
from plant.jit import njit
from plant.tyre import pure


@dataclass(frozen=True)
class BrakingNumbers:
    """What the braking kernels read of an aircraft and a ``BrakingConfig`` (built by
    ``BrakingFunction``); the field order is the array's (``plant.flat``), the ``gear_*``
    entries are rewritten each period by ``_observe``."""

    mass_kg: float
    decel_mps2: float  # the target deceleration
    drag_N_per_mps2: float  # 1/2 rho Cd S
    rolling_N: float  # the main gears' rolling resistance at the aircraft's weight
    fmax_left_N: float  # mu Fz of each runway half at the load the target deceleration leaves (the study's brakes)
    fmax_right_N: float
    half_track_m: float  # c
    nose_radius_m: float
    main_radius_m: float
    peak_slip_left: float  # eq. (13) on each half
    peak_slip_right: float
    fz_N: float  # each main gear's load at the target deceleration
    mu_left: float
    mu_right: float
    dt_s: float  # the control period
    trim_rate_per_s: float
    min_slip_speed_mps: float
    slip_ki_Nm: float
    slip_kp_Nm: float
    max_torque_Nm: float
    curve: tuple = wide(4)  # the main gear's longitudinal curve: B, C, E, mu0
    nose_to_cg_m: float  # a
    main_to_cg_m: float  # b
    cg_height_m: float  # h
    gravity_mps2: float
    min_decel_mps2: float  # the policy's floor
    yaw_ki_per_s: float
    peak_slip0: float  # the curve's peak slip at mu0
    slip_share: float  # the share of the peak slip the brakes hold a gear to
    usable: float  # the force at that slip over the peak's
    gear_fmax_left_N: float  # what each gear can give now, its load and the surface under it
    gear_fmax_right_N: float
    gear_fz_left_N: float
    gear_fz_right_N: float
    gear_mu_left: float
    gear_mu_right: float


(B_MASS, B_DECEL, B_DRAG, B_ROLLING, B_FMAX_L, B_FMAX_R, B_C, B_R_NOSE, B_R_MAIN, B_SPEAK_L, B_SPEAK_R, B_FZ, B_MU_L, B_MU_R,
 B_DT, B_TRIM_RATE, B_MIN_SLIP_SPEED, B_KI, B_KP, B_T_MAX, B_CURVE, B_A, B_B, B_H, B_G, B_MIN_DECEL, B_YAW_KI, B_PEAK0,
 B_SLIP_SHARE, B_USABLE, B_GEAR_FMAX_L, B_GEAR_FMAX_R, B_GEAR_FZ_L, B_GEAR_FZ_R, B_GEAR_MU_L,
 B_GEAR_MU_R) = slots(BrakingNumbers, *(f.name for f in fields(BrakingNumbers)))  # fmt: skip
B_COUNT = size(BrakingNumbers)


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
