"""The aircraft on the runway: eq. (1)-(7) and (14) of Dai et al. 2019, plus actuators.

Frames: runway frame x along the runway, y to the left, heading psi counter-clockwise seen from
above; body frame x forward, y to the left (ISO 8855). Eq. (4)'s c(-Fx_rl + Fx_rr) fixes this:
the left main gear sits at +c.

The physics step itself, and how it integrates, is ``plant.kernel.advance`` (compiled); this
module holds the named states, inputs and outputs around it.
"""

from __future__ import annotations

from dataclasses import astuple, dataclass

import numpy as np

from plant import kernel as K
from plant.params import PlantConfig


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


# not frozen: a frozen dataclass's __init__ sets each field through object.__setattr__ (1 us for
# ten fields), and these records are built every control period; nothing mutates them
@dataclass(slots=True)
class PlantInputs:
    """Commands that reach the aircraft. ``brake_applied_*`` given: an external brake ECU's
    reported torques are applied as they are; ``None``: the plant's own hydraulics track
    ``brake_cmd_*``."""

    rudder_cmd_rad: float = 0.0
    brake_cmd_left_Nm: float = 0.0
    brake_cmd_right_Nm: float = 0.0
    brake_applied_left_Nm: float | None = None
    brake_applied_right_Nm: float | None = None


# not frozen, as PlantInputs (plant/aircraft.py): built every control period
@dataclass(slots=True)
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


# not frozen, as PlantInputs (plant/aircraft.py): built every control period
@dataclass(slots=True)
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
        initial = AircraftState(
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
        self._p = K.pack_parameters(config)
        self._patches = K.pack_patches(config)
        self._s = np.array(astuple(initial), dtype=float)
        self._u = np.zeros(K.N_INPUTS)
        self._o = np.zeros(K.N_OUTPUTS)
        fz_n, fz_main = ac.static_loads_N()
        self._o[[K.O_FZ_N, K.O_FZ_L, K.O_FZ_R, K.O_MU_L, K.O_MU_R]] = fz_n, fz_main, fz_main, config.runway.mu_left, config.runway.mu_right
        K.derive(self._p, self._s, self._o)

    @property
    def state(self) -> AircraftState:
        """A copy of the state now."""
        return AircraftState(*self._s.tolist())

    # ------------------------------------------------------------------ public
    def step(self, t_s: float, inputs: PlantInputs) -> PlantOutputs:
        """Advance from ``t_s`` by ``steps_per_call`` physics steps; return the outputs at the end."""
        u = self._u
        u[0], u[1], u[2] = inputs.rudder_cmd_rad, inputs.brake_cmd_left_Nm, inputs.brake_cmd_right_Nm
        if inputs.brake_applied_left_Nm is None:
            u[3] = 0.0
        else:
            u[3], u[4], u[5] = 1.0, inputs.brake_applied_left_Nm, inputs.brake_applied_right_Nm
        K.advance(self._p, self._s, u, self._patches, self.steps_per_call, self._o)
        return self.outputs(t_s + self.steps_per_call * self.config.physics_dt_s)

    def outputs(self, t_s: float) -> PlantOutputs:
        s = self._s.tolist()
        state = AircraftState(*s)
        # the sensors read the state directly (ideal sensors): wheels, yaw rate, accelerations,
        # lateral position, heading, and the ground speed of the outputs
        o = self._o.tolist()
        sensors = Sensors(s[K.S_WN], s[K.S_WL], s[K.S_WR], s[K.S_R], s[K.S_AX], s[K.S_AY], s[K.S_Y], s[K.S_PSI], o[K.O_SPEED])
        return PlantOutputs(t_s, state, sensors, *o)
