"""The aircraft on the runway: eq. (1)-(7) and (14) of Dai et al. 2019, plus actuators.

Frames: runway frame x along the runway, y to the left, heading psi counter-clockwise seen from
above; body frame x forward, y to the left (ISO 8855). Eq. (4)'s c(-Fx_rl + Fx_rr) fixes this:
the left main gear sits at +c.

Integration, one physics step dt:
- vertical loads from the previous step's accelerations (static split plus load transfer);
- tyre forces from slip and slip angle (``plant.tyre``);
- body velocities by semi-implicit Euler: the airframe's own time constants are hundreds of
  milliseconds, so a 1 ms step is far inside what Euler resolves;
- wheel spin, eq. (5), by linearised-implicit Euler. The spin mode is stiff (time constant
  J v / (R^2 K Fz): about 3 ms at 72 m/s, 0.04 ms at 1 m/s), so an explicit step would blow up
  at low speed. The Jacobian is taken at zero slip, the steepest point of the curve: that
  over-damps but never destabilises, and leaves the quasi-static slip unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from plant.params import PlantConfig
from plant.tyre import combined_forces

_MIN_WHEEL_SPEED_MPS = 0.5  # slip's denominator floor; runs end at 1 m/s


@dataclass(slots=True)
class AircraftState:
    x_m: float
    y_m: float
    heading_rad: float
    vx_mps: float  # body frame
    vy_mps: float
    yaw_rate_radps: float
    nose_wheel_radps: float
    left_wheel_radps: float
    right_wheel_radps: float
    rudder_rad: float
    rudder_rate_radps: float
    rudder_error_integral_rad_s: float
    brake_left_Nm: float  # torque applied by the left main gear brakes
    brake_right_Nm: float
    ax_mps2: float  # body-frame acceleration of the last step (load transfer, IMU)
    ay_mps2: float
    distance_m: float  # path length rolled


@dataclass(frozen=True, slots=True)
class PlantInputs:
    """Commands that reach the aircraft. ``brake_applied_*`` given: an external brake ECU's
    reported torques are applied as they are; ``None``: the plant's own hydraulics track
    ``brake_cmd_*``."""

    rudder_cmd_rad: float = 0.0
    brake_cmd_left_Nm: float = 0.0
    brake_cmd_right_Nm: float = 0.0
    brake_applied_left_Nm: float | None = None
    brake_applied_right_Nm: float | None = None


@dataclass(frozen=True, slots=True)
class Sensors:
    """What the aircraft's sensors read; ideal sensors, in the units of the DBC's physical values."""

    nose_wheel_speed_radps: float
    left_wheel_speed_radps: float
    right_wheel_speed_radps: float
    yaw_rate_radps: float
    longitudinal_accel_mps2: float
    lateral_accel_mps2: float
    lateral_position_m: float
    heading_rad: float
    ground_speed_mps: float


@dataclass(frozen=True, slots=True)
class PlantOutputs:
    """True state after a step, sensor readings and the forces behind them."""

    t_s: float
    state: AircraftState
    sensors: Sensors
    speed_mps: float
    sideslip_rad: float
    slip_nose: float
    slip_left: float
    slip_right: float
    fz_nose_N: float
    fz_left_N: float
    fz_right_N: float
    brake_yaw_moment_Nm: float  # yaw moment of the main gears' longitudinal forces
    rudder_yaw_moment_Nm: float
    left_main_y_m: float  # runway-frame lateral position of each main gear
    right_main_y_m: float
    left_main_vy_mps: float  # and its lateral velocity in the runway frame
    right_main_vy_mps: float
    nose_y_m: float = 0.0  # runway-frame lateral position of the nose gear
    # tyre forces of the last physics step, body frame, as eq. (4) takes them: braking force
    # (positive retards) and side force (positive pushes the wheel toward -y body)
    fx_nose_N: float = 0.0
    fy_nose_N: float = 0.0
    fx_left_N: float = 0.0
    fy_left_N: float = 0.0
    fx_right_N: float = 0.0
    fy_right_N: float = 0.0
    alpha_nose_rad: float = 0.0  # slip angles, atan(vy_wheel / vx_wheel)
    alpha_main_rad: float = 0.0  # the two main gears share one (both sit at x = -b)
    mu_left_gear: float = 0.0  # adhesion under each main gear
    mu_right_gear: float = 0.0


class AircraftPlant:
    """The aircraft-on-ground plant. ``step(t, inputs)`` advances one control period."""

    def __init__(self, config: PlantConfig, steps_per_call: int = 1):
        self.config = config
        self.steps_per_call = int(steps_per_call)
        ac = config.aircraft
        v0 = config.initial_speed_mps
        self.state = AircraftState(
            x_m=0.0,
            y_m=config.initial_lateral_m,
            heading_rad=config.initial_heading_rad,
            vx_mps=v0,
            vy_mps=0.0,
            yaw_rate_radps=0.0,
            nose_wheel_radps=v0 / ac.nose_gear.rolling_radius_m,  # spun up at touchdown
            left_wheel_radps=v0 / ac.main_gear.rolling_radius_m,
            right_wheel_radps=v0 / ac.main_gear.rolling_radius_m,
            rudder_rad=0.0,
            rudder_rate_radps=0.0,
            rudder_error_integral_rad_s=0.0,
            brake_left_Nm=0.0,
            brake_right_Nm=0.0,
            ax_mps2=0.0,
            ay_mps2=0.0,
            distance_m=0.0,
        )
        self._last: tuple = (0.0, 0.0, 0.0, *ac.static_loads_N(), ac.static_loads_N()[1], 0.0, 0.0)
        self._forces: tuple = (0.0,) * 8 + (config.runway.mu_left, config.runway.mu_right)

    # ------------------------------------------------------------------ public
    def step(self, t_s: float, inputs: PlantInputs) -> PlantOutputs:
        """Advance from ``t_s`` by ``steps_per_call`` physics steps; return the outputs at the end."""
        self._advance(inputs, self.steps_per_call)
        return self.outputs(t_s + self.steps_per_call * self.config.physics_dt_s)

    def outputs(self, t_s: float) -> PlantOutputs:
        s = self.state
        ac = self.config.aircraft
        slip_n, slip_l, slip_r, fz_n, fz_l, fz_r, m_brake, m_rudder = self._last
        f = self._forces
        cos_h, sin_h = math.cos(s.heading_rad), math.sin(s.heading_rad)
        b, c = ac.main_to_cg_m, ac.half_track_m
        r = s.yaw_rate_radps
        vy_cg = s.vx_mps * sin_h + s.vy_mps * cos_h
        speed = math.hypot(s.vx_mps, s.vy_mps)
        sensors = Sensors(
            nose_wheel_speed_radps=s.nose_wheel_radps,
            left_wheel_speed_radps=s.left_wheel_radps,
            right_wheel_speed_radps=s.right_wheel_radps,
            yaw_rate_radps=r,
            longitudinal_accel_mps2=s.ax_mps2,
            lateral_accel_mps2=s.ay_mps2,
            lateral_position_m=s.y_m,
            heading_rad=s.heading_rad,
            ground_speed_mps=speed,
        )
        # a gear at body (-b, +/-c): its runway-frame y and dy/dt
        y_l = s.y_m - b * sin_h + c * cos_h
        y_r = s.y_m - b * sin_h - c * cos_h
        dyl = vy_cg + r * (-b * cos_h - c * sin_h)
        dyr = vy_cg + r * (-b * cos_h + c * sin_h)
        return PlantOutputs(
            t_s=t_s,
            state=replace(s),
            sensors=sensors,
            speed_mps=speed,
            sideslip_rad=math.atan2(s.vy_mps, max(s.vx_mps, 1e-6)),
            slip_nose=slip_n,
            slip_left=slip_l,
            slip_right=slip_r,
            fz_nose_N=fz_n,
            fz_left_N=fz_l,
            fz_right_N=fz_r,
            brake_yaw_moment_Nm=m_brake,
            rudder_yaw_moment_Nm=m_rudder,
            left_main_y_m=y_l,
            right_main_y_m=y_r,
            left_main_vy_mps=dyl,
            right_main_vy_mps=dyr,
            nose_y_m=s.y_m + ac.nose_to_cg_m * sin_h,
            fx_nose_N=f[0], fy_nose_N=f[1], fx_left_N=f[2], fy_left_N=f[3], fx_right_N=f[4], fy_right_N=f[5],
            alpha_nose_rad=f[6], alpha_main_rad=f[7], mu_left_gear=f[8], mu_right_gear=f[9],
        )  # fmt: skip

    # ------------------------------------------------------------------ the hot loop
    def _advance(self, inputs: PlantInputs, n: int) -> None:
        cfg = self.config
        ac = cfg.aircraft
        rw = cfg.runway
        s = self.state
        dt = cfg.physics_dt_s
        m, iz = ac.mass_kg, ac.yaw_inertia_kgm2
        a, b, c, h = ac.nose_to_cg_m, ac.main_to_cg_m, ac.half_track_m, ac.cg_height_m
        wheelbase = a + b
        weight = m * ac.gravity_mps2
        ng, mg = ac.nose_gear, ac.main_gear
        r_n, r_m = ng.rolling_radius_m, mg.rolling_radius_m
        j_n, j_m = ng.spin_inertia_kgm2, mg.spin_inertia_kgm2
        f_n, f_m = ng.rolling_resistance, mg.rolling_resistance
        lon_n, lat_n, lon_m, lat_m = ng.longitudinal, ng.lateral, mg.longitudinal, mg.lateral
        k_n = r_n * r_n * lon_n.stiffness_per_load / j_n  # implicit-wheel Jacobian per (Fz / v)
        k_m = r_m * r_m * lon_m.stiffness_per_load / j_m
        half_rho = 0.5 * ac.air_density_kgpm3
        drag_k = half_rho * ac.drag_coefficient * ac.wing_area_m2
        rud_k = half_rho * ac.rudder_coefficient_per_rad * ac.rudder_area_m2
        rud_arm = ac.rudder_arm_m
        fin_y = half_rho * ac.wing_area_m2 * ac.fin_sideforce_per_rad if cfg.weathercock else 0.0
        fin_n = half_rho * ac.wing_area_m2 * ac.wingspan_m * ac.weathercock_cn_per_rad if cfg.weathercock else 0.0
        wind = cfg.crosswind_mps
        uniform = not rw.patches
        mu_l0, mu_r0 = rw.mu_left, rw.mu_right

        rs = ac.rudder
        d_lim = rs.angle_limit_rad
        d_cmd = min(max(inputs.rudder_cmd_rad, -d_lim), d_lim)
        br = ac.brakes
        t_max = mg.max_brake_torque_Nm
        external = inputs.brake_applied_left_Nm is not None
        if external:
            tb_l = min(max(inputs.brake_applied_left_Nm, 0.0), t_max)
            tb_r = min(max(inputs.brake_applied_right_Nm, 0.0), t_max)
        else:
            tb_l, tb_r = s.brake_left_Nm, s.brake_right_Nm
        tc_l = min(max(inputs.brake_cmd_left_Nm, 0.0), t_max)
        tc_r = min(max(inputs.brake_cmd_right_Nm, 0.0), t_max)
        b_gain = dt / br.time_constant_s
        b_step = br.rate_limit_Nmps * dt

        x, y, psi = s.x_m, s.y_m, s.heading_rad
        vx, vy, r = s.vx_mps, s.vy_mps, s.yaw_rate_radps
        w_n, w_l, w_r = s.nose_wheel_radps, s.left_wheel_radps, s.right_wheel_radps
        dr, dr_rate, dr_int = s.rudder_rad, s.rudder_rate_radps, s.rudder_error_integral_rad_s
        ax, ay, dist = s.ax_mps2, s.ay_mps2, s.distance_m
        cos, sin, atan2 = math.cos, math.sin, math.atan2
        v_min = _MIN_WHEEL_SPEED_MPS
        int_lim = rs.torque_limit_Nm / rs.ki_Nm_per_rad_s

        for _ in range(n):
            cos_p, sin_p = cos(psi), sin(psi)
            # vertical loads: static split plus transfer from the last step's accelerations
            fz_n = (weight * b - m * ax * h) / wheelbase
            fz_main = (weight * a + m * ax * h) / wheelbase
            roll = m * ay * h / (2.0 * c)
            fz_l = 0.5 * fz_main - roll
            fz_r = 0.5 * fz_main + roll
            if fz_n < 0.0:
                fz_n = 0.0
            if fz_l < 0.0:
                fz_l = 0.0
            if fz_r < 0.0:
                fz_r = 0.0
            # adhesion under each main gear: it is where the gear is that counts
            y_l = y - b * sin_p + c * cos_p
            y_r = y - b * sin_p - c * cos_p
            if uniform:
                mu_l = mu_l0 if y_l >= 0.0 else mu_r0
                mu_r = mu_l0 if y_r >= 0.0 else mu_r0
                mu_n = mu_l0 if y + a * sin_p >= 0.0 else mu_r0
            else:
                xm = x - b * cos_p
                mu_l = rw.mu_at(xm - c * sin_p, y_l)
                mu_r = rw.mu_at(xm + c * sin_p, y_r)
                mu_n = rw.mu_at(x + a * cos_p, y + a * sin_p)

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
            alpha_n = atan2(vyn, vxn_d)
            fbn, fsn = combined_forces(lon_n, lat_n, s_n, alpha_n, fz_n, mu_n)
            fbl, fsl = combined_forces(lon_m, lat_m, s_l, atan2(vyl, vxl_d), fz_l, mu_l)
            fbr, fsr = combined_forces(lon_m, lat_m, s_r, atan2(vyl, vxr_d), fz_r, mu_r)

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
            if fin_y:
                beta_air = atan2(uy, ux)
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
            w_n += dt * (r_n * (fbn - f_n * fz_n)) / j_n / (1.0 + dt * k_n * fz_n / vxn_d)
            w_l += dt * (r_m * (fbl - f_m * fz_l) - tb_l) / j_m / (1.0 + dt * k_m * fz_l / vxl_d)
            w_r += dt * (r_m * (fbr - f_m * fz_r) - tb_r) / j_m / (1.0 + dt * k_m * fz_r / vxr_d)
            if w_n < 0.0:
                w_n = 0.0
            if w_l < 0.0:
                w_l = 0.0
            if w_r < 0.0:
                w_r = 0.0

            # rudder servo, Fig. 4(a): PID on angle, torque into the surface
            err = d_cmd - dr
            dr_int += err * dt
            if dr_int > int_lim:
                dr_int = int_lim
            elif dr_int < -int_lim:
                dr_int = -int_lim
            torque = rs.kp_Nm_per_rad * err + rs.ki_Nm_per_rad_s * dr_int - rs.kd_Nms_per_rad * dr_rate
            if torque > rs.torque_limit_Nm:
                torque = rs.torque_limit_Nm
            elif torque < -rs.torque_limit_Nm:
                torque = -rs.torque_limit_Nm
            dr_rate += (torque - rs.hinge_damping_Nms * dr_rate) / rs.surface_inertia_kgm2 * dt
            if dr_rate > rs.rate_limit_radps:
                dr_rate = rs.rate_limit_radps
            elif dr_rate < -rs.rate_limit_radps:
                dr_rate = -rs.rate_limit_radps
            dr += dr_rate * dt
            if dr > d_lim:
                dr, dr_rate = d_lim, 0.0
            elif dr < -d_lim:
                dr, dr_rate = -d_lim, 0.0

            # brake hydraulics, Fig. 4(b): first-order lag, rate-limited
            if not external:
                dl = (tc_l - tb_l) * b_gain
                drt = (tc_r - tb_r) * b_gain
                tb_l += b_step if dl > b_step else (-b_step if dl < -b_step else dl)
                tb_r += b_step if drt > b_step else (-b_step if drt < -b_step else drt)

        s.x_m, s.y_m, s.heading_rad = x, y, psi
        s.vx_mps, s.vy_mps, s.yaw_rate_radps = vx, vy, r
        s.nose_wheel_radps, s.left_wheel_radps, s.right_wheel_radps = w_n, w_l, w_r
        s.rudder_rad, s.rudder_rate_radps, s.rudder_error_integral_rad_s = dr, dr_rate, dr_int
        s.brake_left_Nm, s.brake_right_Nm = tb_l, tb_r
        s.ax_mps2, s.ay_mps2, s.distance_m = ax, ay, dist
        self._last = (s_n, s_l, s_r, fz_n, fz_l, fz_r, c * (fbl - fbr), m_rud)
        self._forces = (fbn, fsn, fbl, fsl, fbr, fsr, alpha_n, atan2(vyl, vxl_d), mu_l, mu_r)
