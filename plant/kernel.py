"""The plant's physics step, compiled: eq. (1)-(7) and (14) over n physics steps.

``plant.aircraft`` holds the model's documentation and its dataclasses; this module is its hot
loop, on flat float64 arrays so numba can compile it (``plant.jit``). The layouts:

- parameters ``p``: the fields of ``KernelParameters`` (``P_*``), from a ``PlantConfig`` by ``pack_parameters``;
- state ``s``: the fields of ``AircraftState`` in their order (``S_*``, from ``plant.records``);
- inputs ``u``: rudder command, brake commands, external flag and applied torques (``U_*``);
- outputs ``o``: the fields of ``PlantOutputs`` after ``state`` and ``sensors``, in order (``O_*``);
- ``patches``: one row (x_start, x_end, mu_left, mu_right) per stretch of runway.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from plant.flat import flatten, size, slots, wide
from plant.jit import njit
from plant.params import PlantConfig
from plant.records import AircraftState, PlantOutputs
from plant.tyre import combined, curve_numbers

MIN_WHEEL_SPEED_MPS = 0.5  # slip's denominator floor; runs end at 1 m/s

@dataclass(frozen=True)
class KernelParameters:
    """What the compiled step reads of a ``PlantConfig`` (``pack_parameters``), air loads and the
    wheel step's Jacobian folded in once. The field order is the array's (``plant.flat``)."""

    dt_s: float
    mass_kg: float
    yaw_inertia_kgm2: float
    nose_to_cg_m: float  # a
    main_to_cg_m: float  # b
    half_track_m: float  # c
    cg_height_m: float  # h
    gravity_mps2: float
    nose_radius_m: float
    main_radius_m: float
    nose_spin_inertia_kgm2: float
    main_spin_inertia_kgm2: float
    nose_rolling_resistance: float
    main_rolling_resistance: float
    drag_N_per_mps2: float  # 1/2 rho Cd S
    rudder_N_per_rad_mps2: float  # 1/2 rho C_Y,delta S_r
    rudder_arm_m: float
    fin_sideforce_N_per_rad_mps2: float  # 0 without the weathercock model
    fin_yaw_Nm_per_rad_mps2: float
    crosswind_mps: float
    mu_left: float
    mu_right: float
    rudder_limit_rad: float
    rudder_kp_Nm_per_rad: float
    rudder_ki_Nm_per_rad_s: float
    rudder_kd_Nms_per_rad: float
    rudder_torque_limit_Nm: float
    rudder_rate_limit_radps: float
    rudder_hinge_damping_Nms: float
    rudder_surface_inertia_kgm2: float
    max_brake_torque_Nm: float
    brake_time_constant_s: float
    brake_rate_limit_Nmps: float
    nose_jacobian_per_load_speed: float  # the implicit wheel step's Jacobian per (Fz / v)
    main_jacobian_per_load_speed: float
    nose_longitudinal: tuple = wide(4)  # each tyre curve: B, C, E, mu0 (plant.tyre.curve_numbers)
    nose_lateral: tuple = wide(4)
    main_longitudinal: tuple = wide(4)
    main_lateral: tuple = wide(4)


(P_DT, P_M, P_IZ, P_A, P_B, P_C, P_H, P_G, P_RN, P_RM, P_JN, P_JM, P_FN, P_FM, P_DRAG, P_RUD, P_RUD_ARM, P_FIN_Y, P_FIN_N,
 P_WIND, P_MU_L, P_MU_R, P_D_LIM, P_KP, P_KI, P_KD, P_T_LIM, P_RATE_LIM, P_HINGE, P_J_SURF, P_T_MAX, P_B_TAU, P_B_RATE,
 P_K_N, P_K_M, P_LON_N, P_LAT_N, P_LON_M, P_LAT_M) = slots(KernelParameters, *(f.name for f in fields(KernelParameters)))  # fmt: skip

(S_X, S_Y, S_PSI, S_VX, S_VY, S_R, S_WN, S_WL, S_WR, S_DR, S_DR_RATE, S_DR_INT, S_TB_L, S_TB_R, S_AX, S_AY,
 S_DIST) = slots(AircraftState, "x_m", "y_m", "heading_rad", "vx_mps", "vy_mps", "yaw_rate_radps", "nose_wheel_radps",
                 "left_wheel_radps", "right_wheel_radps", "rudder_rad", "rudder_rate_radps", "rudder_error_integral_rad_s",
                 "brake_left_Nm", "brake_right_Nm", "ax_mps2", "ay_mps2", "distance_m")  # fmt: skip
N_STATE = size(AircraftState)

U_RUDDER, U_CMD_L, U_CMD_R, U_EXTERNAL, U_APPLIED_L, U_APPLIED_R = range(6)
N_INPUTS = 6

_OUT_SKIP = 3  # PlantOutputs' t_s, state and sensors are not in the array
(O_SPEED, O_SIDESLIP, O_SLIP_N, O_SLIP_L, O_SLIP_R, O_FZ_N, O_FZ_L, O_FZ_R, O_M_BRAKE, O_M_RUD, O_Y_L, O_Y_R, O_VY_L,
 O_VY_R, O_Y_N, O_FX_N, O_FY_N, O_FX_L, O_FY_L, O_FX_R, O_FY_R, O_ALPHA_N, O_ALPHA_M, O_MU_L,
 O_MU_R) = slots(PlantOutputs, "speed_mps", "sideslip_rad", "slip_nose", "slip_left", "slip_right", "fz_nose_N", "fz_left_N",
                 "fz_right_N", "brake_yaw_moment_Nm", "rudder_yaw_moment_Nm", "left_main_y_m", "right_main_y_m",
                 "left_main_vy_mps", "right_main_vy_mps", "nose_y_m", "fx_nose_N", "fy_nose_N", "fx_left_N", "fy_left_N",
                 "fx_right_N", "fy_right_N", "alpha_nose_rad", "alpha_main_rad", "mu_left_gear", "mu_right_gear",
                 skip=_OUT_SKIP)  # fmt: skip
N_OUTPUTS = size(PlantOutputs, skip=_OUT_SKIP)


def pack_parameters(cfg: PlantConfig) -> np.ndarray:
    """The config as the kernel reads it (``KernelParameters``, flattened)."""
    ac, rw = cfg.aircraft, cfg.runway
    ng, mg, rs, br = ac.nose_gear, ac.main_gear, ac.rudder, ac.brakes
    half_rho = 0.5 * ac.air_density_kgpm3
    return flatten(KernelParameters(
        dt_s=cfg.physics_dt_s, mass_kg=ac.mass_kg, yaw_inertia_kgm2=ac.yaw_inertia_kgm2,
        nose_to_cg_m=ac.nose_to_cg_m, main_to_cg_m=ac.main_to_cg_m, half_track_m=ac.half_track_m, cg_height_m=ac.cg_height_m,
        gravity_mps2=ac.gravity_mps2, nose_radius_m=ng.rolling_radius_m, main_radius_m=mg.rolling_radius_m,
        nose_spin_inertia_kgm2=ng.spin_inertia_kgm2, main_spin_inertia_kgm2=mg.spin_inertia_kgm2,
        nose_rolling_resistance=ng.rolling_resistance, main_rolling_resistance=mg.rolling_resistance,
        drag_N_per_mps2=half_rho * ac.drag_coefficient * ac.wing_area_m2,
        rudder_N_per_rad_mps2=half_rho * ac.rudder_coefficient_per_rad * ac.rudder_area_m2, rudder_arm_m=ac.rudder_arm_m,
        fin_sideforce_N_per_rad_mps2=half_rho * ac.wing_area_m2 * ac.fin_sideforce_per_rad if cfg.weathercock else 0.0,
        fin_yaw_Nm_per_rad_mps2=half_rho * ac.wing_area_m2 * ac.wingspan_m * ac.weathercock_cn_per_rad if cfg.weathercock else 0.0,
        crosswind_mps=cfg.crosswind_mps, mu_left=rw.mu_left, mu_right=rw.mu_right,
        rudder_limit_rad=rs.angle_limit_rad, rudder_kp_Nm_per_rad=rs.kp_Nm_per_rad, rudder_ki_Nm_per_rad_s=rs.ki_Nm_per_rad_s,
        rudder_kd_Nms_per_rad=rs.kd_Nms_per_rad, rudder_torque_limit_Nm=rs.torque_limit_Nm,
        rudder_rate_limit_radps=rs.rate_limit_radps, rudder_hinge_damping_Nms=rs.hinge_damping_Nms,
        rudder_surface_inertia_kgm2=rs.surface_inertia_kgm2, max_brake_torque_Nm=mg.max_brake_torque_Nm,
        brake_time_constant_s=br.time_constant_s, brake_rate_limit_Nmps=br.rate_limit_Nmps,
        nose_jacobian_per_load_speed=ng.rolling_radius_m * ng.rolling_radius_m * ng.longitudinal.stiffness_per_load / ng.spin_inertia_kgm2,
        main_jacobian_per_load_speed=mg.rolling_radius_m * mg.rolling_radius_m * mg.longitudinal.stiffness_per_load / mg.spin_inertia_kgm2,
        nose_longitudinal=curve_numbers(ng.longitudinal), nose_lateral=curve_numbers(ng.lateral),
        main_longitudinal=curve_numbers(mg.longitudinal), main_lateral=curve_numbers(mg.lateral),
    ))  # fmt: skip


def pack_patches(cfg: PlantConfig) -> np.ndarray:
    rows = [(q.x_start_m, q.x_end_m, q.mu_left, q.mu_right) for q in cfg.runway.patches]
    return np.array(rows, dtype=float).reshape(-1, 4)


@njit
def mu_at(p, patches, x, y):
    """Adhesion at runway point (x, y): the patch that covers x, else the runway's halves."""
    left = y >= 0.0
    for i in range(patches.shape[0]):
        if patches[i, 0] <= x < patches[i, 1]:
            return patches[i, 2] if left else patches[i, 3]
    return p[P_MU_L] if left else p[P_MU_R]


@njit
def derive(p, s, o):
    """The outputs that follow from the state alone: speed, sideslip, each gear's lateral
    position and velocity in the runway frame."""
    b, c = p[P_B], p[P_C]
    psi, vx, vy, r = s[S_PSI], s[S_VX], s[S_VY], s[S_R]
    cos_h, sin_h = math.cos(psi), math.sin(psi)
    vy_cg = vx * sin_h + vy * cos_h
    o[O_SPEED] = math.hypot(vx, vy)
    o[O_SIDESLIP] = math.atan2(vy, max(vx, 1e-6))
    # a gear at body (-b, +/-c): its runway-frame y and dy/dt
    o[O_Y_L] = s[S_Y] - b * sin_h + c * cos_h
    o[O_Y_R] = s[S_Y] - b * sin_h - c * cos_h
    o[O_VY_L] = vy_cg + r * (-b * cos_h - c * sin_h)
    o[O_VY_R] = vy_cg + r * (-b * cos_h + c * sin_h)
    o[O_Y_N] = s[S_Y] + p[P_A] * sin_h


@njit
def advance(p, s, u, patches, n, o):
    """``n`` physics steps from state ``s`` (updated in place) under inputs ``u``; ``o`` gets
    the last step's forces, slips and loads and the derived outputs.

    Integration, one physics step dt:
    - vertical loads from the previous step's accelerations (static split plus load transfer);
    - tyre forces from slip and slip angle (``plant.tyre``);
    - body velocities by semi-implicit Euler: the airframe's own time constants are hundreds of
      milliseconds, so a 1 ms step is far inside what Euler resolves;
    - wheel spin, eq. (5), by linearised-implicit Euler. The spin mode is stiff (time constant
      J v / (R^2 K Fz): about 3 ms at 72 m/s, 0.04 ms at 1 m/s), so an explicit step would blow
      up at low speed. The Jacobian is taken at zero slip, the steepest point of the curve: that
      over-damps but never destabilises, and leaves the quasi-static slip unchanged.

    One kernel, on purpose: split into six kernels of its own (loads, adhesion, tyres, air,
    wheel spin, rudder servo, brakes) that numba compiled into it, the same trajectory to the
    bit, it cost 8 % of its time (hil bench's plant us/step, run back to back on one machine,
    before and after, every controller's run: 0.74-0.76 us a step against 0.80-0.83 us).
    """
    dt = p[P_DT]
    m, iz = p[P_M], p[P_IZ]
    a, b, c, h = p[P_A], p[P_B], p[P_C], p[P_H]
    wheelbase = a + b
    weight = m * p[P_G]
    r_n, r_m, j_n, j_m, f_n, f_m = p[P_RN], p[P_RM], p[P_JN], p[P_JM], p[P_FN], p[P_FM]
    lon_n, lat_n, lon_m, lat_m = p[P_LON_N:P_LON_N + 4], p[P_LAT_N:P_LAT_N + 4], p[P_LON_M:P_LON_M + 4], p[P_LAT_M:P_LAT_M + 4]
    k_n, k_m = p[P_K_N], p[P_K_M]
    drag_k, rud_k, rud_arm = p[P_DRAG], p[P_RUD], p[P_RUD_ARM]
    fin_y, fin_n, wind = p[P_FIN_Y], p[P_FIN_N], p[P_WIND]

    d_lim = p[P_D_LIM]
    d_cmd = min(max(u[U_RUDDER], -d_lim), d_lim)
    t_max = p[P_T_MAX]
    external = u[U_EXTERNAL] != 0.0
    if external:
        tb_l = min(max(u[U_APPLIED_L], 0.0), t_max)
        tb_r = min(max(u[U_APPLIED_R], 0.0), t_max)
    else:
        tb_l, tb_r = s[S_TB_L], s[S_TB_R]
    tc_l = min(max(u[U_CMD_L], 0.0), t_max)
    tc_r = min(max(u[U_CMD_R], 0.0), t_max)
    b_gain = dt / p[P_B_TAU]
    b_step = p[P_B_RATE] * dt
    kp, ki, kd, t_lim = p[P_KP], p[P_KI], p[P_KD], p[P_T_LIM]
    rate_lim, hinge, j_surf = p[P_RATE_LIM], p[P_HINGE], p[P_J_SURF]
    int_lim = t_lim / ki

    x, y, psi = s[S_X], s[S_Y], s[S_PSI]
    vx, vy, r = s[S_VX], s[S_VY], s[S_R]
    w_n, w_l, w_r = s[S_WN], s[S_WL], s[S_WR]
    dr, dr_rate, dr_int = s[S_DR], s[S_DR_RATE], s[S_DR_INT]
    ax, ay, dist = s[S_AX], s[S_AY], s[S_DIST]
    v_min = MIN_WHEEL_SPEED_MPS
    # defined before the loop so that n = 0 leaves them as numbers
    s_n = s_l = s_r = fz_n = fz_l = fz_r = 0.0
    fbn = fsn = fbl = fsl = fbr = fsr = alpha_n = alpha_m = m_rud = 0.0
    mu_l, mu_r = p[P_MU_L], p[P_MU_R]

    for _ in range(n):
        cos_p, sin_p = math.cos(psi), math.sin(psi)
        # vertical loads: static split plus transfer from the last step's accelerations
        fz_n = max((weight * b - m * ax * h) / wheelbase, 0.0)
        fz_main = (weight * a + m * ax * h) / wheelbase
        roll = m * ay * h / (2.0 * c)
        fz_l = max(0.5 * fz_main - roll, 0.0)
        fz_r = max(0.5 * fz_main + roll, 0.0)
        # adhesion under each gear: it is where the gear is that counts
        y_l = y - b * sin_p + c * cos_p
        y_r = y - b * sin_p - c * cos_p
        xm = x - b * cos_p
        mu_l = mu_at(p, patches, xm - c * sin_p, y_l)
        mu_r = mu_at(p, patches, xm + c * sin_p, y_r)
        mu_n = mu_at(p, patches, x + a * cos_p, y + a * sin_p)

        # wheel-centre velocities in the body frame, eq. (6)-(7) with no nose-wheel steering
        vxn, vyn = vx, vy + a * r
        vxl, vyl = vx - c * r, vy - b * r
        vxr = vx + c * r
        vxn_d = vxn if vxn > v_min else v_min
        vxl_d = vxl if vxl > v_min else v_min
        vxr_d = vxr if vxr > v_min else v_min
        s_n = (vxn - r_n * w_n) / vxn_d
        s_l = (vxl - r_m * w_l) / vxl_d
        s_r = (vxr - r_m * w_r) / vxr_d
        alpha_n = math.atan2(vyn, vxn_d)
        alpha_m = math.atan2(vyl, vxl_d)
        fbn, fsn = combined(lon_n[0], lon_n[1], lon_n[2], lon_n[3], lat_n[0], lat_n[1], lat_n[2], lat_n[3], s_n, alpha_n, fz_n, mu_n)
        fbl, fsl = combined(lon_m[0], lon_m[1], lon_m[2], lon_m[3], lat_m[0], lat_m[1], lat_m[2], lat_m[3], s_l, alpha_m, fz_l, mu_l)
        fbr, fsr = combined(lon_m[0], lon_m[1], lon_m[2], lon_m[3], lat_m[0], lat_m[1], lat_m[2], lat_m[3], s_r,
                            math.atan2(vyl, vxr_d), fz_r, mu_r)  # fmt: skip

        # aerodynamics, eq. (14), on the air-relative velocity (equal to eq. 14 without wind)
        ux = vx - wind * sin_p
        uy = vy - wind * cos_p
        q_x = ux * ux
        drag = drag_k * q_x if ux > 0.0 else -drag_k * q_x
        f_rud = -rud_k * dr * q_x
        m_rud = -f_rud * rud_arm
        fx = -(fbn + fbl + fbr) - drag
        fy = -(fsn + fsl + fsr) + f_rud
        mz = c * (fbl - fbr) - a * fsn + b * (fsl + fsr) + m_rud
        if fin_y != 0.0:
            beta_air = math.atan2(uy, ux)
            q = ux * ux + uy * uy
            fy += fin_y * q * beta_air
            mz += fin_n * q * beta_air

        ax = fx / m
        ay = fy / m
        vx += (ax + vy * r) * dt
        vy += (ay - vx * r) * dt
        r += mz / iz * dt
        psi += r * dt
        x += (vx * cos_p - vy * sin_p) * dt
        y += (vx * sin_p + vy * cos_p) * dt
        dist += math.sqrt(vx * vx + vy * vy) * dt

        # wheel spin, eq. (5), linearised-implicit
        w_n = max(w_n + dt * (r_n * (fbn - f_n * fz_n)) / j_n / (1.0 + dt * k_n * fz_n / vxn_d), 0.0)
        w_l = max(w_l + dt * (r_m * (fbl - f_m * fz_l) - tb_l) / j_m / (1.0 + dt * k_m * fz_l / vxl_d), 0.0)
        w_r = max(w_r + dt * (r_m * (fbr - f_m * fz_r) - tb_r) / j_m / (1.0 + dt * k_m * fz_r / vxr_d), 0.0)

        # rudder servo, Fig. 4(a): PID on angle, torque into the surface
        err = d_cmd - dr
        dr_int = min(max(dr_int + err * dt, -int_lim), int_lim)
        torque = min(max(kp * err + ki * dr_int - kd * dr_rate, -t_lim), t_lim)
        dr_rate = min(max(dr_rate + (torque - hinge * dr_rate) / j_surf * dt, -rate_lim), rate_lim)
        dr += dr_rate * dt
        if dr > d_lim:
            dr, dr_rate = d_lim, 0.0
        elif dr < -d_lim:
            dr, dr_rate = -d_lim, 0.0

        # brake hydraulics, Fig. 4(b): first-order lag, rate-limited
        if not external:
            tb_l += min(max((tc_l - tb_l) * b_gain, -b_step), b_step)
            tb_r += min(max((tc_r - tb_r) * b_gain, -b_step), b_step)

    s[S_X], s[S_Y], s[S_PSI] = x, y, psi
    s[S_VX], s[S_VY], s[S_R] = vx, vy, r
    s[S_WN], s[S_WL], s[S_WR] = w_n, w_l, w_r
    s[S_DR], s[S_DR_RATE], s[S_DR_INT] = dr, dr_rate, dr_int
    s[S_TB_L], s[S_TB_R] = tb_l, tb_r
    s[S_AX], s[S_AY], s[S_DIST] = ax, ay, dist
    if n > 0:
        o[O_SLIP_N], o[O_SLIP_L], o[O_SLIP_R] = s_n, s_l, s_r
        o[O_FZ_N], o[O_FZ_L], o[O_FZ_R] = fz_n, fz_l, fz_r
        o[O_M_BRAKE], o[O_M_RUD] = c * (fbl - fbr), m_rud
        o[O_FX_N], o[O_FY_N], o[O_FX_L], o[O_FY_L], o[O_FX_R], o[O_FY_R] = fbn, fsn, fbl, fsl, fbr, fsr
        o[O_ALPHA_N], o[O_ALPHA_M], o[O_MU_L], o[O_MU_R] = alpha_n, alpha_m, mu_l, mu_r
    derive(p, s, o)
