"""What a controller sees and what it says: named values in SI units, never bytes."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum, IntFlag

from plant.records import Sensors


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
    CONTROLLER_ERROR = 16  # the controller raised or gave a command that is not one (controllers/guard.py): SAFE to the end
    COMMAND_LIMITED = 32  # a command past the aircraft's limits, sent clamped to them (controllers/guard.py); this period only


# One control period's inputs, as the DBC carries them (WHEEL_SPEEDS, INERTIAL, RUNWAY_POSITION):
# the plant's sensor record itself, so that the plant's readings reach a controller without a copy
# or a field-by-field bridge (plant.records.Sensors; ``valid`` is the node's word on them).
Measurement = Sensors


# not frozen, as PlantInputs (plant/aircraft.py): built every control period
@dataclass(slots=True)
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
    # the braking function's own account (not on the bus): the yaw moment the gears give,
    # estimated from the measured slips, and the braking force given up for it
    delivered_yaw_moment_Nm: float = 0.0
    braking_given_up_N: float = 0.0


# not frozen, as PlantInputs (plant/aircraft.py): built every control period
@dataclass(slots=True)
class Diagnostics:
    """What a controller knew when it gave its last command, for review (the recording); never
    on the bus. The plan fields are empty for controllers that do not predict."""

    est_vy_mps: float = 0.0  # the estimator's lateral velocity, yaw rate, position and heading
    est_yaw_rate_radps: float = 0.0
    est_y_m: float = 0.0
    est_heading_rad: float = 0.0
    yaw_moment_disturbance_Nm: float = 0.0  # its disturbance states
    side_force_disturbance_N: float = 0.0
    line_y_m: float = 0.0  # the lateral position the law holds: 0, the centre line (mpc: controllers/lane.py)
    solver_status: str = ""  # the optimiser's own word on its last solve, "" without one
    # sequences (numpy arrays from a predicting controller, read-only), one value per step ahead
    plan_t_s: Sequence[float] = ()  # times ahead of now of the predicted states [s]
    plan_y_m: Sequence[float] = ()  # predicted lateral position at those times
    plan_heading_rad: Sequence[float] = ()
    plan_rudder_rad: Sequence[float] = ()  # the input plan
    plan_yaw_moment_Nm: Sequence[float] = ()
