"""``mpc`` against closed forms and its own limits: discretisation, least squares, the known
disturbance, the main gears' grip, the fallback, and whole runs where the limits bind and
where they do not."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg

from controllers import braking_kernel as B
from controllers.base import make_controller
from controllers.estimator import LateralEstimate
from controllers.lateral import Weights
from controllers.lqr import RecedingHorizonLqr
from controllers.mpc import ConstrainedMpc, MpcTuning
from controllers.none import braking_for
from controllers.refmodel import C_D, MIN_SPEED_MPS
from controllers.types import Fault, Measurement
from hil.bus.codec import RigCodec
from hil.bus.signals import WireQuantiser
from hil.config.scenario import load_scenario
from hil.sil.loop import controller_context, run_sil
from plant.records import Sensors
from tests.conftest import run_builtin, run_case, run_study

CTX = controller_context(load_scenario("paper-0.9-0.3"))
W = Weights()
RUDDER_LIMIT_DEG = 20.0
RUDDER_RATE_DEGPS = 40.0
# the command's own rate limit (MpcTuning.command_rate_factor): the servo limits the surface
COMMAND_RATE_DEGPS = RUDDER_RATE_DEGPS * MpcTuning().command_rate_factor


def _est(d_yaw_Nm: float = 0.0, d_side_N: float = 0.0) -> LateralEstimate:
    return LateralEstimate(0.0, 0.0, 0.0, 0.0, d_yaw_Nm, d_side_N)


def _zoh(mpc: ConstrainedMpc, v: float, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Phi, Gamma_u, Gamma_d) by scipy's expm; disturbances enter as the estimator has them:
    yaw moment / Iz on dr/dt, side force / m on dvy/dt."""
    ae, be = mpc.design.continuous(v)
    ee = np.zeros((5, 2))
    ee[1, 0] = 1.0 / mpc.design.yaw_inertia_kgm2
    ee[0, 1] = 1.0 / mpc.design.mass_kg
    big = np.zeros((9, 9))
    big[:5] = np.hstack([ae, be, ee])
    ex = scipy.linalg.expm(big * h)
    return ex[:5, :5], ex[:5, 5:7], ex[:5, 7:]


def _step_speeds(mpc: ConstrainedMpc, vx: float) -> np.ndarray:
    h, n = mpc.tuning.step_s, sum(mpc.tuning.blocks)
    return np.maximum(vx - mpc.ctx.target_decel_mps2 * (np.arange(n) + 0.5) * h, MIN_SPEED_MPS)


@pytest.mark.parametrize("vx", [72.0, 30.0, 4.0])
def test_prediction_steps_are_the_exact_zero_order_hold_along_the_deceleration(vx):
    mpc = ConstrainedMpc(CTX)
    phi, gam = mpc.discretise(vx)
    speeds = _step_speeds(mpc, vx)
    for k, v in enumerate(speeds):
        p, gu, gd = _zoh(mpc, v, mpc.tuning.step_s)
        err_p = np.abs(phi[k] - p).max() / np.abs(p).max()
        err_g = (np.abs(gam[k] - np.hstack([gu, gd])) / np.abs(np.hstack([gu, gd])).max(axis=0)).max()
        assert max(err_p, err_g) < 1e-6, f"step {k} at {v:.2f} m/s: relative errors Phi {err_p:.2g}, Gamma {err_g:.2g}"
    # why not eq. (28)'s Euler at this step: at the lowest speeds it is unstable
    ae, _ = mpc.design.continuous(MIN_SPEED_MPS)
    rho = max(abs(np.linalg.eigvals(np.eye(5) + mpc.tuning.step_s * ae)))
    assert rho > 1.0, f"Euler spectral radius {rho:.3f} at {MIN_SPEED_MPS} m/s"


def _least_squares_plan(mpc: ConstrainedMpc, x, vx, d, u_prev) -> np.ndarray:
    """The same cost, built by simulating the prediction and solved by numpy: sum over steps of
    |z|^2_Qz + |u|^2_R, plus the moves between blocks (the first against u_prev)."""
    tn = mpc.tuning
    nb = len(tn.blocks)
    blk = np.repeat(np.arange(nb), tn.blocks)
    size = np.tile([W.rudder_rad, W.yaw_moment_Nm], nb)  # columns in accepted sizes
    f, g, c = np.eye(5), np.zeros((5, 2 * nb)), np.zeros(5)
    sq_qz, sq_r = np.sqrt(np.diag(W.qz())), np.sqrt(np.diag(W.r()))
    rows, rhs = [], []
    for k, v in enumerate(_step_speeds(mpc, vx)):
        p, gu, gd = _zoh(mpc, v, tn.step_s)
        sel = np.zeros((2, 2 * nb))
        sel[:, 2 * blk[k] : 2 * blk[k] + 2] = np.eye(2)
        f, g, c = p @ f, p @ g + gu @ sel, p @ c + gd @ d
        rows.append(sq_qz[:, None] * (C_D @ g))
        rhs.append(-sq_qz * (C_D @ (f @ x + c)))
        rows.append(sq_r[:, None] * sel)
        rhs.append(np.zeros(2))
    sq_move = 1.0 / np.array([tn.rudder_move_rad, tn.yaw_moment_move_Nm])
    for j in range(nb):
        mv = np.zeros((2, 2 * nb))
        mv[:, 2 * j : 2 * j + 2] = np.eye(2)
        if j:
            mv[:, 2 * j - 2 : 2 * j] = -np.eye(2)
        rows.append(sq_move[:, None] * mv)
        rhs.append(sq_move * u_prev if j == 0 else np.zeros(2))
    a, b = np.vstack(rows) * size, np.concatenate(rhs)
    return (np.linalg.lstsq(a, b, rcond=None)[0] * size).reshape(nb, 2)


def test_with_inactive_constraints_mpc_is_the_least_squares_solution():
    mpc = ConstrainedMpc(CTX)
    x, vx = np.array([0.02, 0.001, 0.2, 0.001, 0.1]), 50.0
    d = np.array([3e4, -2e3])
    u_prev = np.zeros(2)
    for _ in range(30):  # u_prev where the plan starts: the first move's rate limit is then idle
        ls = _least_squares_plan(mpc, x, vx, d, u_prev)
        u_prev = ls[0].copy()
    horizon_s = sum(mpc.tuning.blocks) * mpc.tuning.step_s
    bounds = [mpc.braking.yaw_moment_bounds_Nm(v) for v in (vx, vx - CTX.target_decel_mps2 * horizon_s)]
    mt_lo, mt_hi = max(b[0] for b in bounds), min(b[1] for b in bounds)
    assert np.abs(ls[:, 0]).max() < 0.5 * math.radians(RUDDER_LIMIT_DEG), f"rudder plan {np.degrees(ls[:, 0])} deg"
    moves = np.abs(np.diff(ls[:, 0]))
    assert np.all(moves < 0.5 * math.radians(RUDDER_RATE_DEGPS) * mpc.tuning.step_s), f"rudder moves {np.degrees(moves)} deg"
    assert 0.5 * mt_lo < ls[:, 1].min() and ls[:, 1].max() < 0.5 * mt_hi, f"Mt plan {ls[:, 1]} within [{mt_lo:.0f}, {mt_hi:.0f}]"

    mpc.u_prev = u_prev
    delta, mt, faults = mpc.law(x, vx, LateralEstimate(*x[:4], *d))
    err = np.abs((mpc.plan - ls) / [W.rudder_rad, W.yaw_moment_Nm]).max()
    msg = f"OSQP {mpc.last_status}:\n{mpc.plan}\nleast squares:\n{ls}\nlargest difference {err:.2g} of the accepted sizes"
    assert faults == Fault.NONE and err < 1e-3, msg
    assert (delta, mt) == pytest.approx(tuple(mpc.plan[0]), rel=1e-12), msg


def test_the_known_yaw_moment_is_cancelled_by_the_plan():
    """From rest on the centre line a state-feedback law does nothing until the disturbance has
    moved the aircraft; with the estimate in the prediction the plan opposes it at once."""
    mpc = ConstrainedMpc(CTX)
    d_yaw, vx = 4e4, 50.0
    mpc.law(np.zeros(5), vx, _est(d_yaw))
    ae, be = mpc.design.continuous(vx)
    iz = mpc.design.yaw_inertia_kgm2
    yaw = iz * be[1, 0] * mpc.plan[:, 0] + mpc.plan[:, 1]  # rudder's and brakes' yaw moment per block
    assert np.all(yaw[2:] < -0.8 * d_yaw) and np.all(yaw[2:] > -1.2 * d_yaw), f"planned yaw moment {yaw} against +{d_yaw:.0f} N m"


def test_fallback_gives_the_lqr_command_and_raises_the_flag():
    x, vx = np.array([0.02, 0.001, 0.3, 0.002, 0.1]), 40.0
    u_lqr = -RecedingHorizonLqr(CTX).gain(vx) @ x
    for option in ({"max_iter": 1}, {"time_limit": 1e-9}):
        mpc = make_controller("mpc", CTX, **option)
        mpc.u_prev = u_lqr.copy()  # the rate limit is then idle
        delta, mt, faults = mpc.law(x, vx, _est(2e4))
        assert faults & Fault.SOLVER_FALLBACK and mpc.fallbacks == 1, f"{option}: OSQP {mpc.last_status}, faults {faults!r}"
        assert (delta, mt) == pytest.approx(tuple(u_lqr), rel=1e-12), f"{option}: ({delta}, {mt}) vs lqr {u_lqr}"

    # through the whole controller: the flag reaches the command, and the rudder rate holds
    mpc = make_controller("mpc", CTX, max_iter=1)
    meas = Measurement(72.0 / 0.37, 72.0 / 0.56, 72.0 / 0.56, 0.02, -2.0, 0.0, 5.0, math.radians(3.0), 72.0)
    cmds = [mpc.step(0.01 * k, meas) for k in range(3)]
    assert all(c.faults & Fault.SOLVER_FALLBACK for c in cmds) and mpc.fallbacks == 3, [c.faults for c in cmds]
    rudder = np.degrees([0.0] + [c.rudder_cmd_rad for c in cmds])
    assert np.abs(np.diff(rudder)).max() <= COMMAND_RATE_DEGPS * CTX.control_period_s + 1e-9, f"rudder commands {rudder} deg"


def _check_limits(result) -> dict:
    """Every step's command within the rudder's angle and rate and the present Mt bounds; how
    close each came to its limit."""
    s, dt = result.series, result.scenario.control_period_s
    brk = braking_for(controller_context(result.scenario))
    rudder = s["rudder_cmd_deg"]
    rate = np.abs(np.diff(np.concatenate([[0.0], rudder]))) / dt
    # the bounds as the controller saw them: each row's measurement, through the wire, tells
    # the braking function which surface and load each gear has
    wire = WireQuantiser(RigCodec())
    r_nose = result.scenario.plant.aircraft.nose_gear.rolling_radius_m
    bounds = []
    for k in range(len(s["t_s"])):
        meas = wire.measure(Sensors(s["wheel_nose_radps"][k], s["wheel_left_radps"][k], s["wheel_right_radps"][k],
                                    math.radians(s["yaw_rate_degps"][k]), s["ax_mps2"][k], s["ay_mps2"][k], s["y_m"][k],
                                    math.radians(s["heading_deg"][k]), s["speed_mps"][k]))  # fmt: skip
        brk.observe(meas)
        bounds.append(brk.yaw_moment_bounds_Nm(meas.nose_wheel_speed_radps * r_nose))
    lo, hi = np.array(bounds).T
    mt = s["yaw_moment_cmd_Nm"]
    worst = {
        "max_abs_rudder_cmd_deg": float(np.abs(rudder).max()),
        "max_rudder_rate_degps": float(rate.max()),
        "max_surface_rate_degps": float(np.abs(s["rudder_rate_degps"]).max()),
        "min_mt_margin_low_Nm": float((mt - lo).min()),
        "min_mt_margin_high_Nm": float((hi - mt).min()),
    }
    assert worst["max_abs_rudder_cmd_deg"] <= RUDDER_LIMIT_DEG + 1e-9, worst
    assert worst["max_rudder_rate_degps"] <= COMMAND_RATE_DEGPS * (1 + 1e-9), worst
    assert worst["max_surface_rate_degps"] <= RUDDER_RATE_DEGPS * (1 + 1e-9), worst
    # 1 N m: the degrees of the series round the heading and yaw rate the wire saw
    assert worst["min_mt_margin_low_Nm"] >= -1.0 and worst["min_mt_margin_high_Nm"] >= -1.0, worst
    return worst


@pytest.mark.slow
def test_mpc_holds_its_limits_where_they_bind():
    """8 m left and 3 deg toward the edge at touchdown: the left main gear starts 0.2 m inside
    the edge, so the run does leave the runway; what matters here is that no limit is passed."""
    r = run_case(0.9, 0.3, "mpc", initial={"lateral_offset_m": 8.0, "heading_deg": 3.0})
    worst = _check_limits(r)
    msg = f"{worst}; max |y| {r.metrics['max_abs_lateral_m']:.2f} m, end {r.end_reason}"
    assert worst["max_abs_rudder_cmd_deg"] >= RUDDER_LIMIT_DEG - 1e-6, f"rudder angle never bound: {msg}"
    assert worst["max_surface_rate_degps"] >= RUDDER_RATE_DEGPS * (1 - 1e-6), f"rudder rate never bound: {msg}"
    assert min(worst["min_mt_margin_low_Nm"], worst["min_mt_margin_high_Nm"]) < 1.0, f"Mt bound never reached: {msg}"
    assert r.end_reason == "stopped" and r.metrics["max_abs_lateral_m"] < 13.0, msg


@pytest.mark.slow
def test_mpc_keeps_paper_09_03_near_the_centre_line(fmt):
    keys = ("max_abs_lateral_m", "max_abs_heading_deg", "max_abs_sideslip_deg", "max_abs_rudder_deg", "min_tlc_s",
            "solve_time_p50_us", "solve_time_p99_us")  # fmt: skip
    # the comparison on the study's brakes, whose split the controllers must reject (on the
    # rig's, which deliver Mt*, all three stay within centimetres: the last assertion)
    mpc = run_study("paper-0.9-0.3", "mpc")
    m, lqr, paper = mpc.metrics, run_study("paper-0.9-0.3", "lqr").metrics, run_study("paper-0.9-0.3", "mpc-paper").metrics
    msg = f"mpc: {fmt(m, *keys)}; mpc-paper: {fmt(paper, *keys)}; lqr: {fmt(lqr, *keys)}"
    _check_limits(mpc)
    assert not m["left_runway"] and m["end_reason"] == "stopped", msg
    assert m["max_abs_lateral_m"] < 0.5, msg
    assert m["max_abs_lateral_m"] <= paper["max_abs_lateral_m"], msg
    assert m["max_abs_lateral_m"] < 0.2 * lqr["max_abs_lateral_m"], msg
    rig = run_builtin("paper-0.9-0.3", "mpc")
    _check_limits(rig)
    assert rig.metrics["max_abs_lateral_m"] < 0.05, fmt(rig.metrics, *keys)


@pytest.mark.slow
def test_mpc_with_every_solve_failing_runs_as_lqr(fmt):
    keys = ("max_abs_lateral_m", "max_abs_heading_deg", "max_abs_rudder_deg", "stop_distance_m")
    scenario = load_scenario("paper-0.9-0.3")
    fb = run_sil(scenario, "mpc", controller_options={"max_iter": 1}).metrics
    lqr = run_builtin("paper-0.9-0.3", "lqr").metrics
    msg = f"mpc on its fallback: {fmt(fb, *keys)}; lqr: {fmt(lqr, *keys)}"
    # both within 3 cm of the centre line on the rig's brakes: 2 % of the figure or 2 mm
    assert fb["max_abs_lateral_m"] == pytest.approx(lqr["max_abs_lateral_m"], rel=0.02, abs=2e-3), msg
    assert fb["max_abs_heading_deg"] == pytest.approx(lqr["max_abs_heading_deg"], rel=0.02, abs=5e-3), msg


def _grip_case(mpc: ConstrainedMpc, x, vx, d):
    """What the grip rows should hold, simulated by scipy's expm: each block's last step's
    main-gear side force k_r (b r - vy) / v for a plan U, and the cap share S - need there."""
    tn = mpc.tuning
    nb = len(tn.blocks)
    blk = np.repeat(np.arange(nb), tn.blocks)
    ends = np.cumsum(tn.blocks) - 1
    k = mpc.braking.numbers
    cap = tn.grip_share * (k[B.B_GEAR_FMAX_L] + k[B.B_GEAR_FMAX_R])
    t_blocks = np.concatenate([[0.0], np.cumsum(tn.blocks)[1:] * tn.step_s])

    def forces(u_blocks):
        f, out = np.asarray(x, dtype=float), []
        for step, v in enumerate(_step_speeds(mpc, vx)):
            p, gu, gd = _zoh(mpc, v, tn.step_s)
            f = p @ f + gu @ u_blocks[blk[step]] + gd @ d
            if step in ends:
                out.append(mpc.design.kr_N_per_rad * (mpc.design.b_m * f[1] - f[0]) / v)
        return np.array(out)

    caps = np.array([cap - mpc.braking.needed_force_N(max(vx - mpc.ctx.target_decel_mps2 * t, 0.0)) for t in t_blocks])
    return forces, caps


def test_the_grip_rows_are_the_main_gears_side_force_within_what_braking_leaves():
    """Each row, for any plan: +-F/GS - L - s <= hi; so row . U (scaled) + (cap - need)/GS - hi
    must be +-F/GS of the plan, F simulated independently (matrix exponential, step by step)."""
    mpc = ConstrainedMpc(CTX)
    x, vx, d = np.array([0.8, 0.01, 1.0, 0.02, 0.5]), 60.0, np.array([2e5, -1e4])
    _, _, lo, hi = mpc.qp(x, vx, LateralEstimate(*x[:4], *d))
    forces, caps = _grip_case(mpc, x, vx, d)
    gs, nv = mpc._given_up_scale, mpc.n_var
    first = mpc._grip_first_val
    rng = np.random.default_rng(3)
    for _ in range(3):
        u = rng.uniform(-1.0, 1.0, nv)  # scaled inputs, within their boxes
        f = forces((u * mpc._scale).reshape(-1, 2))
        for j in range(len(caps)):
            for r, sign in enumerate((1.0, -1.0)):
                row = 2 * j + r
                got = mpc._rows_vals[first + row * nv : first + (row + 1) * nv] @ u + caps[j] / gs - hi[mpc._grip_rows + row]
                assert got == pytest.approx(sign * f[j] / gs, rel=1e-6, abs=1e-9), f"block {j}, sign {sign}: {got * gs:.1f} N vs {sign * f[j]:.1f} N"


def test_the_edge_rows_exist_only_when_on_and_are_the_predicted_cg_within_the_band():
    """Off by default, not built (the programme is 2 rows per prediction step and one slack
    smaller); on, each row pair is +-y_{k+1} of the plan against the band, y simulated
    independently (matrix exponential, step by step)."""
    off, on = ConstrainedMpc(CTX), ConstrainedMpc(CTX, tuning=MpcTuning(edge_cost=10.0))
    assert not off.layout.edges and on.layout.edges and off.layout.edge is None
    assert (on.layout.n_rows - off.layout.n_rows, on.n_all - off.n_all) == (2 * on.n_steps + 1, 1), (on.layout, off.layout)
    x, vx, d = np.array([0.3, 0.01, 4.0, 0.02, 0.5]), 60.0, np.array([1e5, -5e3])
    _, _, _, hi = on.qp(x, vx, LateralEstimate(*x[:4], *d))
    tn, nv = on.tuning, on.n_var
    blk = np.repeat(np.arange(len(tn.blocks)), tn.blocks)
    u = np.random.default_rng(5).uniform(-1.0, 1.0, nv)
    f, ys = x.copy(), []
    for step, v in enumerate(_step_speeds(on, vx)):
        p, gu, gd = _zoh(on, v, tn.step_s)
        f = p @ f + gu @ (u * on._scale).reshape(-1, 2)[blk[step]] + gd @ d
        ys.append(f[2])
    for k, y in enumerate(ys):
        for r, sign in enumerate((1.0, -1.0)):
            row = 2 * k + r
            got = on._rows_vals[row * nv : (row + 1) * nv] @ u - hi[on._edge_rows + row] + on._edge_y
            assert got == pytest.approx(sign * y, rel=1e-6, abs=1e-9), f"step {k}, sign {sign}: {got:.4f} m vs {sign * y:.4f} m"


def test_the_plan_gives_up_braking_for_the_side_force_it_asks_of_the_gears():
    """Sliding sideways at 3.5 m/s on a split at 3 m/s^2: the plan's side force at the main gears
    asks more than the friction braking leaves. With the grip rows the plan gives up braking
    for it (each block's L at least F - (S - need), up to the slack); without, it gives up
    nothing in the block that goes out now."""
    x, vx, d = np.array([-3.5, 0.0, 0.0, 0.0, 0.0]), 60.0, np.zeros(2)
    ctx = dataclasses.replace(CTX, target_decel_mps2=3.0)
    given_up = {}
    for share in (1.0, 0.0):
        mpc = ConstrainedMpc(ctx, tuning=MpcTuning(grip_share=share))
        mpc.law(x, vx, LateralEstimate(*x[:4], *d))
        sol = np.array(mpc._solver._solver.solution.x)
        given_up[share] = sol[mpc.n_var : mpc.n_var + mpc.n_blocks] * mpc._given_up_scale
        slack = sol[-1] * mpc._given_up_scale
        if share:
            forces, caps = _grip_case(mpc, x, vx, d)
            f = forces(mpc.plan)
            short = np.abs(f) - caps  # what each block's braking must give up, or the slack take
            msg = f"side force {f.round()} N, cap {caps.round()} N, given up {given_up[share].round()} N, slack {slack:.0f} N"
            assert short.max() > 0.0, f"the case does not ask more than friction leaves: {msg}"
            assert np.all(given_up[share] + slack >= short - 1e-3 * np.abs(short).max()), msg
    msg = f"given up per block with the rows {given_up[1.0].round()} N, without {given_up[0.0].round()} N"
    assert given_up[1.0][0] > 5e4 and abs(given_up[0.0][0]) < 1.0, msg  # the first block: what goes out now
