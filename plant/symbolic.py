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
    ``patches`` as ``plant.kernel.pack_parameters`` / ``pack_patches`` give them. The parts
    follow ``plant.kernel.advance``'s order: loads and tyres, the rigid body, the wheels, the
    rudder's actuator, the brakes."""
    ca = _ca()
    p = [float(v) for v in p]
    dt, m, iz = p[K.P_DT], p[K.P_M], p[K.P_IZ]
    d_lim = p[K.P_D_LIM]
    x, y, psi, vx, vy, r = s[K.S_X], s[K.S_Y], s[K.S_PSI], s[K.S_VX], s[K.S_VY], s[K.S_R]
    cos_p, sin_p = ca.cos(psi), ca.sin(psi)
    t = _tyres(ca, p, patches, s, cos_p, sin_p)
    fx, fy, mz = _body_forces(ca, p, t, vx, vy, s[K.S_DR], sin_p, cos_p)

    ax, ay = fx / m, fy / m
    vx = vx + (ax + vy * r) * dt
    vy = vy + (ay - vx * r) * dt  # the new vx, as the kernel's in-place update has it
    r = r + mz / iz * dt
    psi = psi + r * dt
    x = x + (vx * cos_p - vy * sin_p) * dt
    y = y + (vx * sin_p + vy * cos_p) * dt
    dist = s[K.S_DIST] + ca.sqrt(vx * vx + vy * vy) * dt

    r_n, r_m, j_n, j_m, f_n, f_m, k_n, k_m = (p[K.P_RN], p[K.P_RM], p[K.P_JN], p[K.P_JM], p[K.P_FN], p[K.P_FM],
                                              p[K.P_K_N], p[K.P_K_M])  # fmt: skip
    tb_l, tb_r = s[K.S_TB_L], s[K.S_TB_R]
    w_n = _wheel(ca, dt, s[K.S_WN], r_n, j_n, f_n, k_n, t["fb_n"], t["fz_n"], t["vd_n"], 0.0)
    w_l = _wheel(ca, dt, s[K.S_WL], r_m, j_m, f_m, k_m, t["fb_l"], t["fz_l"], t["vd_l"], tb_l)
    w_r = _wheel(ca, dt, s[K.S_WR], r_m, j_m, f_m, k_m, t["fb_r"], t["fz_r"], t["vd_r"], tb_r)
    dr, dr_rate, dr_int = _rudder(ca, p, ca.fmin(ca.fmax(u[0], -d_lim), d_lim), s[K.S_DR], s[K.S_DR_RATE], s[K.S_DR_INT])
    tb_l, tb_r = _brakes(ca, p, u, tb_l, tb_r)

    out = [None] * K.N_STATE
    out[K.S_X], out[K.S_Y], out[K.S_PSI], out[K.S_VX], out[K.S_VY], out[K.S_R] = x, y, psi, vx, vy, r
    out[K.S_WN], out[K.S_WL], out[K.S_WR] = w_n, w_l, w_r
    out[K.S_DR], out[K.S_DR_RATE], out[K.S_DR_INT] = dr, dr_rate, dr_int
    out[K.S_TB_L], out[K.S_TB_R], out[K.S_AX], out[K.S_AY], out[K.S_DIST] = tb_l, tb_r, ax, ay, dist
    return ca.vertcat(*out)


def _tyres(ca, p: list[float], patches: np.ndarray, s, cos_p, sin_p) -> dict:
    """Each wheel's load (fz_*), its braking and side force (fb_*, fs_*) and its forward speed
    floored (vd_*), for n(ose), l(eft) and r(ight), from the state's loads and slips."""
    m, a, b, c, h = p[K.P_M], p[K.P_A], p[K.P_B], p[K.P_C], p[K.P_H]
    wheelbase, weight = a + b, m * p[K.P_G]
    lon_n, lat_n = p[K.P_LON_N:K.P_LON_N + 4], p[K.P_LAT_N:K.P_LAT_N + 4]
    lon_m, lat_m = p[K.P_LON_M:K.P_LON_M + 4], p[K.P_LAT_M:K.P_LAT_M + 4]
    x, y, vx, vy, r, ax, ay = s[K.S_X], s[K.S_Y], s[K.S_VX], s[K.S_VY], s[K.S_R], s[K.S_AX], s[K.S_AY]
    fz_n = ca.fmax((weight * b - m * ax * h) / wheelbase, 0.0)
    fz_main = (weight * a + m * ax * h) / wheelbase
    roll = m * ay * h / (2.0 * c)
    fz_l = ca.fmax(0.5 * fz_main - roll, 0.0)
    fz_r = ca.fmax(0.5 * fz_main + roll, 0.0)
    xm = x - b * cos_p
    mu_l = _mu_at(ca, p, patches, xm - c * sin_p, y - b * sin_p + c * cos_p)
    mu_r = _mu_at(ca, p, patches, xm + c * sin_p, y - b * sin_p - c * cos_p)
    mu_n = _mu_at(ca, p, patches, x + a * cos_p, y + a * sin_p)
    v_min = K.MIN_WHEEL_SPEED_MPS
    vxn, vyn = vx, vy + a * r
    vxl, vyl = vx - c * r, vy - b * r
    vxr = vx + c * r
    vd_n, vd_l, vd_r = ca.fmax(vxn, v_min), ca.fmax(vxl, v_min), ca.fmax(vxr, v_min)
    s_n = (vxn - p[K.P_RN] * s[K.S_WN]) / vd_n
    s_l = (vxl - p[K.P_RM] * s[K.S_WL]) / vd_l
    s_r = (vxr - p[K.P_RM] * s[K.S_WR]) / vd_r
    fb_n, fs_n = _combined(ca, lon_n, lat_n, s_n, ca.atan2(vyn, vd_n), fz_n, mu_n)
    fb_l, fs_l = _combined(ca, lon_m, lat_m, s_l, ca.atan2(vyl, vd_l), fz_l, mu_l)
    fb_r, fs_r = _combined(ca, lon_m, lat_m, s_r, ca.atan2(vyl, vd_r), fz_r, mu_r)
    return {"fz_n": fz_n, "fz_l": fz_l, "fz_r": fz_r, "fb_n": fb_n, "fb_l": fb_l, "fb_r": fb_r,
            "fs_n": fs_n, "fs_l": fs_l, "fs_r": fs_r, "vd_n": vd_n, "vd_l": vd_l, "vd_r": vd_r}  # fmt: skip


def _body_forces(ca, p: list[float], t: dict, vx, vy, dr, sin_p, cos_p):
    """The body's force along and across it and its yaw moment: tyres, drag, rudder, fin."""
    a, b, c = p[K.P_A], p[K.P_B], p[K.P_C]
    drag_k, rud_k, rud_arm = p[K.P_DRAG], p[K.P_RUD], p[K.P_RUD_ARM]
    fin_y, fin_n, wind = p[K.P_FIN_Y], p[K.P_FIN_N], p[K.P_WIND]
    ux, uy = vx - wind * sin_p, vy - wind * cos_p
    q_x = ux * ux
    drag = ca.if_else(ux > 0.0, drag_k * q_x, -drag_k * q_x)
    f_rud = -rud_k * dr * q_x
    fx = -(t["fb_n"] + t["fb_l"] + t["fb_r"]) - drag
    fy = -(t["fs_n"] + t["fs_l"] + t["fs_r"]) + f_rud
    mz = c * (t["fb_l"] - t["fb_r"]) - a * t["fs_n"] + b * (t["fs_l"] + t["fs_r"]) - f_rud * rud_arm
    if fin_y != 0.0:
        beta_air = ca.atan2(uy, ux)
        q = ux * ux + uy * uy
        fy += fin_y * q * beta_air
        mz += fin_n * q * beta_air
    return fx, fy, mz


def _wheel(ca, dt: float, w, radius: float, inertia: float, rolling: float, damping: float, fb, fz, v_d, brake):
    """A wheel's speed after the step (semi-implicit in its damping, never below 0)."""
    return ca.fmax(w + dt * (radius * (fb - rolling * fz) - brake) / inertia / (1.0 + dt * damping * fz / v_d), 0.0)


def _rudder(ca, p: list[float], d_cmd, dr, dr_rate, dr_int):
    """The rudder's PID actuator against its hinge moment, rate- and travel-limited."""
    dt, d_lim = p[K.P_DT], p[K.P_D_LIM]
    kp, ki, kd, t_lim = p[K.P_KP], p[K.P_KI], p[K.P_KD], p[K.P_T_LIM]
    rate_lim, hinge, j_surf = p[K.P_RATE_LIM], p[K.P_HINGE], p[K.P_J_SURF]
    int_lim = t_lim / ki
    err = d_cmd - dr
    dr_int = ca.fmin(ca.fmax(dr_int + err * dt, -int_lim), int_lim)
    torque = ca.fmin(ca.fmax(kp * err + ki * dr_int - kd * dr_rate, -t_lim), t_lim)
    dr_rate = ca.fmin(ca.fmax(dr_rate + (torque - hinge * dr_rate) / j_surf * dt, -rate_lim), rate_lim)
    dr = dr + dr_rate * dt
    beyond = ca.logic_or(dr > d_lim, dr < -d_lim)
    dr_rate = ca.if_else(beyond, 0.0, dr_rate)
    return ca.fmin(ca.fmax(dr, -d_lim), d_lim), dr_rate, dr_int


def _brakes(ca, p: list[float], u, tb_l, tb_r):
    """Each main gear's brake torque after the step: first order to the command, rate-limited."""
    dt, t_max = p[K.P_DT], p[K.P_T_MAX]
    b_gain, b_step = dt / p[K.P_B_TAU], p[K.P_B_RATE] * dt
    tc_l = ca.fmin(ca.fmax(u[1], 0.0), t_max)
    tc_r = ca.fmin(ca.fmax(u[2], 0.0), t_max)
    tb_l = tb_l + ca.fmin(ca.fmax((tc_l - tb_l) * b_gain, -b_step), b_step)
    tb_r = tb_r + ca.fmin(ca.fmax((tc_r - tb_r) * b_gain, -b_step), b_step)
    return tb_l, tb_r


def step_function(p: np.ndarray, patches: np.ndarray):
    """``casadi.Function("plant_step", [s, u], [s_next])`` of one physics step (SX: cheap to
    evaluate and to differentiate, for collocation or multiple shooting)."""
    ca = _ca()
    s = ca.SX.sym("s", K.N_STATE)
    u = ca.SX.sym("u", N_CONTROLS)
    return ca.Function("plant_step", [s, u], [step_expression(p, patches, s, u)], ["s", "u"], ["s_next"])
