"""The uncontrolled aircraft (controller ``none``) against the study and independent checks."""

from __future__ import annotations

import pytest

from tests.conftest import run_builtin, run_case

pytestmark = pytest.mark.slow


def test_uncontrolled_leaves_the_09_03_runway_after_250_to_800_m(fmt):
    """Study: about 500 m; JSBSim's 737 under similar braking: about 480 m."""
    m = run_builtin("paper-0.9-0.3").metrics
    assert m["left_runway"], fmt(m, "left_runway", "max_abs_lateral_m")
    assert 250.0 <= m["exit_distance_m"] <= 800.0, fmt(m, "exit_distance_m", "exit_time_s")
    assert m["mean_decel_mps2"] == pytest.approx(2.0, rel=0.1), fmt(m, "mean_decel_mps2")


def test_uncontrolled_leaves_the_09_07_runway_before_it_stops(fmt):
    m = run_builtin("paper-0.9-0.7").metrics
    assert m["left_runway"], fmt(m, "left_runway", "max_abs_lateral_m")
    assert m["stop_time_s"] is None or m["exit_time_s"] < m["stop_time_s"], fmt(m, "exit_time_s", "stop_time_s")


def test_weathercock_term_steadies_the_airframe(fmt):
    """The fin's sideslip force is missing from eq. (14); with it the 0.9/0.7 aircraft drifts
    less, and on 0.9/0.3 it still leaves the runway within the study's range."""
    plain, fin = run_case(0.9, 0.7).metrics, run_case(0.9, 0.7, model={"weathercock": True}).metrics
    assert fin["max_abs_lateral_m"] < plain["max_abs_lateral_m"], \
        f"0.9/0.7 without fin {fmt(plain, 'max_abs_lateral_m')}, with {fmt(fin, 'max_abs_lateral_m')}"
    hard = run_case(0.9, 0.3, model={"weathercock": True}).metrics
    assert hard["left_runway"] and 250.0 <= hard["exit_distance_m"] <= 800.0, fmt(hard, "exit_distance_m")
