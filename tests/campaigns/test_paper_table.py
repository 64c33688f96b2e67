"""The study's comparison (Sections 3.3, 4.5, 5.1, 6.1) on the built-in runways, as the study
ran it: on its eq. (20) brakes, whose split yaws the aircraft at Mt* = 0 (the rig's brakes
deliver Mt* and leave the controllers little to reject: tests/campaigns/test_envelope.py)."""

from __future__ import annotations

import pytest

from hil.campaigns.mweight import sweep
from hil.config.scenario import load_scenario
from tests.conftest import run_study

pytestmark = pytest.mark.slow


def test_lqr_stays_on_within_5_m_and_inside_rudder_limits(fmt):
    m = run_study("paper-0.9-0.3", "lqr").metrics
    assert not m["left_runway"], fmt(m, "left_runway", "exit_distance_m")
    assert m["max_abs_lateral_m"] <= 5.0, fmt(m, "max_abs_lateral_m")
    assert m["max_abs_rudder_deg"] < 20.0, fmt(m, "max_abs_rudder_deg")


def test_weighted_mpc_halves_the_lqr_deviation_with_smaller_heading_and_sideslip(fmt):
    lqr = run_study("paper-0.9-0.3", "lqr").metrics
    mpc = run_study("paper-0.9-0.3", "mpc-paper").metrics
    keys = ("max_abs_lateral_m", "max_abs_heading_deg", "max_abs_sideslip_deg")
    msg = f"lqr: {fmt(lqr, *keys)}; mpc-paper: {fmt(mpc, *keys)}"
    assert not mpc["left_runway"], msg
    assert mpc["max_abs_lateral_m"] <= 0.5 * lqr["max_abs_lateral_m"], msg
    assert mpc["max_abs_heading_deg"] < lqr["max_abs_heading_deg"], msg
    assert mpc["max_abs_sideslip_deg"] < lqr["max_abs_sideslip_deg"], msg


def test_m_sweep_is_flat_unlike_the_study():
    """Known deviation, see docs/model.md ("Known deviations from the study"): the study finds the largest minimum TLC at
    M = 0, clearly. Here the minimum TLC changes by about 1 % over M = 0..100, and M = 0 is not
    the largest. Decaying weights shorten the effective horizon, and over the 0.5 s horizon
    the frozen-speed model error they are meant to discount is small (the speed falls 1 m/s).
    This test pins the finding: if the model changes so that M matters, it fails on purpose."""
    values = [0.0, 0.1, 1.0, 100.0]
    rows = sweep(load_scenario("paper-0.9-0.3"), values, dask="local:2")
    tlc = {m: rows[m]["min_tlc_s"] for m in values}
    assert max(tlc.values()) / min(tlc.values()) - 1.0 < 0.03, f"min TLC by M: {tlc}"
    assert max(tlc, key=tlc.get) != 0.0, f"M = 0 gives the largest minimum TLC, as in the study: {tlc}"
    assert all(not r["left_runway"] for r in rows.values())
