"""What a controller sees and what it says: named values in SI units, never bytes."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum, IntFlag


class Mode(IntEnum):
    """CTRL_STATUS.Mode on the bus."""

    INIT = 0
    ACTIVE = 1
    SAFE = 2  # inputs stale or invalid: rudder neutral, symmetric braking, Mt* = 0
    FINISHED = 3


class Fault(IntFlag):
    """CTRL_STATUS.FaultFlags on the bus."""

    NONE = 0
    SENSOR_STALE = 1
    SENSOR_INVALID = 2
    SOLVER_FALLBACK = 4  # the optimiser missed its answer; a fallback law gave this command
    BRAKE_STATUS_LOST = 8


@dataclass(frozen=True, slots=True)
class Measurement:
    """One control period's inputs, as the DBC carries them (WHEEL_SPEEDS, INERTIAL,
    RUNWAY_POSITION)."""

    nose_wheel_speed_radps: float
    left_wheel_speed_radps: float
    right_wheel_speed_radps: float
    yaw_rate_radps: float
    longitudinal_accel_mps2: float
    lateral_accel_mps2: float
    lateral_position_m: float  # +y left of the centre line
    heading_rad: float  # +: nose toward +y
    ground_speed_mps: float
    valid: bool = True  # False: the node's supervision does not hold these inputs VALID


@dataclass(frozen=True, slots=True)
class Command:
    """What RUDDER_CMD, BRAKE_TORQUE_CMD and CTRL_STATUS carry."""

    rudder_cmd_rad: float
    brake_left_Nm: float
    brake_right_Nm: float
    yaw_moment_cmd_Nm: float  # Mt*, the additional yaw moment asked of differential braking
    mode: Mode = Mode.ACTIVE
    faults: Fault = Fault.NONE
    target_slip_left: float = 0.0
    target_slip_right: float = 0.0
    estimated_vy_mps: float = 0.0  # the lateral-velocity estimate behind this command
