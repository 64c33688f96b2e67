"""``mpc``: our constrained model predictive control, a step beyond the study's weighted MPC.

One quadratic programme per control period, solved by OSQP, set up once (its sparsity never
changes) and only updated and warm-started in the loop. Differences from the paper, and why:

- Prediction along the deceleration profile. The study's LQR and MPC freeze the speed over the
  horizon, and Section 4.6 blames their errors on it (the weights W(k) of eq. 34 only soften
  that). Here step k of the horizon uses the reference model at vx - a* t (held at the model's
  MIN_SPEED_MPS): a linear time-varying prediction, so the horizon is weighted uniformly.
- Coarse prediction step, exact discretisation. 0.1 s steps over 2 s keep the programme small
  and see far enough for the slow lateral drift; the step is discretised by a matrix
  exponential (zero-order hold), not eq. (28)'s Euler, which at 0.1 s is unstable at low speed
  where the tyres' 1/Vx terms make the model stiff.
- Known disturbances. The estimator's yaw-moment and side-force disturbances are held constant
  over the horizon as known inputs, so the plan cancels the mu-split's braking yaw moment at
  once instead of letting the integral of y build up until it does (the paper has no
  disturbance model).
- Move blocking: the inputs are held over blocks of 1, 1, 2, 3, 5, 8 steps, 12 variables in all.
- Hard limits rather than weights: rudder angle and rate, and Mt within what differential
  braking can give on this runway while the target deceleration holds.
- The main gears' grip. The linear model's main-gear side force grows with the slip angle
  without bound, and does not fall when a gear brakes; the tyres' does both (eq. 11-13). The
  plan keeps that side force within what friction leaves after the braking it plans
  (MpcTuning.grip_share), and so gives up braking where direction needs the side force.
- Absolute inputs with the shared ``Weights`` (as ``lqr``), where eq. (35)-(38) optimise
  increments; a small penalty on the moves keeps the plan from chattering on estimator noise.
- When OSQP has no solved answer within its own time limit, this period's command is the
  ``lqr`` law (clipped to the same limits) and Fault.SOLVER_FALLBACK is raised.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from controllers import mpc_qp
from controllers.base import ControllerContext
from controllers.estimator import LateralEstimate
from controllers.lane import LanePlanner, LaneTuning
from controllers.lateral import LateralController, Weights
from controllers.lqr import LqrTuning, finite_horizon_gain
from controllers.mpc_layout import ProgrammeLayout
from controllers.refmodel import C_D, MIN_SPEED_MPS, N_INPUTS, N_STATES
from controllers.types import Diagnostics, Fault

N_DIST = 2  # [yaw moment, side force], as the estimator carries them


@dataclass(frozen=True)
class MpcTuning:
    step_s: float = 0.1
    blocks: tuple[int, ...] = (1, 1, 2, 3, 5, 8)  # prediction steps per input block: 2 s
    # Each value's reason, and what was tried before it: docs/model.md, "mpc's tuning".
    rudder_move_rad: float = math.radians(5.0)  # move penalty: Bryson size of one block-to-block change
    yaw_moment_move_Nm: float = 1.5e5
    decel_given_up_mps2: float = 0.3  # Bryson size of the deceleration given up for direction
    command_rate_factor: float = 10.0  # the command's rate limit, x the servo's: 4 deg a period at most
    # the runway's edges (off by default): the predicted CG kept edge_margin_m inside half the
    # width less half the main gears' track, softly, a slack costing edge_cost per metre and m^2
    edge_margin_m: float = 0.5
    edge_cost: float = 0.0
    # the main gears' grip: the side force the model asks of them within what friction leaves
    # after braking, the friction circle's chord F_y <= mu Fz - F_x summed over the gears;
    # soft, a slack in units of the given-up braking's size costing grip_cost. 0 switches it off
    grip_share: float = 1.0
    grip_cost: float = 1.0
    lane: LaneTuning = LaneTuning()  # the line held on a split (controllers/lane.py)
    taylor_order: int = 4
    squarings: int = 5  # exp(M) = exp(M / 32)^32: |M / 32| < 0.25, error < 1e-6 at any speed
    time_limit_s: float = 0.8e-3  # OSQP's own clock, update included; only with ctx.realtime
    # in real time a backstop (at about 1 us an iteration the time limit comes first); in SIL and lockstep the
    # limit itself: at 1000 the envelope's hardest programmes (an edge row and the grip rows active at once) fell
    # back to the LQR law in 217 periods of 66 runs, one of them then leaving the runway; 20000 leaves none there
    max_iter: int = 20000
    eps: float = 1e-5  # in the scaled variables: 2e-4 deg of rudder, 3 N m of Mt


def _speed_basis(v: np.ndarray) -> np.ndarray:
    """[1, 1/v, v, v^2]: every entry of the reference model (eq. 22-26) is a combination."""
    return np.stack([np.ones_like(v), 1.0 / v, v, v * v], axis=-1)


class ConstrainedMpc(LateralController):
    name = "mpc"

    def __init__(
        self,
        ctx: ControllerContext,
        weights: Weights = Weights(),
        tuning: MpcTuning = MpcTuning(),
        lqr_tuning: LqrTuning = LqrTuning(),
        study_brakes: bool | None = None,
        **solver_settings,
    ):
        super().__init__(ctx, weights, study_brakes=study_brakes)
        self.tuning = tuning
        self.lqr_tuning = lqr_tuning
        self.decel = ctx.target_decel_mps2
        self.rudder_rate_radps = ctx.aircraft.rudder.rate_limit_radps
        self.fallbacks = 0
        self.last_status = ""
        h, blocks = tuning.step_s, tuning.blocks
        self.n_steps = sum(blocks)
        self.n_blocks = nb = len(blocks)
        self.n_var = nv = N_INPUTS * nb
        self.block_of_step = np.repeat(np.arange(nb), blocks)
        starts = np.concatenate([[0], np.cumsum(blocks)])
        self._t_mid = (np.arange(self.n_steps) + 0.5) * h  # each step's model at its mid-time speed
        # Mt bounds: the first block's at the present speed (it goes out now), each later
        # block's at its end (they change little over a block)
        self._t_mt_bounds = np.concatenate([[0.0], starts[2:] * h])

        self._fit_model()
        self._cost(weights, tuning)
        # response of x_{k+1} to [x0 | U | d], all steps: x_{k+1} = Phi_k x_k + Gamma_k [u_k; d]
        # makes resp_{k+1} = Phi_k resp_k + drive_k, where drive_k holds Gamma_k's input columns
        # in step k's block and its disturbance columns
        n_col = N_STATES + nv + N_DIST
        self._resp = np.zeros((self.n_steps, N_STATES, n_col))

        a_csc = self._constraints(weights, tuning, starts)
        self._setup_solver(tuning, a_csc, solver_settings)
        # build's inputs by name, holding the arrays above (it writes into the work's in place)
        self._hold = mpc_qp.Hold(self._coeffs_flat, float(tuning.step_s / 2**tuning.squarings), int(tuning.taylor_order), int(tuning.squarings))
        self._qp_cost = mpc_qp.Cost(self.block_of_step, self._sqrt_qz, self._h_fixed, self._move_first, self._scale,
                                    float(self._cost_norm), *self._triu)  # fmt: skip
        self._qp_work = mpc_qp.Work(self._phi, self._gam, self._resp, self._px_inputs, self._q)
        self.plan = np.zeros((nb, N_INPUTS))  # the last solved input blocks [delta_r, Mt]
        # the line held (controllers/lane.py); the study's brakes assume each gear on its own half
        self.lanes = LanePlanner(ctx.mu_left, ctx.mu_right, ctx.aircraft.half_track_m, ctx.runway_width_m, self.ts,
                                 tuning.lane if not self.study_brakes else LaneTuning(enabled=False))  # fmt: skip
        self._ref_integral = 0.0  # of the line held, m s: the integral state is then of y - y_ref
        self._rudder_most = self.design.rudder_force_N_per_rad_m2s2 * self.design.rudder_arm_m * self.rudder_limit_rad
        self._solution = None  # (x, U, estimate) of the last solve, for the diagnostics
        self._t_end = (np.arange(self.n_steps) + 1.0) * h  # when each predicted state holds

    def _fit_model(self) -> None:
        # [Ae | Be | Ee] as a combination of _speed_basis: fitted at four speeds, checked at a
        # fifth, so the model stays DesignModel.continuous however that is written
        fit_v = np.array([5.0, 15.0, 35.0, 60.0])
        coeffs = np.linalg.solve(_speed_basis(fit_v), np.stack([self._continuous(v).ravel() for v in fit_v]))
        self._coeffs_flat = coeffs
        check = (_speed_basis(np.array(47.0)) @ coeffs).reshape(N_STATES, -1)
        assert np.allclose(check, self._continuous(47.0), rtol=1e-9, atol=1e-9), "reference model is not in [1, 1/v, v, v^2]"
        self._phi = np.zeros((self.n_steps, N_STATES, N_STATES))
        self._gam = np.zeros((self.n_steps, N_STATES, N_INPUTS + N_DIST))

    def _cost(self, weights: Weights, tuning: MpcTuning) -> None:
        blocks, nb, nv = tuning.blocks, self.n_blocks, self.n_var
        # cost: Weights on z = [r, y, theta, y_int] each step, on u each step of each block;
        # variables are scaled by the sizes one accepts, so OSQP sees numbers near 1
        assert np.array_equal(C_D, np.eye(N_STATES)[1:]), "z is taken as x[1:]"
        qz = np.diag(weights.qz())
        self._sqrt_qz = np.sqrt(qz)[:, None]
        self._scale = np.tile([weights.rudder_rad, weights.yaw_moment_Nm], nb)
        r = np.diag(weights.r())
        h_input = np.diag(np.repeat(blocks, N_INPUTS) * np.tile(r, nb))
        move = np.zeros((nv, nv))  # first differences of each input, the first against u_prev
        for i in range(nv):
            move[i, i] = 1.0
            if i >= N_INPUTS:
                move[i, i - N_INPUTS] = -1.0
        lam = np.tile(1.0 / np.square([tuning.rudder_move_rad, tuning.yaw_moment_move_Nm]), nb)
        self._h_fixed = h_input + move.T @ (lam[:, None] * move)
        self._move_first = lam[:N_INPUTS]  # q term -lam u_prev on the first block
        self._cost_norm = 1.0 / self.n_steps

    def _constraints(self, weights: Weights, tuning: MpcTuning, starts: np.ndarray) -> sp.csc_matrix:
        """A of the programme (``self.layout``), its bounds, and where the rows rebuilt each period sit."""
        ctx, h, nb, nv = self.ctx, tuning.step_s, self.n_blocks, self.n_var
        # the braking given up per block: slack variables L_j >= 0 after the inputs, with
        # L_j >= need_j - (the most the gears give at block j's Mt): the largest total a force
        # difference d = Mt/c leaves is min(2 F_l,max - d, 2 F_r,max + d) (braking.py)
        self._given_up_scale = self.design.mass_kg * tuning.decel_given_up_mps2  # N, as the cost sizes it
        width = ctx.runway_width_m
        self._edge_y = (0.5 * width - ctx.aircraft.half_track_m - tuning.edge_margin_m) if width and tuning.edge_cost > 0 else None
        lay = self.layout = ProgrammeLayout(nb, self.n_steps, edges=self._edge_y is not None)
        self.n_all = n_all = lay.n_vars
        a = np.zeros((lay.n_rows, n_all))
        a[:n_all, :n_all] = np.eye(n_all)
        for j, row in enumerate(range(lay.moves.start, lay.moves.stop)):  # rudder of block j + 1 less block j's
            a[row, lay.input_of(j + 1, 0)] = 1.0
            a[row, lay.input_of(j, 0)] = -1.0
        mt_per_l = weights.yaw_moment_Nm / (self.ctx.aircraft.half_track_m * self._given_up_scale)  # (Mt/c) / L, scaled
        for j in range(nb):
            row, given_up, mt = lay.lost.start + 2 * j, lay.given_up.start + j, lay.input_of(j, 1)
            a[row, given_up], a[row, mt] = 1.0, -mt_per_l  # L - d >= need - 2 F_l,max
            a[row + 1, given_up], a[row + 1, mt] = 1.0, mt_per_l  # L + d >= need - 2 F_r,max
        self._lost_rows = lay.lost.start
        self._edge_rows = lay.edge_rows.start
        self._grip_rows = lay.grip_rows.start
        a[lay.edge_rows.start:, :nv] = 1.0  # placeholders: the pattern is dense in the inputs
        if lay.edges:
            a[lay.edge_rows, lay.edge] = -1.0
        for j in range(nb):  # +-F - L_j - s
            row = lay.grip_rows.start + 2 * j
            a[row:row + 2, lay.given_up.start + j] = -1.0
            a[row:row + 2, lay.grip] = -1.0
        self._grip_step = starts[1:] - 1  # each block's last step
        move_lim = self.rudder_rate_radps * h / weights.rudder_rad
        inf = osqp.constant("OSQP_INFTY")
        self._inf = inf
        rebuilt = lay.n_rows - lay.edge_rows.start  # the edge and grip rows: one-sided, bounds set each period
        self._l = np.concatenate([np.zeros(n_all), np.full(nb - 1, -move_lim), np.zeros(2 * nb), np.full(rebuilt, -inf)])
        self._u = np.concatenate([np.zeros(nv), np.full(n_all - nv, inf), np.full(nb - 1, move_lim), np.full(2 * nb, inf),
                                  np.full(rebuilt, inf)])  # fmt: skip
        a_csc = sp.csc_matrix(a)
        # where each edge and grip row's input entries sit in the CSC data, row by row (the
        # update order)
        pos = {}
        for col in range(nv):
            for i in range(a_csc.indptr[col], a_csc.indptr[col + 1]):
                pos[(a_csc.indices[i], col)] = i
        self._rows_idx = np.array([pos[(r, col)] for r in range(lay.edge_rows.start, lay.n_rows) for col in range(nv)], dtype=np.int64)
        self._rows_vals = np.zeros(self._rows_idx.size)
        self._grip_first_val = (lay.edge_rows.stop - lay.edge_rows.start) * nv  # the grip rows' entries follow the edge rows'
        self._rudder_box = self.rudder_limit_rad / weights.rudder_rad
        return a_csc

    def _setup_solver(self, tuning: MpcTuning, a_csc: sp.csc_matrix, solver_settings: dict) -> None:
        lay, blocks, nv, n_all = self.layout, tuning.blocks, self.n_var, self.n_all
        # P: the inputs' dense block (upper triangle, column by column, built each period), then
        # the given-up braking's fixed diagonal (blocks[j] steps, each (L / size)^2)
        rows, cols = np.triu_indices(nv)
        order = np.lexsort((rows, cols))  # CSC of the upper triangle: column by column
        self._triu = (rows[order].astype(np.int64), cols[order].astype(np.int64))
        self._px_inputs = np.zeros(order.size)
        slack_weights = [tuning.edge_cost] * lay.edges + [tuning.grip_cost]
        self._px = np.concatenate([self._px_inputs, np.asarray(blocks, dtype=float) * self._cost_norm, slack_weights])
        self._q = np.zeros(nv)
        self._q_all = np.zeros(n_all)
        self._q_all[lay.slacks] = slack_weights
        diag = np.arange(lay.given_up.start, n_all)  # the given-up braking and the slacks
        pattern = sp.csc_matrix((np.ones(order.size + diag.size), (np.concatenate([rows[order], diag]), np.concatenate([cols[order], diag]))),
                                shape=(n_all, n_all))  # fmt: skip
        self._solver = osqp.OSQP()
        settings = dict(
            verbose=False, warm_starting=True, polishing=False, eps_abs=tuning.eps, eps_rel=tuning.eps,
            max_iter=tuning.max_iter,
        )  # fmt: skip
        if self.ctx.realtime:
            settings["time_limit"] = tuning.time_limit_s
        settings.update(solver_settings)
        self._solver.setup(P=pattern, q=self._q_all.copy(), A=a_csc, l=self._l, u=self._u, **settings)

    def _continuous(self, v: float) -> np.ndarray:
        ae, be = self.design.continuous(v)
        ee = np.zeros((N_STATES, N_DIST))  # the estimator's disturbance inputs
        ee[1, 0] = 1.0 / self.design.yaw_inertia_kgm2
        ee[0, 1] = 1.0 / self.design.mass_kg
        return np.hstack([ae, be, ee])

    def discretise(self, vx_mps: float) -> tuple[np.ndarray, np.ndarray]:
        """(Phi_k, Gamma_k) of every prediction step along the deceleration profile, stacked:
        x_{k+1} = Phi_k x_k + Gamma_k [u_k; d]. Zero-order hold by Taylor series of the
        augmented matrix exponential, with scaling and squaring (``mpc_qp.discretise``)."""
        hold = self._hold
        mpc_qp.discretise(hold.coeffs, self._step_speeds(vx_mps), hold.dt_scaled, hold.taylor_order, hold.squarings, self._phi, self._gam)
        return self._phi, self._gam

    def _step_speeds(self, vx_mps: float) -> np.ndarray:
        return np.maximum(vx_mps - self.decel * self._t_mid, MIN_SPEED_MPS)

    def qp(self, x: np.ndarray, vx_mps: float, est: LateralEstimate,
           x_true: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(P's upper triangle column by column, q, l, u) of this period's programme in scaled
        variables U / scale: min 0.5 U'PU + q'U with l <= A U <= u.

        The cost: the response of every predicted state to [x0 | U | d] (``self._resp``),
        z = x[1:] weighted by Q_z each step, inputs by R on each step of their block, block-to-
        block moves by the move penalty. The limits: the rudder's box on every block and its
        rate on the first (what goes out this period); each block's Mt within what the
        braking function can give at that block's speed; the main gears' side force within
        what that block's braking leaves of their friction (``mpc_qp.grip_rows``), softly.
        Built by ``mpc_qp.build``.

        ``x`` is relative to the line held (its y and integral shifted: the model does not
        depend on y); the edges' rows are on ``x_true``, the state on the runway (default ``x``)."""
        tn = self.tuning
        d = np.array([est.yaw_moment_disturbance_Nm, est.side_force_disturbance_N])
        u_prev = np.asarray(self.u_prev, dtype=float)
        x = np.asarray(x, dtype=float)
        v_steps = self._step_speeds(vx_mps)
        mpc_qp.build(self._hold, self._qp_cost, v_steps, x, d, u_prev, self._qp_work)
        self._px[: self._px_inputs.size] = self._px_inputs
        self._q_all[: self.n_var] = self._q
        lo, hi = self._l.copy(), self._u.copy()
        mpc_qp.bounds(self.braking.numbers, vx_mps, self.decel, self._t_mt_bounds, self._rudder_box, self.rudder_limit_rad,
                      self.tuning.command_rate_factor * self.rudder_rate_radps * self.ts, u_prev, self._scale, lo, hi)  # fmt: skip
        mpc_qp.given_up_bounds(self.braking.numbers, vx_mps, self.decel, self._t_mt_bounds, self._given_up_scale,
                               self._lost_rows, lo)  # fmt: skip
        if self.layout.edges:
            mpc_qp.edge_rows(self._resp, x if x_true is None else np.asarray(x_true, dtype=float), d, self._scale,
                             self._edge_y, self._edge_rows, self._rows_vals, hi)  # fmt: skip
        mpc_qp.grip_rows(self._resp, x, d, self._scale, self.braking.numbers, vx_mps, self.decel, self._t_mt_bounds,
                         v_steps, self._grip_step, self.design.kr_N_per_rad, self.design.b_m, tn.grip_share,
                         self._given_up_scale, self._inf, self._grip_rows, self._grip_first_val, self._rows_vals, hi)  # fmt: skip
        return self._px, self._q_all, lo, hi

    def law(self, x: np.ndarray, vx_mps: float, est: LateralEstimate) -> tuple[float, float, Fault]:
        y_ref = self.lanes.update(self.braking.numbers, vx_mps, est.yaw_moment_disturbance_Nm,
                                  self._rudder_most * vx_mps * vx_mps)  # fmt: skip
        self._ref_integral += y_ref * self.ts
        x_true = x
        if y_ref or self._ref_integral:
            x = x.copy()
            x[2] -= y_ref
            x[4] -= self._ref_integral
        px, q, lo, hi = self.qp(x, vx_mps, est, x_true)
        # OSQP's own solver object, not the wrapper's update()/solve(): they copy and check
        # every vector and build a results namespace each call, three times the solve itself
        solver = self._solver._solver
        solver.update_data_vec(q=q, l=lo, u=hi)
        solver.update_data_mat(P_x=px, P_i=None, A_x=self._rows_vals, A_i=self._rows_idx)
        solver.solve()
        info = solver.info
        self.last_status = info.status
        first = self._scale[:N_INPUTS]
        lim_lo, lim_hi = lo[:N_INPUTS] * first, hi[:N_INPUTS] * first  # this period's limits
        if info.status_val != osqp.SolverStatus.OSQP_SOLVED:
            self.fallbacks += 1
            self._solution = None
            u = np.clip(-self.lqr_gain(vx_mps) @ x, lim_lo, lim_hi)
            return float(u[0]), float(u[1]), Fault.SOLVER_FALLBACK
        sol = np.array(solver.solution.x)[: self.n_var] * self._scale
        self.plan = sol.reshape(self.n_blocks, N_INPUTS)
        self._solution = (x_true, sol, est)  # the plan's positions are then the true ones
        u = np.clip(self.plan[0], lim_lo, lim_hi)  # ADMM meets bounds to its tolerance; this exactly
        return float(u[0]), float(u[1]), Fault.NONE

    def diagnostics(self) -> Diagnostics:
        est = self._last_estimate
        if self._solution is None or est is None:
            return dataclasses.replace(super().diagnostics(), solver_status=self.last_status, line_y_m=self.lanes.y_ref_m)
        x, u, sol_est = self._solution
        # x_{k+1} for every step, from the last qp(): one compiled product, so that a recorded
        # run pays a few microseconds a period for its plan
        plan = mpc_qp.predict(self._resp, x, u, sol_est.yaw_moment_disturbance_Nm, sol_est.side_force_disturbance_N,
                              self.block_of_step)  # fmt: skip
        return Diagnostics(est.vy_mps, est.yaw_rate_radps, est.y_m, est.heading_rad, est.yaw_moment_disturbance_Nm,
                           est.side_force_disturbance_N, self.lanes.y_ref_m, self.last_status, self._t_end,
                           plan[:, 0], plan[:, 1], plan[:, 2], plan[:, 3])  # fmt: skip

    def lqr_gain(self, vx_mps: float) -> np.ndarray:
        """``lqr``'s gain at this speed (RecedingHorizonLqr.gain), for the fallback. Computed
        only when needed: about 0.6 ms, on top of the solve that ran out of time."""
        ad, bd = self.design.discrete(vx_mps, self.ts)
        q = self.weights.qx()
        s = q if self.lqr_tuning.terminal_weight == "q" else np.zeros_like(q)
        return finite_horizon_gain(ad, bd, q, self.weights.r(), s, self.lqr_tuning.horizon_steps)
