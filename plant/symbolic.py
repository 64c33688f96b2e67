"""The plant's physics step as a CasADi expression: a second implementation of
``plant.kernel.advance`` for optimal control over the plant's own equations (issue 21's oracle).

The same discrete map, term for term and in the same order: loads from the last step's
accelerations, combined-slip Magic Formula forces (``plant.tyre``), air loads, semi-implicit
Euler for the body, the linearised-implicit wheel step, the rudder servo and the brake lag with
their limits. The kernel's branches become ``if_else`` and ``fmin``/``fmax``, so the expression
has derivatives wherever the kernel's path is smooth; where the kernel divides by a quantity it
has just tested (``sigma``), the symbolic form divides by the same quantity floored, which is
the same number on every path the kernel takes. ``tests/plant/test_symbolic.py`` holds it to the
kernel at random states and over 10 s trajectories.

Only the plant's own brake model is mirrored (inputs: rudder command, left and right brake
torque commands); ``plant/`` stays free of clocks, buses and files, and CasADi is imported on
first use, so nothing else in the rig needs it.
"""

from __future__ import annotations

import numpy as np

from plant import kernel as K
from plant.tyre import _SIGMA_MAX

N_CONTROLS = 3  # rudder command [rad], brake torque commands left and right [N m]


def _ca():
    import casadi

    return casadi


def _mu_at(ca, p, patches: np.ndarray, x, y):
    """``plant.kernel.mu_at``: the first patch that covers x, else the runway's halves."""
    left = y >= 0.0
    out = ca.if_else(left, p[K.P_MU_L], p[K.P_MU_R])
    for x0, x1, mu_l, mu_r in patches[::-1]:  # the first patch in the list wins: built from the last
        out = ca.if_else(ca.logic_and(x >= x0, x < x1), ca.if_else(left, mu_l, mu_r), out)
    return out


def _pure(ca, curve, x, fz, mu):
    b, c, e, mu0 = curve
    bx = b * x * (mu0 / mu)
    return fz * mu * ca.sin(c * ca.atan(bx - e * (bx - ca.atan(bx))))


def _combined(ca, lon, lat, slip, alpha, fz, mu):
    inv = 1.0 / (1.0 + slip)
    sx = slip * inv
    sy = ca.tan(alpha) * inv
    sigma = ca.sqrt(sx * sx + sy * sy)
    sigma_c = ca.fmin(sigma, _SIGMA_MAX)
    lam = sigma_c / (1.0 - sigma_c)
    safe = ca.fmax(sigma, 1e-9)  # the kernel returns 0 below 1e-9; above, this is sigma itself
    fx = _pure(ca, lon, lam, fz, mu) * (sx / safe)
    fy = _pure(ca, lat, ca.atan(sigma_c), fz, mu) * (sy / safe)
    live = ca.logic_and(fz > 0.0, sigma >= 1e-9)
    return ca.if_else(live, fx, 0.0), ca.if_else(live, fy, 0.0)


def step_expression(p: np.ndarray, patches: np.ndarray, s, u):
    """One physics step: the next state (``K.N_STATE`` entries, the kernel's order) from state
    ``s`` and controls ``u`` (``N_CONTROLS``), both CasADi symbols or numbers; ``p`` and
    ``patches`` as ``plant.kernel.pack_parameters`` / ``pack_patches`` give them."""
    ca = _ca()
    p = [float(v) for v in p]
    dt, m, iz = p[K.P_DT], p[K.P_M], p[K.P_IZ]
    a, b, c, h = p[K.P_A], p[K.P_B], p[K.P_C], p[K.P_H]
    wheelbase, weight = a + b, m * p[K.P_G]
    r_n, r_m, j_n, j_m, f_n, f_m = p[K.P_RN], p[K.P_RM], p[K.P_JN], p[K.P_JM], p[K.P_FN], p[K.P_FM]
    lon_n, lat_n = p[K.P_LON_N:K.P_LON_N + 4], p[K.P_LAT_N:K.P_LAT_N + 4]
    lon_m, lat_m = p[K.P_LON_M:K.P_LON_M + 4], p[K.P_LAT_M:K.P_LAT_M + 4]
    k_n, k_m = p[K.P_K_N], p[K.P_K_M]
    drag_k, rud_k, rud_arm = p[K.P_DRAG], p[K.P_RUD], p[K.P_RUD_ARM]
    fin_y, fin_n, wind = p[K.P_FIN_Y], p[K.P_FIN_N], p[K.P_WIND]
    d_lim, t_max = p[K.P_D_LIM], p[K.P_T_MAX]
    kp, ki, kd, t_lim = p[K.P_KP], p[K.P_KI], p[K.P_KD], p[K.P_T_LIM]
    rate_lim, hinge, j_surf = p[K.P_RATE_LIM], p[K.P_HINGE], p[K.P_J_SURF]
    b_gain, b_step, int_lim = dt / p[K.P_B_TAU], p[K.P_B_RATE] * dt, t_lim / ki
    v_min = K.MIN_WHEEL_SPEED_MPS

    d_cmd = ca.fmin(ca.fmax(u[0], -d_lim), d_lim)
    tc_l = ca.fmin(ca.fmax(u[1], 0.0), t_max)
    tc_r = ca.fmin(ca.fmax(u[2], 0.0), t_max)
    x, y, psi, vx, vy, r = s[K.S_X], s[K.S_Y], s[K.S_PSI], s[K.S_VX], s[K.S_VY], s[K.S_R]
    w_n, w_l, w_r = s[K.S_WN], s[K.S_WL], s[K.S_WR]
    dr, dr_rate, dr_int = s[K.S_DR], s[K.S_DR_RATE], s[K.S_DR_INT]
    tb_l, tb_r, ax, ay, dist = s[K.S_TB_L], s[K.S_TB_R], s[K.S_AX], s[K.S_AY], s[K.S_DIST]

    cos_p, sin_p = ca.cos(psi), ca.sin(psi)
    fz_n = ca.fmax((weight * b - m * ax * h) / wheelbase, 0.0)
    fz_main = (weight * a + m * ax * h) / wheelbase
    roll = m * ay * h / (2.0 * c)
    fz_l = ca.fmax(0.5 * fz_main - roll, 0.0)
    fz_r = ca.fmax(0.5 * fz_main + roll, 0.0)
    y_l = y - b * sin_p + c * cos_p
    y_r = y - b * sin_p - c * cos_p
    xm = x - b * cos_p
    mu_l = _mu_at(ca, p, patches, xm - c * sin_p, y_l)
    mu_r = _mu_at(ca, p, patches, xm + c * sin_p, y_r)
    mu_n = _mu_at(ca, p, patches, x + a * cos_p, y + a * sin_p)

    vxn, vyn = vx, vy + a * r
    vxl, vyl = vx - c * r, vy - b * r
    vxr = vx + c * r
    vxn_d, vxl_d, vxr_d = ca.fmax(vxn, v_min), ca.fmax(vxl, v_min), ca.fmax(vxr, v_min)
    s_n = (vxn - r_n * w_n) / vxn_d
    s_l = (vxl - r_m * w_l) / vxl_d
    s_r = (vxr - r_m * w_r) / vxr_d
    fbn, fsn = _combined(ca, lon_n, lat_n, s_n, ca.atan2(vyn, vxn_d), fz_n, mu_n)
    fbl, fsl = _combined(ca, lon_m, lat_m, s_l, ca.atan2(vyl, vxl_d), fz_l, mu_l)
    fbr, fsr = _combined(ca, lon_m, lat_m, s_r, ca.atan2(vyl, vxr_d), fz_r, mu_r)

    ux, uy = vx - wind * sin_p, vy - wind * cos_p
    q_x = ux * ux
    drag = ca.if_else(ux > 0.0, drag_k * q_x, -drag_k * q_x)
    f_rud = -rud_k * dr * q_x
    fx = -(fbn + fbl + fbr) - drag
    fy = -(fsn + fsl + fsr) + f_rud
    mz = c * (fbl - fbr) - a * fsn + b * (fsl + fsr) - f_rud * rud_arm
    if fin_y != 0.0:
        beta_air = ca.atan2(uy, ux)
        q = ux * ux + uy * uy
        fy += fin_y * q * beta_air
        mz += fin_n * q * beta_air

    ax, ay = fx / m, fy / m
    vx = vx + (ax + vy * r) * dt
    vy = vy + (ay - vx * r) * dt  # the new vx, as the kernel's in-place update has it
    r = r + mz / iz * dt
    psi = psi + r * dt
    x = x + (vx * cos_p - vy * sin_p) * dt
    y = y + (vx * sin_p + vy * cos_p) * dt
    dist = dist + ca.sqrt(vx * vx + vy * vy) * dt

    w_n = ca.fmax(w_n + dt * (r_n * (fbn - f_n * fz_n)) / j_n / (1.0 + dt * k_n * fz_n / vxn_d), 0.0)
    w_l = ca.fmax(w_l + dt * (r_m * (fbl - f_m * fz_l) - tb_l) / j_m / (1.0 + dt * k_m * fz_l / vxl_d), 0.0)
    w_r = ca.fmax(w_r + dt * (r_m * (fbr - f_m * fz_r) - tb_r) / j_m / (1.0 + dt * k_m * fz_r / vxr_d), 0.0)

    err = d_cmd - dr
    dr_int = ca.fmin(ca.fmax(dr_int + err * dt, -int_lim), int_lim)
    torque = ca.fmin(ca.fmax(kp * err + ki * dr_int - kd * dr_rate, -t_lim), t_lim)
    dr_rate = ca.fmin(ca.fmax(dr_rate + (torque - hinge * dr_rate) / j_surf * dt, -rate_lim), rate_lim)
    dr = dr + dr_rate * dt
    beyond = ca.logic_or(dr > d_lim, dr < -d_lim)
    dr_rate = ca.if_else(beyond, 0.0, dr_rate)
    dr = ca.fmin(ca.fmax(dr, -d_lim), d_lim)

    tb_l = tb_l + ca.fmin(ca.fmax((tc_l - tb_l) * b_gain, -b_step), b_step)
    tb_r = tb_r + ca.fmin(ca.fmax((tc_r - tb_r) * b_gain, -b_step), b_step)

    out = [None] * K.N_STATE
    out[K.S_X], out[K.S_Y], out[K.S_PSI], out[K.S_VX], out[K.S_VY], out[K.S_R] = x, y, psi, vx, vy, r
    out[K.S_WN], out[K.S_WL], out[K.S_WR] = w_n, w_l, w_r
    out[K.S_DR], out[K.S_DR_RATE], out[K.S_DR_INT] = dr, dr_rate, dr_int
    out[K.S_TB_L], out[K.S_TB_R], out[K.S_AX], out[K.S_AY], out[K.S_DIST] = tb_l, tb_r, ax, ay, dist
    return ca.vertcat(*out)


def step_function(p: np.ndarray, patches: np.ndarray):
    """``casadi.Function("plant_step", [s, u], [s_next])`` of one physics step (SX: cheap to
    evaluate and to differentiate, for collocation or multiple shooting)."""
    ca = _ca()
    s = ca.SX.sym("s", K.N_STATE)
    u = ca.SX.sym("u", N_CONTROLS)
    return ca.Function("plant_step", [s, u], [step_expression(p, patches, s, u)], ["s", "u"], ["s_next"])
