"""``mpc``'s quadratic programme, built each period by one compiled kernel.

``ConstrainedMpc.qp`` (controllers/mpc.py) documents the programme; this is its arithmetic on
flat arrays, so that building it costs tens of microseconds instead of the few hundred that a
hundred small numpy calls did. The layouts follow the numpy form line by line.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from controllers.braking_kernel import B_GEAR_FMAX_L, B_GEAR_FMAX_R, needed_force, yaw_moment_bounds
from plant.jit import njit

N_STATES, N_INPUTS, N_DIST = 5, 2, 2


class Hold(NamedTuple):
    """The zero-order hold's numbers (``discretise``), fixed at set-up."""

    coeffs: np.ndarray  # [A | G] over the basis [1, 1/v, v, v^2], (4, 5 * (5 + 2 + 2))
    dt_scaled: float  # the step over 2^squarings, s
    taylor_order: int
    squarings: int


class Cost(NamedTuple):
    """The cost's fixed parts (``build``), in the scaled variables U / scale."""

    block_of_step: np.ndarray  # each prediction step's input block
    sqrt_qz: np.ndarray  # (4, 1): the weights' square roots on z = x[1:]
    h_fixed: np.ndarray  # (nv, nv): the inputs' own weights and the block-to-block moves'
    move_first: np.ndarray  # (2,): the first block's move weights (against u_prev)
    scale: np.ndarray  # (nv,): the sizes one accepts of each input
    cost_norm: float  # 1 / steps
    triu_rows: np.ndarray  # P's upper triangle, column by column
    triu_cols: np.ndarray


class Work(NamedTuple):
    """What ``build`` writes, in place: every step's (Phi, Gamma), the response of each predicted
    state to [x0 | U | d] (kept for the diagnostics and the edge and grip rows), P's upper
    triangle and q."""

    phi: np.ndarray  # (steps, 5, 5)
    gam: np.ndarray  # (steps, 5, 2 + 2)
    resp: np.ndarray  # (steps, 5, 5 + nv + 2)
    px: np.ndarray
    q: np.ndarray


@njit
def discretise(coeffs, v, dt_scaled, taylor_order, squarings, phi, gam):
    """Zero-order hold of x' = A x + G [u; d] at each speed of ``v``: exp of the augmented
    matrix [[A, G], [0, 0]] dt by a Taylor series in Horner form, with scaling and squaring.
    The augmented matrix's lower rows are zero, so only its top blocks are carried:
    exp = [[Phi, Gamma], [0, I]]. ``coeffs``: [A | G] over the basis [1, 1/v, v, v^2]."""
    nb = coeffs.shape[1] // N_STATES  # columns of [A | G]
    ng = nb - N_STATES
    a = np.empty((N_STATES, N_STATES))
    g = np.empty((N_STATES, ng))
    e11 = np.empty((N_STATES, N_STATES))
    e12 = np.empty((N_STATES, ng))
    t11 = np.empty((N_STATES, N_STATES))
    t12 = np.empty((N_STATES, ng))
    for k in range(v.shape[0]):
        vk = v[k]
        basis = (1.0, 1.0 / vk, vk, vk * vk)
        for i in range(N_STATES):
            for j in range(nb):
                c = 0.0
                for m in range(4):
                    c += basis[m] * coeffs[m, i * nb + j]
                c *= dt_scaled
                if j < N_STATES:
                    a[i, j] = c
                else:
                    g[i, j - N_STATES] = c
        # Horner: I + M (I + M/2 (I + M/3 (...)))
        inv = 1.0 / taylor_order
        for i in range(N_STATES):
            for j in range(N_STATES):
                e11[i, j] = a[i, j] * inv + (1.0 if i == j else 0.0)
            for j in range(ng):
                e12[i, j] = g[i, j] * inv
        for order in range(taylor_order - 1, 0, -1):
            inv = 1.0 / order
            for i in range(N_STATES):
                for j in range(N_STATES):
                    acc = 0.0
                    for m in range(N_STATES):
                        acc += a[i, m] * e11[m, j]
                    t11[i, j] = acc * inv + (1.0 if i == j else 0.0)
                for j in range(ng):
                    acc = g[i, j]
                    for m in range(N_STATES):
                        acc += a[i, m] * e12[m, j]
                    t12[i, j] = acc * inv
            e11[:, :], e12[:, :] = t11, t12
        for _ in range(squarings):  # [[E11, E12], [0, I]]^2 = [[E11 E11, E11 E12 + E12], [0, I]]
            for i in range(N_STATES):
                for j in range(N_STATES):
                    acc = 0.0
                    for m in range(N_STATES):
                        acc += e11[i, m] * e11[m, j]
                    t11[i, j] = acc
                for j in range(ng):
                    acc = e12[i, j]
                    for m in range(N_STATES):
                        acc += e11[i, m] * e12[m, j]
                    t12[i, j] = acc
            e11[:, :], e12[:, :] = t11, t12
        phi[k] = e11
        gam[k] = e12


def build(hold: Hold, cost: Cost, v_steps, x, d, u_prev, work: Work) -> None:
    """This period's cost into ``work``: ``px`` (P's upper triangle, column by column) and
    ``q``, in the scaled variables; ``resp`` (n_steps, 5, 5 + nv + 2) the response of each
    predicted state to [x0 | U | d]. ``v_steps``: each step's speed; ``x`` the state, ``d`` the
    disturbance estimate, ``u_prev`` the last command. The kernel takes them as positional
    arrays: numba types a tuple argument in Python on every call, an array in C (measured: the
    named tuples passed to the kernel itself made mpc's step 5 % slower, 171 against 163 us a
    step, the median of twelve runs of 2000 steps each, the two versions taking turns)."""
    _build(*hold, *cost, v_steps, x, d, u_prev, *work)


@njit
def _build(coeffs, dt_scaled, taylor_order, squarings, block_of_step, sqrt_qz, h_fixed, move_first, scale, cost_norm,
           triu_rows, triu_cols, v_steps, x, d, u_prev, phi, gam, resp, px, q):  # fmt: skip
    """``build``'s arithmetic, on the named tuples' fields in their order."""
    n_steps = v_steps.shape[0]
    nv = scale.shape[0]
    n_col = resp.shape[2]
    c_d = N_STATES + nv
    discretise(coeffs, v_steps, dt_scaled, taylor_order, squarings, phi, gam)
    # resp_{k+1} = Phi_k resp_k + drive_k; drive_k: Gamma_k's input columns in step k's block
    # and its disturbance columns; resp_{-1} = [I | 0 | 0]
    # step k depends on the blocks up to its own only: columns of later blocks stay zero, and
    # the loops below skip them
    for k in range(n_steps):
        blk = N_STATES + N_INPUTS * block_of_step[k]
        live = blk + N_INPUTS  # columns [x0 | blocks so far]
        for i in range(N_STATES):
            for j in range(n_col):
                if blk + N_INPUTS <= j < c_d:
                    resp[k, i, j] = 0.0
                    continue
                if k == 0:
                    acc = phi[0, i, j] if j < N_STATES else 0.0
                else:
                    acc = 0.0
                    for m in range(N_STATES):
                        acc += phi[k, i, m] * resp[k - 1, m, j]
                if blk <= j < live:
                    acc += gam[k, i, j - blk]
                elif j >= c_d:
                    acc += gam[k, i, N_INPUTS + j - c_d]
                resp[k, i, j] = acc
    # gram = Z_u' Z over the weighted outputs z = x[1:] of every step (its U x U block is
    # symmetric: the upper triangle is all P needs)
    gram = np.zeros((nv, n_col))
    for k in range(n_steps):
        live = N_INPUTS * (block_of_step[k] + 1)
        for i in range(1, N_STATES):
            w2 = sqrt_qz[i - 1, 0] * sqrt_qz[i - 1, 0]
            for a_ in range(live):
                za = w2 * resp[k, i, N_STATES + a_]
                for j in range(N_STATES):
                    gram[a_, j] += za * resp[k, i, j]
                for j in range(a_, live):
                    gram[a_, N_STATES + j] += za * resp[k, i, N_STATES + j]
                for j in range(c_d, n_col):
                    gram[a_, j] += za * resp[k, i, j]
    for n in range(triu_rows.shape[0]):
        i, j = triu_rows[n], triu_cols[n]
        px[n] = (scale[i] * (gram[i, N_STATES + j] + h_fixed[i, j]) * scale[j]) * cost_norm
    for i in range(nv):
        acc = 0.0
        for j in range(N_STATES):
            acc += gram[i, j] * x[j]
        for j in range(N_DIST):
            acc += gram[i, c_d + j] * d[j]
        if i < N_INPUTS:
            acc -= move_first[i] * u_prev[i]
        q[i] = (scale[i] * acc) * cost_norm


@njit
def bounds(braking, vx_mps, decel, t_mt_bounds, rudder_box, rudder_limit, rate_step, u_prev, scale, lo, hi):
    """This period's limits on the scaled variables, in place: the rudder's box on every
    block, its rate on the first; each block's Mt within what the braking function can give
    at that block's speed (``braking``: BrakingFunction.numbers)."""
    nv = scale.shape[0]
    for j in range(0, nv, 2):
        lo[j], hi[j] = -rudder_box, rudder_box
    lo[0] = max(-rudder_limit, u_prev[0] - rate_step) / scale[0]
    hi[0] = min(rudder_limit, u_prev[0] + rate_step) / scale[0]
    for j in range(t_mt_bounds.shape[0]):
        mt_lo, mt_hi = yaw_moment_bounds(braking, max(vx_mps - decel * t_mt_bounds[j], 0.0))
        lo[2 * j + 1], hi[2 * j + 1] = mt_lo / scale[1], mt_hi / scale[1]


@njit
def predict(resp, x, u, d_moment, d_force, block_of_step):
    """The plan step by step, (n_steps, 4): each predicted state's lateral position and heading,
    x_{k+1} = resp_k [x0; U; d], and the inputs [rudder, Mt] of that step's block."""
    n_steps, n_col = resp.shape[0], resp.shape[2]
    col = np.empty(n_col)
    col[:N_STATES] = x
    col[N_STATES:N_STATES + u.shape[0]] = u
    col[n_col - 2], col[n_col - 1] = d_moment, d_force
    out = np.empty((n_steps, 4))
    for k in range(n_steps):
        for o, i in enumerate((2, 3)):  # y, theta
            acc = 0.0
            for j in range(n_col):
                acc += resp[k, i, j] * col[j]
            out[k, o] = acc
        b = N_INPUTS * block_of_step[k]
        out[k, 2], out[k, 3] = u[b], u[b + 1]
    return out


@njit
def given_up_bounds(braking, vx_mps, decel, t_blocks, scale_N, first_row, lo):
    """The lower bounds of the given-up braking's two lines per block, in place: L_j -/+ d_j at
    least need_j - 2 F_max of the left / right gear, scaled by ``scale_N``."""
    two_fl, two_fr = 2.0 * braking[B_GEAR_FMAX_L], 2.0 * braking[B_GEAR_FMAX_R]
    for j in range(t_blocks.shape[0]):
        need = needed_force(braking, max(vx_mps - decel * t_blocks[j], 0.0))
        lo[first_row + 2 * j] = (need - two_fl) / scale_N
        lo[first_row + 2 * j + 1] = (need - two_fr) / scale_N


@njit
def edge_rows(resp, x, d, scale, y_max, first_row, vals, hi):
    """Each predicted CG position y_{k+1} = resp_k[y] [x0; U; d] within +-y_max less the edge
    slack: rows first_row + 2k (+y) and + 2k + 1 (-y). ``vals`` gets their input entries, row by
    row, in the scaled variables; ``hi`` their upper bounds (what x0 and d leave)."""
    n_steps, nv = resp.shape[0], scale.shape[0]
    n_col = resp.shape[2]
    for k in range(n_steps):
        free = 0.0
        for j in range(N_STATES):
            free += resp[k, 2, j] * x[j]
        free += resp[k, 2, n_col - 2] * d[0] + resp[k, 2, n_col - 1] * d[1]
        for j in range(nv):
            g = resp[k, 2, N_STATES + j] * scale[j]
            vals[(2 * k) * nv + j] = g
            vals[(2 * k + 1) * nv + j] = -g
        hi[first_row + 2 * k] = y_max - free
        hi[first_row + 2 * k + 1] = y_max + free


@njit
def grip_rows(resp, x, d, scale, braking, vx_mps, decel, t_blocks, v_steps, grip_step, kr, b, share, scale_N, inf,
              first_row, first_val, vals, hi):  # fmt: skip
    """The main gears' side force within their friction's chord (MpcTuning.grip_share), two
    rows per block j at its last step k: F = k_r (b r_k - vy_k) / v_k, the model's main-gear
    side force, within what the block's braking need - L_j leaves of share S, less the slack:

        +-F - L_j - s <= share S - need_j

    S = F_l,max + F_r,max at the present loads and surfaces; all in units of ``scale_N``.
    ``vals`` from ``first_val`` gets the rows' input entries, row by row; ``hi`` their upper
    bounds, less what x0 and the disturbances give. Off (unbounded) with ``share`` <= 0."""
    n_blocks, nv = grip_step.shape[0], scale.shape[0]
    n_col = resp.shape[2]
    cap = share * (braking[B_GEAR_FMAX_L] + braking[B_GEAR_FMAX_R])
    off = share <= 0.0
    for j in range(n_blocks):
        k = grip_step[j]
        per = kr / v_steps[k] / scale_N  # side force per rad of slip angle, in scale_N
        free = 0.0
        for c in range(N_STATES):
            free += (b * resp[k, 1, c] - resp[k, 0, c]) * x[c]
        for c in range(N_DIST):
            free += (b * resp[k, 1, n_col - N_DIST + c] - resp[k, 0, n_col - N_DIST + c]) * d[c]
        free *= per
        top = (cap - needed_force(braking, max(vx_mps - decel * t_blocks[j], 0.0))) / scale_N
        for r in range(2):
            sign = 1.0 - 2.0 * r  # +F, then -F
            base = first_val + (2 * j + r) * nv
            for c in range(nv):
                vals[base + c] = sign * per * (b * resp[k, 1, N_STATES + c] - resp[k, 0, N_STATES + c]) * scale[c]
            hi[first_row + 2 * j + r] = inf if off else top - sign * free
