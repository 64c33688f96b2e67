"""The braking function's allocation: Mt* and the deceleration, within friction, under the policy."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.braking import BrakingConfig, BrakingFunction
from controllers.types import Measurement
from plant.presets import A320

C = A320.half_track_m


def _bf(mu_l: float, mu_r: float, min_decel: float = 0.0) -> BrakingFunction:
    return BrakingFunction(A320, BrakingConfig(target_decel_mps2=2.0, mu_left=mu_l, mu_right=mu_r, min_decel_mps2=min_decel))


def _meas(y_m: float = 0.0, heading_rad: float = 0.0, ax: float = -2.0, ay: float = 0.0) -> Measurement:
    w = 60.0 / A320.main_gear.rolling_radius_m
    return Measurement(60.0 / A320.nose_gear.rolling_radius_m, w, w, 0.0, ax, ay, y_m, heading_rad, 60.0)


def _gear_max(bf: BrakingFunction) -> tuple[float, float]:
    from controllers.braking_kernel import B_GEAR_FMAX_L, B_GEAR_FMAX_R

    return bf.numbers[B_GEAR_FMAX_L], bf.numbers[B_GEAR_FMAX_R]


@settings(deadline=None)  # the first example compiles the braking kernels (numba), seconds under load
@given(mu_r=st.floats(0.05, 0.9), mt=st.floats(-8e5, 8e5), v=st.floats(3.0, 80.0), floor=st.floats(0.0, 2.0))
def test_split_stays_within_friction_and_gives_mt_inside_bounds(mu_r, mt, v, floor):
    bf = _bf(0.9, mu_r, floor)
    bf.observe(_meas())
    fmax_l, fmax_r = _gear_max(bf)
    need = bf.needed_force_N(v)
    fl, fr = bf.split(need, mt)
    assert -1e-6 <= fl <= fmax_l + 1e-6 and -1e-6 <= fr <= fmax_r + 1e-6, (fl, fr, fmax_l, fmax_r)
    lo, hi = bf.yaw_moment_bounds_Nm(v)
    assert lo <= 0.0 <= hi
    if lo <= mt <= hi:
        assert C * (fl - fr) == pytest.approx(mt, abs=1e-3), "a moment inside the bounds is given exactly"
    assert fl + fr <= max(need, abs(fl - fr)) + 1e-6, "never more braking than needed, except to make the moment"
    # a moment gives up braking down to the floor at most; where symmetric braking cannot
    # reach the floor (a wet side), the moment takes nothing away from what it gives
    floor_N = min(A320.mass_kg * floor, need, 2 * min(fmax_l, fmax_r))
    if lo <= mt <= hi:
        assert fl + fr >= floor_N - 1e-3, f"the policy's floor: total {fl + fr:.0f} N under {floor_N:.0f} N"


def test_runway_first_the_bounds_are_what_the_gears_can_give():
    """0.9/0.1, the default policy: the whole range each gear's friction allows, though the wet
    side cannot carry half the need; Mt* = 0 brakes both gears alike and does not yaw."""
    bf = _bf(0.9, 0.1)
    bf.observe(_meas())
    fmax_l, fmax_r = _gear_max(bf)
    need = bf.needed_force_N(50.0)
    assert need / 2 > fmax_r, "the case must saturate the wet side"
    lo, hi = bf.yaw_moment_bounds_Nm(50.0)
    assert lo == pytest.approx(-C * fmax_r) and hi == pytest.approx(C * fmax_l), (lo, hi)
    fl, fr = bf.split(need, 0.0)
    assert fl == pytest.approx(fr) and fr == pytest.approx(fmax_r), (fl, fr)


def test_deceleration_first_keeps_the_need_inside_the_bounds():
    """The floor at the target: only the moments that leave the whole need (the study's bounds)."""
    bf = _bf(0.9, 0.3, min_decel=2.0)
    bf.observe(_meas())
    need = bf.needed_force_N(40.0)
    lo, hi = bf.yaw_moment_bounds_Nm(40.0)
    assert lo < 0.0 < hi
    for mt in (lo, 0.5 * lo, 0.0, 0.5 * hi, hi):
        fl, fr = bf.split(need, mt)
        assert fl + fr == pytest.approx(need), f"Mt {mt:.0f}: total {fl + fr:.0f} N, need {need:.0f} N"
    wide = _bf(0.9, 0.3)
    wide.observe(_meas())
    w_lo, w_hi = wide.yaw_moment_bounds_Nm(40.0)
    assert w_lo < lo and w_hi > hi, "runway first allows more moment than deceleration first"


def test_each_gear_brakes_on_the_surface_under_it():
    """5 m left of the centre line on 0.9/0.3 both main gears are on the dry half; turned 90 deg
    (an absurd heading, but a clear geometry) the right gear is behind the left one."""
    bf = _bf(0.9, 0.3)
    bf.observe(_meas(y_m=5.0))
    fmax_l, fmax_r = _gear_max(bf)
    assert fmax_l == pytest.approx(fmax_r, rel=1e-9), "both on the dry side"
    bf.observe(_meas(y_m=-5.0))
    assert _gear_max(bf)[0] == pytest.approx(_gear_max(bf)[1], rel=1e-9), "both on the wet side"
    bf.observe(_meas(y_m=0.0))
    fmax_l, fmax_r = _gear_max(bf)
    assert fmax_l / fmax_r == pytest.approx(3.0), "one gear on each"


def test_the_loads_follow_the_measured_lateral_acceleration():
    """Turning left (ay > 0) loads the right gear, as the plant's roll transfer does."""
    bf = _bf(0.9, 0.9)
    bf.observe(_meas(ay=1.0))
    fmax_l, fmax_r = _gear_max(bf)
    roll = A320.mass_kg * 1.0 * A320.cg_height_m / (2 * C)
    assert fmax_r - fmax_l == pytest.approx(2 * 0.9 * roll * _usable(bf), rel=1e-9)
    assert not math.isclose(fmax_l, fmax_r)


def _usable(bf) -> float:
    from controllers.braking_kernel import B_USABLE

    return bf.numbers[B_USABLE]


def test_the_most_a_gear_is_asked_is_its_tyre_at_the_slip_the_brakes_hold_to():
    """mu Fz times the tyre's force at 0.8 of its peak slip over its peak: 98 % on this curve,
    on any surface (eq. 13 scales force and slip alike)."""
    from plant.tyre import pure_force

    bf = _bf(0.9, 0.3)
    tyre = A320.main_gear.longitudinal
    for mu in (0.9, 0.3, 0.05):
        peak = tyre.peak_slip * mu / tyre.mu0
        ratio = pure_force(tyre, 0.8 * peak, 1e5, mu) / pure_force(tyre, peak, 1e5, mu)
        assert _usable(bf) == pytest.approx(ratio, rel=1e-9), mu
    assert 0.97 < _usable(bf) < 0.99
