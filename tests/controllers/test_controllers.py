"""Controllers against closed forms: Riccati, least squares, prediction, estimator on the plant."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from controllers.base import ControllerContext, make_controller
from controllers.estimator import LateralEstimator
from controllers.lateral import Weights
from controllers.lqr import finite_horizon_gain
from controllers.mpc_paper import WeightedMpcProblem, step_weights
from controllers.refmodel import C_D, DesignModel
from hil.sil.loop import ideal_measurement
from plant.aircraft import AircraftPlant
from plant.records import PlantInputs
from plant.params import PlantConfig, Runway
from plant.presets import A320

DESIGN = DesignModel.from_aircraft(A320, 2.0)
W = Weights()


def test_scalar_finite_lqr_matches_closed_form_riccati():
    a, b, q, r = 1.05, 0.2, 2.0, 0.5
    # scalar DARE: b^2 P^2 + (r - a^2 r - q b^2) P - q r = 0, positive root
    bb = r - a * a * r - q * b * b
    p = (-bb + math.sqrt(bb * bb + 4 * b * b * q * r)) / (2 * b * b)
    k_exact = a * b * p / (r + b * b * p)
    k = finite_horizon_gain(np.array([[a]]), np.array([[b]]), np.array([[q]]), np.array([[r]]), np.zeros((1, 1)), 500)
    assert k[0, 0] == pytest.approx(k_exact, rel=1e-9), f"finite-horizon gain {k[0, 0]} vs closed form {k_exact}"


def test_finite_lqr_converges_to_dare_as_horizon_grows():
    ad, bd = DESIGN.discrete(50.0, 0.01)
    q, r = W.qx(), W.r()
    p = scipy.linalg.solve_discrete_are(ad, bd, q, r)
    k_inf = np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad)
    errs = [np.linalg.norm(finite_horizon_gain(ad, bd, q, r, q, n) - k_inf) / np.linalg.norm(k_inf) for n in (10, 100, 1000, 5000)]
    assert all(e1 <= e0 + 1e-12 for e0, e1 in zip(errs, errs[1:], strict=False)), f"relative gain errors not shrinking: {errs}"
    # the slowest closed-loop mode (the integral of y) sets the rate: about 1e-5 after 50 s
    assert errs[-1] < 5e-5 and errs[0] > 100 * errs[-1], f"relative gain errors {errs}"


def _problem(hp=30, hc=4, m=0.0):
    return WeightedMpcProblem(hp, hc, W.qz(), W.r() * 2500.0, step_weights(hp, m, 0.01))


def test_step_weights_sum_to_one_and_flatten_with_m():
    w0, w_big = step_weights(50, 0.0, 0.05), step_weights(50, 1e6, 0.05)
    assert w0.sum() == pytest.approx(1.0) and w_big.sum() == pytest.approx(1.0)
    assert w0[0] / w0[-1] == pytest.approx(math.exp(0.05 * 49)), "M = 0: pure exponential decay"
    assert w_big.max() / w_big.min() == pytest.approx(1.0, abs=1e-5), "large M: uniform"


def test_prediction_matrices_match_a_simulation():
    prob = _problem()
    ad, bd = DESIGN.discrete(40.0, 0.01)
    ao, bo = prob.augmented(ad, bd)
    f, e = prob.prediction(ao, bo)
    rng = np.random.default_rng(1)
    xo, u = rng.normal(size=9), rng.normal(size=2 * prob.hc) * np.tile([0.01, 1e4], prob.hc)
    x, ys = xo.copy(), []
    for k in range(prob.hp):
        du = u[2 * k : 2 * k + 2] if k < prob.hc else np.zeros(2)  # moves stop after Hc
        x = ao @ x + bo @ du
        ys.append(x[5:])
    sim = np.concatenate(ys)
    assert np.allclose(f @ xo + e @ u, sim, rtol=1e-9, atol=1e-9), f"largest difference {np.abs(f @ xo + e @ u - sim).max():.3g}"


def test_mpc_paper_equals_its_least_squares_solution():
    prob = _problem(m=0.3)
    ad, bd = DESIGN.discrete(30.0, 0.01)
    f, e = prob.prediction(*prob.augmented(ad, bd))
    xo = np.array([0.01, 0.001, 0.02, 0.0005, 0.0, 0.001, 0.5, 0.01, 0.3])
    u = prob.solve(f, e, xo)
    sq, sr = np.sqrt(prob.q_diag), np.sqrt(prob.r_diag)
    a = np.vstack([sq[:, None] * e, np.diag(sr)])
    b = np.concatenate([sq * -(f @ xo), np.zeros(sr.size)])
    ref = np.linalg.lstsq(a, b, rcond=None)[0]
    assert np.allclose(u, ref, rtol=1e-7, atol=1e-12 * np.abs(ref).max()), f"closed form {u[:2]} vs lstsq {ref[:2]}"


def test_estimator_converges_to_true_lateral_velocity_on_the_plant():
    """Uncontrolled on 0.9/0.3 the aircraft side-slips at up to about 1 m/s before it leaves;
    the estimator sees only yaw rate, lateral acceleration, position, heading and speed."""
    cfg = PlantConfig(aircraft=A320, runway=Runway(24.0, 3000.0, 0.9, 0.3))
    plant = AircraftPlant(cfg, steps_per_call=10)
    ctx = ControllerContext(A320, 0.9, 0.3, 2.0, 0.01)
    braking = make_controller("none", ctx)
    est = LateralEstimator(DESIGN, 0.01)
    out = plant.outputs(0.0)
    errs, truth = [], []
    for k in range(600):
        meas = ideal_measurement(out.sensors)
        cmd = braking.step(out.t_s, meas)
        e = est.step(meas, np.array([0.0, 0.0]))
        if out.t_s >= 1.0:
            errs.append(e.vy_mps - out.state.vy_mps)
            truth.append(out.state.vy_mps)
        out = plant.step(k * 0.01, PlantInputs(brake_cmd_left_Nm=cmd.brake_left_Nm, brake_cmd_right_Nm=cmd.brake_right_Nm))
    errs, truth = np.abs(errs), np.abs(truth)
    assert truth.max() > 0.3, f"the case should side-slip; max |vy| {truth.max():.3f} m/s"
    assert errs.max() < 0.1 * truth.max(), f"max error {errs.max():.4f} m/s against max |vy| {truth.max():.3f} m/s"


def test_output_selector_is_eq_29():
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    assert np.array_equal(C_D @ x, [2.0, 3.0, 4.0, 5.0])
