"""The MOCM pilot (controllers/pilot.py): its blocks against closed forms, then whole runs
against the study (Sections 3.3-3.4)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from controllers.base import ControllerContext, make_controller
from controllers.pilot import N_AIR, N_PADE, MocmDesign, PilotTuning, pade
from controllers.refmodel import DesignModel
from controllers.types import Measurement
from hil.config.scenario import load_scenario
from hil.sil.loop import run_sil
from plant.presets import A320
from tests.conftest import run_builtin, run_case

DESIGN = DesignModel.from_aircraft(A320, 2.0)
TS = 0.01
TUNING = PilotTuning()
UP = slice(N_AIR + N_PADE, None)  # u_p in the augmented state


def _pade_response(delay_s: float, w: float) -> complex:
    a, b, c, d = pade(delay_s)
    return complex((c @ np.linalg.solve(1j * w * np.eye(2) - a, b))[0, 0] + d)


@pytest.fixture(scope="module")
def mocm() -> MocmDesign:
    return MocmDesign(DESIGN, TUNING, TS)


@pytest.fixture(scope="module")
def touchdown_gains(mocm):
    return mocm.solve(72.0)


def test_pade_is_an_all_pass_with_unit_dc_gain_and_group_delay_tau():
    tau = TUNING.delay_s
    assert _pade_response(tau, 0.0) == pytest.approx(1.0, abs=1e-12), "DC gain"
    gains = [abs(_pade_response(tau, w)) for w in (0.1, 1.0, 10.0, 100.0)]
    assert gains == pytest.approx([1.0] * 4, abs=1e-9), f"|H(jw)| = {gains}"
    dw = 1e-4
    group_delay = -(np.angle(_pade_response(tau, 0.5 + dw)) - np.angle(_pade_response(tau, 0.5 - dw))) / (2 * dw)
    assert group_delay == pytest.approx(tau, rel=1e-4), f"group delay {group_delay} s at 0.5 rad/s, tau {tau} s"
    # (2,2) Pade: the phase leaves a pure delay's by about (w tau)^5 / 720
    for w in (1.0, 2.0, 5.0):
        err = np.angle(_pade_response(tau, w)) + w * tau
        bound = 1.1 * (w * tau) ** 5 / 720.0
        assert abs(err) < bound, f"phase off a pure delay by {err} rad at {w} rad/s (bound {bound})"


def test_neuromotor_lag_is_the_cited_tau_n(mocm, touchdown_gains):
    """Eq. (19): tau_n = 1/g_{n+1}, with f iterated to give [KBL70]'s 0.1 s on each channel."""
    assert TUNING.neuromotor_s == 0.1
    for gains in (touchdown_gains, mocm.solve(40.0)):
        tau_n = 1.0 / np.diag(gains.g[:, UP])
        msg = f"tau_n {tau_n} s at {gains.speed_mps} m/s, f = {gains.rate_weight}"
        assert tau_n == pytest.approx([0.1, 0.1], rel=1e-3), msg


def test_pilot_aircraft_loop_is_stable_at_60_mps(mocm):
    gains = mocm.solve(60.0)
    eig = np.linalg.eigvals(gains.a_o - gains.b_o @ gains.g)
    assert eig.real.max() < 0.0, f"closed-loop eigenvalues at 60 m/s: {np.sort_complex(eig)}"


def test_touchdown_gains_stabilise_every_speed_but_slow_down(mocm, touchdown_gains):
    """The pilot keeps its 72 m/s gains: still stabilising, but the slowest mode loses speed as
    the rudder fades, where gains solved at the speed keep it. This is the weakness the study
    attributes to the pilot (Section 3.4)."""
    slowest = {}
    for v in (60.0, 40.0, 20.0, 10.0):
        a_o, b_o = mocm.augmented(v)
        frozen = np.linalg.eigvals(a_o - b_o @ touchdown_gains.g).real.max()
        own = mocm.solve(v)
        fresh = np.linalg.eigvals(a_o - b_o @ own.g).real.max()
        slowest[v] = (round(frozen, 4), round(fresh, 4))
        assert frozen < 0.0, f"touchdown gains unstable at {v} m/s: slowest real part {frozen}"
    assert slowest[10.0][0] > 0.5 * slowest[10.0][1], f"(frozen, re-solved) slowest real parts: {slowest}"
    assert slowest[10.0][0] > 10.0 * slowest[60.0][0], f"(frozen, re-solved) slowest real parts: {slowest}"


def test_pilot_at_rest_commands_nothing_and_repeats_itself():
    ctx = ControllerContext(aircraft=A320, mu_left=0.9, mu_right=0.3, target_decel_mps2=2.0, control_period_s=TS)
    rest = Measurement(
        nose_wheel_speed_radps=72.0 / 0.37, left_wheel_speed_radps=72.0 / 0.56, right_wheel_speed_radps=72.0 / 0.56,
        yaw_rate_radps=0.0, longitudinal_accel_mps2=0.0, lateral_accel_mps2=0.0, lateral_position_m=0.0,
        heading_rad=0.0, ground_speed_mps=72.0,
    )  # fmt: skip
    off = replace(rest, lateral_position_m=1.0)
    runs = []
    for _ in range(2):
        pilot = make_controller("pilot", ctx)
        cmds = [pilot.step(k * TS, rest) for k in range(5)] + [pilot.step((5 + k) * TS, off) for k in range(100)]
        runs.append([(c.rudder_cmd_rad, c.yaw_moment_cmd_Nm) for c in cmds])
    assert all(d == 0.0 and m == 0.0 for d, m in runs[0][:5]), f"at rest: {runs[0][:5]}"
    assert runs[0] == runs[1], "two pilots on the same inputs differ"
    # 1 m left of the centre line: steer right (negative rudder), after the delay
    assert runs[0][-1][0] < 0.0, f"rudder 1 s after a 1 m offset to the left: {runs[0][-1][0]} rad"


@pytest.mark.slow
def test_pilot_stays_on_the_09_07_runway(fmt):
    """Study, Fig. 5: the pilot keeps the runway. Its rudder works hardest near the end, as the
    rudder fades (the study: it saturates there; here it reaches a few degrees only)."""
    r = run_builtin("paper-0.9-0.7", "pilot")
    m = r.metrics
    assert not m["left_runway"], fmt(m, "left_runway", "exit_distance_m", "max_abs_lateral_m")
    k = int(np.argmax(np.abs(r.series["rudder_deg"])))
    speed = float(r.series["speed_mps"][k])
    assert speed < 15.0, f"largest rudder at {speed:.1f} m/s; {fmt(m, 'max_abs_rudder_deg')}"


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="known deviation (controllers/pilot.py docstring): the plant's mu-split gives 15-31 kN m, "
    "less than full rudder down to 15-20 m/s, so the pilot keeps the 0.9/0.3 runway",
)
def test_pilot_leaves_the_09_03_runway_after_700_to_1600_m(fmt):
    """Study, Fig. 6: off after about 1100 m, heading and sideslip growing after about 23 s."""
    m = run_builtin("paper-0.9-0.3", "pilot").metrics
    msg = fmt(m, "left_runway", "exit_distance_m", "max_abs_lateral_m", "max_abs_rudder_deg", "max_abs_heading_deg")
    assert m["left_runway"], msg
    assert 700.0 <= m["exit_distance_m"] <= 1600.0, msg


@pytest.mark.slow
def test_pilot_keeps_the_09_03_runway_and_saturates_the_rudder_only_at_low_speed(fmt):
    """What this rig gives instead of the study's exit; fails on purpose if that changes."""
    r = run_builtin("paper-0.9-0.3", "pilot")
    m = r.metrics
    keys = ("left_runway", "max_abs_lateral_m", "max_abs_rudder_deg", "max_abs_yaw_moment_Nm")
    assert not m["left_runway"] and m["max_abs_lateral_m"] < 5.0, fmt(m, *keys)
    saturated = np.flatnonzero(np.abs(r.series["rudder_cmd_deg"]) >= 19.99)
    assert saturated.size, fmt(m, *keys)
    speed = float(r.series["speed_mps"][saturated[0]])
    assert speed < 20.0, f"rudder first saturated at {speed:.1f} m/s; {fmt(m, *keys)}"


@pytest.mark.slow
def test_frozen_gains_drift_further_than_a_replanning_pilot(fmt):
    """The study's reading of the pilot's weakness, in this rig a loss of accuracy: re-solving
    every second at the speed then keeps the aircraft much closer to the centre line."""
    frozen = run_builtin("paper-0.9-0.3", "pilot").metrics
    options = {"tuning": PilotTuning(replan_period_s=1.0)}
    replan = run_sil(load_scenario("paper-0.9-0.3"), "pilot", controller_options=options).metrics
    keys = ("max_abs_lateral_m", "max_abs_rudder_deg", "max_abs_yaw_moment_Nm")
    msg = f"frozen: {fmt(frozen, *keys)}; re-planning: {fmt(replan, *keys)}"
    assert frozen["max_abs_lateral_m"] > 2.0 * replan["max_abs_lateral_m"], msg


@pytest.mark.slow
def test_a_split_beyond_the_rudder_gives_the_studys_failure(fmt):
    """With the low side at 0.15 the split's moment exceeds full rudder near 30 m/s: the pilot
    holds at first, its rudder saturates, and it leaves at a distance like the study's."""
    r = run_case(0.9, 0.15, "pilot")
    m = r.metrics
    msg = fmt(m, "left_runway", "exit_distance_m", "exit_time_s", "max_abs_rudder_deg")
    assert m["left_runway"] and 700.0 <= m["exit_distance_m"] <= 1600.0, msg
    saturated = np.flatnonzero(np.abs(r.series["rudder_cmd_deg"]) >= 19.99)
    assert saturated.size and r.series["t_s"][saturated[0]] < m["exit_time_s"], msg
