"""The plant against physics: open-loop braking, straight runs, mu-split, mirror, step size."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant.aircraft import AircraftPlant
from plant.records import PlantInputs
from plant.params import PlantConfig, Runway
from plant.presets import A320
from tests.conftest import run_case


def _open_loop_stop(torque_Nm: float, mu: float = 0.9, dt: float = 0.001) -> tuple[float, float, AircraftPlant]:
    cfg = PlantConfig(aircraft=A320, runway=Runway(45.0, 5000.0, mu, mu), physics_dt_s=dt)
    plant = AircraftPlant(cfg, steps_per_call=10)
    t, out = 0.0, plant.outputs(0.0)
    u = PlantInputs(brake_cmd_left_Nm=torque_Nm, brake_cmd_right_Nm=torque_Nm)
    while out.speed_mps >= 1.0:
        out = plant.step(t, u)
        t = out.t_s
        assert all(math.isfinite(v) for v in (out.state.vx_mps, out.state.left_wheel_radps)), f"non-finite state at t={t}"
    return out.state.distance_m, t, plant


def test_open_loop_stopping_distance_matches_closed_form():
    """Constant brake torque: in quasi-static wheel equilibrium the runway force is
    F0 = 2T/R + f W, plus drag k v^2; distance to 1 m/s is m/(2k) ln((F0 + k v0^2)/(F0 + k))."""
    torque = 35e3
    dist, _, plant = _open_loop_stop(torque)
    ac = A320
    k = 0.5 * ac.air_density_kgpm3 * ac.drag_coefficient * ac.wing_area_m2
    f0 = 2 * torque / ac.main_gear.rolling_radius_m + ac.main_gear.rolling_resistance * ac.mass_kg * ac.gravity_mps2
    v0 = 72.0
    expected = ac.mass_kg / (2 * k) * math.log((f0 + k * v0**2) / (f0 + k * 1.0))
    # the brakes take ~0.3 s to build up torque: about 20 m more at 72 m/s
    assert dist == pytest.approx(expected + 20.0, rel=0.01), f"stopped in {dist:.1f} m, closed form {expected:.1f} m + lag"


def test_wheels_stay_stable_down_to_stop_with_a_locking_torque():
    """The stiff wheel-spin mode (0.04 ms per m/s) must not blow up at 1 ms steps at low speed,
    even with a torque that locks the wheels."""
    dist, t, plant = _open_loop_stop(90e3, mu=0.3)  # R mu Fz is about 49 kN m: 90 kN m locks
    s = plant.state
    assert s.left_wheel_radps == 0.0 and s.right_wheel_radps == 0.0, f"wheels at {s.left_wheel_radps:.2f} rad/s"
    # a locked tyre slides at about 62 % of the peak (the curve at slip 1 under eq. 13)
    assert 72.0**2 / (2 * 9.81 * 0.3) < dist < 72.0**2 / (2 * 9.81 * 0.3 * 0.5), f"locked-wheel stop in {dist:.0f} m"


@pytest.mark.slow
def test_straight_braking_on_uniform_runway(fmt):
    r = run_case(0.9, 0.9)
    m = r.metrics
    assert m["max_abs_lateral_m"] < 0.1, fmt(m, "max_abs_lateral_m")
    assert m["mean_decel_mps2"] == pytest.approx(2.0, rel=0.10), fmt(m, "mean_decel_mps2")
    # the target deceleration includes drag, so the stop is at v0^2 / (2 a)
    v0, a = 72.0, 2.0
    assert m["stop_distance_m"] == pytest.approx(v0**2 / (2 * a), rel=0.03), fmt(m, "stop_distance_m")


@pytest.mark.slow
def test_straight_braking_on_wet_runway_holds_deceleration(fmt):
    m = run_case(0.3, 0.3).metrics
    assert m["max_abs_lateral_m"] < 0.1, fmt(m, "max_abs_lateral_m")
    assert m["mean_decel_mps2"] == pytest.approx(2.0, rel=0.10), fmt(m, "mean_decel_mps2")


@pytest.mark.slow
def test_mu_split_yaws_toward_high_friction_side():
    s = run_case(0.9, 0.3).series
    early = s["t_s"] <= 3.0
    assert np.all(s["heading_deg"][early][1:] > 0.0), "left side has more grip: the nose must turn left (+heading)"
    assert s["y_m"][early][-1] > 0.0
    s2 = run_case(0.3, 0.9).series
    assert np.all(s2["heading_deg"][s2["t_s"] <= 3.0][1:] < 0.0), "right side has more grip: the nose must turn right"


@pytest.mark.slow
def test_mirrored_runway_gives_mirrored_trajectory():
    a, b = run_case(0.9, 0.3).series, run_case(0.3, 0.9).series
    n = min(a["t_s"].size, b["t_s"].size)
    for col, sign in (("x_m", 1), ("y_m", -1), ("heading_deg", -1), ("sideslip_deg", -1), ("slip_left", None)):
        if sign is None:
            got, want = b["slip_right"][:n], a["slip_left"][:n]
        else:
            got, want = b[col][:n], sign * a[col][:n]
        err = float(np.max(np.abs(got - want)))
        assert err < 1e-6 * max(1.0, float(np.max(np.abs(want)))), f"{col}: mirror differs by {err:.3g}"


@pytest.mark.slow
@pytest.mark.parametrize("mu_right", [0.3, 0.7])
def test_halving_the_step_changes_metrics_by_less_than_one_percent(mu_right):
    coarse = run_case(0.9, mu_right).metrics
    fine = run_case(0.9, mu_right, sim={"physics_dt_s": 0.0005}).metrics
    keys = ("exit_distance_m", "max_abs_lateral_m", "rms_lateral_m", "max_abs_heading_deg", "max_abs_sideslip_deg",
            "stop_distance_m", "mean_decel_mps2", "max_slip_left", "max_slip_right")  # fmt: skip
    bad = {}
    for k in keys:
        if coarse[k] is None and fine[k] is None:
            continue
        rel = abs(coarse[k] - fine[k]) / max(abs(fine[k]), 1e-9)
        if rel >= 0.01:
            bad[k] = (coarse[k], fine[k], rel)
    assert not bad, f"1 ms vs 0.5 ms: {bad}"
