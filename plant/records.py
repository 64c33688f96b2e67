"""The plant's named records: its state, inputs, sensors and outputs (SI units in the names).

They are also the layouts of the compiled step's arrays (``plant.kernel``): the state array is
``AircraftState``'s fields in their order, the outputs array ``PlantOutputs``' fields after
``t_s``, ``state`` and ``sensors``; the kernel takes its indices from these fields.
"""

from __future__ import annotations

from dataclasses import dataclass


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


# not frozen, as PlantInputs: built every control period
@dataclass(slots=True)
class Sensors:
    """What the aircraft's sensors read, in the units of the DBC's physical values: the plant's
    own (ideal), and, as ``controllers.types.Measurement``, what a controller gets each period
    (WHEEL_SPEEDS, INERTIAL and RUNWAY_POSITION decoded)."""

    nose_wheel_speed_radps: float
    left_wheel_speed_radps: float
    right_wheel_speed_radps: float
    yaw_rate_radps: float
    longitudinal_accel_mps2: float
    lateral_accel_mps2: float
    lateral_position_m: float  # +y left of the centre line
    heading_rad: float  # +: nose toward +y
    ground_speed_mps: float
    valid: bool = True  # False: the controller node's supervision does not hold these readings VALID


# not frozen, as PlantInputs: built every control period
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
