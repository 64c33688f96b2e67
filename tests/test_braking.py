"""The braking function's allocation: Mt* and the deceleration, within friction."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controllers.braking import BrakingConfig, BrakingFunction
from plant.presets import A320


def _bf(mu_l: float, mu_r: float) -> BrakingFunction:
    return BrakingFunction(A320, BrakingConfig(target_decel_mps2=2.0, mu_left=mu_l, mu_right=mu_r))


@given(mu_r=st.floats(0.05, 0.9), mt=st.floats(-8e5, 8e5), v=st.floats(3.0, 80.0))
def test_split_stays_within_friction_and_gives_mt_inside_bounds(mu_r, mt, v):
    bf = _bf(0.9, mu_r)
    need = bf.needed_force_N(v)
    fl, fr = bf.split(need, mt)
    assert -1e-6 <= fl <= 0.9 * bf._fz + 1e-6 and -1e-6 <= fr <= mu_r * bf._fz + 1e-6, (fl, fr)
    lo, hi = bf.yaw_moment_bounds_Nm(v)
    assert lo <= 0.0 <= hi
    if lo <= mt <= hi:
        assert A320.half_track_m * (fl - fr) == pytest.approx(mt, abs=1e-3), "a moment inside the bounds is given exactly"
    assert fl + fr <= max(need, abs(fl - fr)) + 1e-6, "never more braking than needed, except to make the moment"


def test_symmetric_braking_when_the_wet_side_cannot_carry_half():
    """0.9/0.1: half the need exceeds the wet side's friction; Mt* = 0 must not yaw."""
    bf = _bf(0.9, 0.1)
    need = bf.needed_force_N(50.0)
    assert need / 2 > 0.1 * bf._fz, "the case must saturate the wet side"
    fl, fr = bf.split(need, 0.0)
    assert fl == pytest.approx(fr) and fr == pytest.approx(0.1 * bf._fz), (fl, fr)
    lo, hi = bf.yaw_moment_bounds_Nm(50.0)
    assert lo == 0.0 and hi > 0.0, (lo, hi)


def test_decel_is_kept_inside_the_bounds_on_the_paper_split():
    bf = _bf(0.9, 0.3)
    need = bf.needed_force_N(40.0)
    lo, hi = bf.yaw_moment_bounds_Nm(40.0)
    assert lo < 0.0 < hi
    for mt in (lo, 0.5 * lo, 0.0, 0.5 * hi, hi):
        fl, fr = bf.split(need, mt)
        assert fl + fr == pytest.approx(need), f"Mt {mt:.0f}: total {fl + fr:.0f} N, need {need:.0f} N"
