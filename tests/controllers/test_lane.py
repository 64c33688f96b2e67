"""The line ``mpc`` holds on a split (controllers/lane.py), and the rig brakes' slip reference.

The envelope found both: with a steady crosswind, the centre line of a 0.1/0.9 split held at
70 m/s and not at 40 (the rudder fades with v^2, the wet gear's moment is small), and a nose
wheel on the wet half spun down in a sideslip, so slips read against it were short by a braked
wheel's whole slip and the brakes delivered +300 kN m for a command of -54.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controllers.base import make_controller
from controllers.braking import BrakingFunction
from controllers.lane import LanePlanner, LaneTuning, worst_brake_moment_Nm
from controllers.mpc import MpcTuning
from controllers.types import Measurement
from hil.sil.loop import controller_context, run_sil
from tests.conftest import scenario


@pytest.mark.parametrize("d, r", [(4e5, 3.5e5), (4e5, 1.5e5), (-2e5, 1e6), (1e5, 1e4), (0.0, 2e5)])
def test_the_brakes_worst_share_is_the_maximum_over_the_rest_of_the_run(d, r):
    x = np.linspace(1e-6, 1.0, 200001)
    brute = max(float(np.max(abs(d) * x - r * x * x)), 0.0)
    assert worst_brake_moment_Nm(d, r) == pytest.approx(brute, rel=1e-6, abs=1e-3), (d, r, brute)


def _numbers(mu_left: float, mu_right: float, y_m: float) -> np.ndarray:
    sc = scenario(**{"surface.mu_left": mu_left, "surface.mu_right": mu_right})
    b = make_controller("mpc", controller_context(sc)).braking
    b.observe(Measurement(0.0, 0.0, 0.0, 0.0, -1.5, 0.0, y_m, 0.0, 60.0))
    return b.numbers


def test_the_planner_keeps_the_centre_while_it_holds_and_takes_the_dry_half_when_not():
    numbers = _numbers(0.1, 0.9, 0.0)
    planner = LanePlanner(0.1, 0.9, 3.8, 45.0, 0.01, LaneTuning(filter_s=0.0, slew_mps=1e3))
    rudder = 3.5e5  # at its stop, at this speed
    assert planner.update(numbers, 60.0, -1e5, rudder) == 0.0, "a small disturbance: the centre line holds"
    assert planner.update(numbers, 60.0, -4e5, rudder) == pytest.approx(-4.8), "0.9 is the right half (-y)"
    assert planner.update(numbers, 60.0, -2.5e5, rudder) == pytest.approx(-4.8), "hysteresis: not back yet"
    assert planner.update(numbers, 60.0, -1e4, rudder) == 0.0, "back once the centre holds easily"


def test_the_planner_is_off_on_a_uniform_runway_and_where_a_side_line_does_not_fit():
    uniform = LanePlanner(0.5, 0.5, 3.8, 45.0, 0.01, LaneTuning(filter_s=0.0, slew_mps=1e3))
    assert not uniform.active and uniform.update(_numbers(0.5, 0.5, 0.0), 60.0, -1e6, 1e5) == 0.0
    narrow = LanePlanner(0.1, 0.9, 3.8, 18.0, 0.01)  # 9 m half width: a line at 4.8 m leaves 0.4 m
    assert not narrow.active


def test_slip_is_read_against_the_ground_speed_not_a_spun_down_nose_wheel():
    """A nose wheel 3.4 % slow (as on the wet half in a 3 deg sideslip): the delivered moment the
    braking function reads is the tyre model's at the main wheels' true slips."""
    sc = scenario(**{"surface.mu_left": 0.9, "surface.mu_right": 0.05})
    ctx = controller_context(sc)
    b = make_controller("mpc", ctx).braking
    ac = ctx.aircraft
    v, r_m, r_n = 68.0, ac.main_gear.rolling_radius_m, ac.nose_gear.rolling_radius_m
    slips = (0.035, 0.004)
    meas = Measurement(nose_wheel_speed_radps=v * (1 - 0.034) / r_n, left_wheel_speed_radps=v * (1 - slips[0]) / r_m,
                       right_wheel_speed_radps=v * (1 - slips[1]) / r_m, yaw_rate_radps=0.0, longitudinal_accel_mps2=-1.5,
                       lateral_accel_mps2=0.0, lateral_position_m=-1.5, heading_rad=0.0, ground_speed_mps=v)  # fmt: skip
    b.observe(meas)
    fresh = BrakingFunction(ac, b.cfg)
    fresh.observe(meas)
    truth = ac.half_track_m * (_force(fresh, slips[0], "L") - _force(fresh, slips[1], "R"))
    got = b.measured_yaw_moment_Nm(meas)
    assert truth > 2e5, truth  # the dry left gear braking: a large moment the nose wheel would hide
    assert got == pytest.approx(truth, rel=1e-9), (got, truth)


def _force(b: BrakingFunction, slip: float, side: str) -> float:
    from controllers import braking_kernel as B

    k = b.numbers
    fz, mu = (k[B.B_GEAR_FZ_L], k[B.B_GEAR_MU_L]) if side == "L" else (k[B.B_GEAR_FZ_R], k[B.B_GEAR_MU_R])
    return B._gear_force(k, slip, fz, mu)


# point 3, draw 11 of the envelope campaign: the aircraft starts 4.9 m left, on the wet half,
# with 7.9 m/s of crosswind from the right (weathercock on)
CENTRE_CANNOT_HOLD = {"surface.mu_left": 0.1, "surface.mu_right": 0.9, "initial.speed_mps": 67.3,
                      "braking.target_decel_mps2": 2.91, "wind.crosswind_mps": 7.9, "model.weathercock": True,
                      "initial.lateral_offset_m": 4.89, "initial.heading_deg": -0.82, "aircraft.mass_kg": 58000.0,
                      "sim.max_time_s": 240.0, "runway.length_m": 4000.0}  # fmt: skip


@pytest.mark.slow
def test_mpc_takes_the_dry_half_where_the_centre_line_cannot_be_held():
    """With the planner, mpc keeps the runway on the dry half's line (both main gears on 0.9);
    without it, the same law holds the centre line with the rudder at its stop until the speed
    falls, and leaves the runway."""
    sc = scenario(**CENTRE_CANNOT_HOLD)
    on = run_sil(sc, "mpc", diagnostics=True)
    off = run_sil(sc, "mpc", controller_options={"tuning": MpcTuning(lane=LaneTuning(enabled=False))})
    s = on.series
    lines = np.array([d.line_y_m for d in on.diagnostics if d is not None])
    msg = (f"with the planner: left {on.metrics['left_runway']}, max |y| {on.metrics['max_abs_lateral_m']:.2f} m, "
           f"final y {s['y_m'][-1]:.2f} m, lines held {sorted(set(np.round(lines, 2)))[:5]}; without: left "
           f"{off.metrics['left_runway']}, max |y| {off.metrics['max_abs_lateral_m']:.2f} m")  # fmt: skip
    assert not on.metrics["left_runway"], msg
    assert off.metrics["left_runway"], msg
    half_track = controller_context(sc).aircraft.half_track_m
    assert lines.min() == pytest.approx(-(half_track + LaneTuning().gear_margin_m)), msg
    assert s["left_main_y_m"][-1] < 0.0, msg  # stopped with both main gears on the dry half


def test_the_line_planner_is_off_with_the_study_brakes():
    sc = scenario(**CENTRE_CANNOT_HOLD)
    mpc = make_controller("mpc", controller_context(sc), study_brakes=True)
    assert not mpc.lanes.active
    assert dataclasses.replace(mpc.tuning).lane.enabled  # the tuning's; the study's brakes turn it off
