"""Magic Formula tyre curves, eq. (8)-(13), against their defining properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from plant.presets import LATERAL, LONGITUDINAL
from plant.tyre import combined_forces, pure_force

FZ = 275e3  # N, about one A320 main gear under braking


def _argmax(curve, mu, top):
    xs = np.linspace(0.0, top, 20001)
    f = [pure_force(curve, x, FZ, mu) for x in xs]
    return xs[int(np.argmax(f))], max(f)


def test_longitudinal_peak_at_intended_slip_and_mu():
    slip, peak = _argmax(LONGITUDINAL, 0.9, 0.5)
    assert slip == pytest.approx(0.12, rel=0.01), f"peak slip {slip:.4f}, intended 0.12"
    assert peak == pytest.approx(0.9 * FZ, rel=1e-6), f"peak force {peak:.0f} N, expected mu Fz {0.9 * FZ:.0f} N"


def test_lateral_peak_near_twelve_degrees():
    alpha, peak = _argmax(LATERAL, 0.9, math.radians(40))
    assert math.degrees(alpha) == pytest.approx(11.9, abs=0.2), f"peak at {math.degrees(alpha):.2f} deg"
    assert peak == pytest.approx(0.9 * FZ, rel=1e-6)


@pytest.mark.parametrize("mu", [0.1, 0.3, 0.7, 0.9, 1.1])
def test_mu_scaling_eq13(mu):
    """Peak scales with mu and moves to mu/mu0 of the slip; the initial slope stays."""
    slip, peak = _argmax(LONGITUDINAL, mu, 0.5)
    assert peak == pytest.approx(mu * FZ, rel=1e-6), f"mu {mu}: peak {peak:.0f} N"
    assert slip == pytest.approx(0.12 * mu / 0.9, rel=0.01), f"mu {mu}: peak slip {slip:.4f}"
    eps = 1e-6
    slope = pure_force(LONGITUDINAL, eps, FZ, mu) / eps
    assert slope == pytest.approx(LONGITUDINAL.stiffness_per_load * FZ, rel=1e-4)


@given(x=st.floats(-1.0, 1.0), mu=st.floats(0.05, 1.2))
def test_pure_curves_are_odd(x, mu):
    for curve in (LONGITUDINAL, LATERAL):
        assert pure_force(curve, -x, FZ, mu) == pytest.approx(-pure_force(curve, x, FZ, mu), abs=1e-6)


@given(s=st.floats(0.0, 1.0), alpha=st.floats(-0.6, 0.6), mu=st.floats(0.05, 1.2))
def test_combined_is_symmetric_and_within_friction(s, alpha, mu):
    fx, fy = combined_forces(LONGITUDINAL, LATERAL, s, alpha, FZ, mu)
    fx_m, fy_m = combined_forces(LONGITUDINAL, LATERAL, s, -alpha, FZ, mu)
    assert fx_m == pytest.approx(fx, abs=1e-6) and fy_m == pytest.approx(-fy, abs=1e-6)
    assert math.hypot(fx, fy) <= mu * FZ * 1.0001 + 1e-6, f"|F| {math.hypot(fx, fy):.0f} N above mu Fz {mu * FZ:.0f} N"


@pytest.mark.parametrize("s,alpha_deg", [(0.05, 4.0), (0.08, 6.0), (0.12, 10.0), (0.3, 3.0), (0.02, 12.0)])
def test_combined_slip_reduces_both_forces(s, alpha_deg):
    a = math.radians(alpha_deg)
    fx, fy = combined_forces(LONGITUDINAL, LATERAL, s, a, FZ, 0.9)
    fx0, _ = combined_forces(LONGITUDINAL, LATERAL, s, 0.0, FZ, 0.9)
    _, fy0 = combined_forces(LONGITUDINAL, LATERAL, 0.0, a, FZ, 0.9)
    assert fx < fx0 and fy < fy0, f"s={s} alpha={alpha_deg}: Fx {fx:.0f}/{fx0:.0f} N, Fy {fy:.0f}/{fy0:.0f} N"


def test_combined_reduces_to_pure_curves():
    for s in (0.01, 0.1, 0.5):
        assert combined_forces(LONGITUDINAL, LATERAL, s, 0.0, FZ, 0.7)[0] == pytest.approx(pure_force(LONGITUDINAL, s, FZ, 0.7))
    for a in (0.01, 0.1, 0.3):
        assert combined_forces(LONGITUDINAL, LATERAL, 0.0, a, FZ, 0.7)[1] == pytest.approx(pure_force(LATERAL, a, FZ, 0.7))
