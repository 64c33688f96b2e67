"""The rig's named values on the DBC's signals, both ways.

This is the one place that knows which dataclass field rides in which signal. Controllers never
see signal names; nodes and the SIL runner go through here. A supplier DBC with other names
plugs in by mapping onto these logical names (the tables below are that mapping).
"""

from __future__ import annotations

import math
from enum import IntEnum

from controllers.types import Command, Fault, Measurement, Mode
from plant.records import PlantInputs, Sensors
from plant.ecu_model import BrakeStatus


class Phase(IntEnum):
    """PLANT_STATUS.Phase; from STOPPED on, the run has ended and every node exits."""

    INIT = 0
    ROLLING = 1
    STOPPED = 2
    OFF_RUNWAY = 3
    OVERRAN_END = 4
    TIME_UP = 5
    ABORTED = 6


END_PHASE = {"stopped": Phase.STOPPED, "off_runway": Phase.OFF_RUNWAY, "overran_end": Phase.OVERRAN_END,
             "max_time": Phase.TIME_UP, "aborted": Phase.ABORTED}  # fmt: skip

SENSOR_MESSAGES = ("WHEEL_SPEEDS", "INERTIAL", "RUNWAY_POSITION")
COMMAND_MESSAGES = ("RUDDER_CMD", "BRAKE_TORQUE_CMD")

# (message, signal, Sensors field)
_SENSOR_SIGNALS = (
    ("WHEEL_SPEEDS", "NoseWheelSpeed", "nose_wheel_speed_radps"),
    ("WHEEL_SPEEDS", "LeftMainWheelSpeed", "left_wheel_speed_radps"),
    ("WHEEL_SPEEDS", "RightMainWheelSpeed", "right_wheel_speed_radps"),
    ("INERTIAL", "YawRate", "yaw_rate_radps"),
    ("INERTIAL", "LongitudinalAccel", "longitudinal_accel_mps2"),
    ("INERTIAL", "LateralAccel", "lateral_accel_mps2"),
    ("RUNWAY_POSITION", "LateralPosition", "lateral_position_m"),
    ("RUNWAY_POSITION", "Heading", "heading_rad"),
    ("RUNWAY_POSITION", "GroundSpeed", "ground_speed_mps"),
)


class SignalRanges:
    """Each signal's range on the wire, to saturate a value rather than fail the strict encoder:
    the DBC's [minimum, maximum] within what the raw field can hold (a supplier DBC may leave a
    limit unset). Every value a node sends goes through ``clamp`` (``hil.nodes.node.Node.send``,
    and ``WireQuantiser`` in SIL): a lateral position past +-32.767 m far off a runway, a yaw
    moment past CTRL_STATUS's range, a NaN in a status value."""

    def __init__(self, db):
        self._ranges = {}
        for msg in db.messages:
            for sig in msg.signals:
                scale, offset = sig.conversion.scale, sig.conversion.offset
                raw_lo = -(1 << (sig.length - 1)) if sig.is_signed else 0
                raw_hi = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
                ends = sorted((raw_lo * scale + offset, raw_hi * scale + offset))
                lo = ends[0] if sig.minimum is None else max(sig.minimum, ends[0])
                hi = ends[1] if sig.maximum is None else min(sig.maximum, ends[1])
                self._ranges[(msg.name, sig.name)] = (lo, hi)

    def clamp(self, message: str, values: dict[str, float]) -> tuple[dict[str, float], list[str]]:
        """(values within range, the signals that were not). A NaN becomes the value of the range
        nearest zero: it says nothing of a side. A value that is no number is left to the codec,
        which names it."""
        out, clipped = {}, []
        for name, v in values.items():
            r = self._ranges.get((message, name))
            if r is not None and isinstance(v, (int, float)) and not r[0] <= v <= r[1]:  # NaN too
                clipped.append(name)
                v = r[0] if v < r[0] else r[1] if v > r[1] else min(max(0.0, r[0]), r[1])
            out[name] = v
        return out, clipped


def sensor_frames(sensors: Sensors) -> dict[str, dict[str, float]]:
    frames: dict[str, dict[str, float]] = {m: {} for m in SENSOR_MESSAGES}
    for msg, sig, field in _SENSOR_SIGNALS:
        frames[msg][sig] = getattr(sensors, field)
    return frames


def measurement_from(frames: dict[str, dict[str, float]], valid: bool = True) -> Measurement:
    kw = {field: float(frames[msg][sig]) for msg, sig, field in _SENSOR_SIGNALS}
    return Measurement(valid=valid, **kw)


def command_frames(cmd: Command) -> dict[str, dict[str, float]]:
    return {
        "RUDDER_CMD": {"RudderAngleCmd": math.degrees(cmd.rudder_cmd_rad)},
        "BRAKE_TORQUE_CMD": {"LeftBrakeTorqueCmd": cmd.brake_left_Nm, "RightBrakeTorqueCmd": cmd.brake_right_Nm},
    }


def ctrl_status(cmd: Command, solve_time_us: float) -> dict[str, float]:
    return {
        "Mode": int(cmd.mode),
        "FaultFlags": int(cmd.faults) & 0xFF,
        "SolveTimeUs": min(max(round(solve_time_us), 0), 65535),
        "YawMomentCmd": cmd.yaw_moment_cmd_Nm,
    }


def command_from(frames: dict[str, dict[str, float]], status: dict[str, float] | None = None) -> Command:
    """What the receiving side knows of a command: the two command frames (and CTRL_STATUS)."""
    st = status or {}
    return Command(
        rudder_cmd_rad=math.radians(frames["RUDDER_CMD"]["RudderAngleCmd"]),
        brake_left_Nm=float(frames["BRAKE_TORQUE_CMD"]["LeftBrakeTorqueCmd"]),
        brake_right_Nm=float(frames["BRAKE_TORQUE_CMD"]["RightBrakeTorqueCmd"]),
        yaw_moment_cmd_Nm=float(st.get("YawMomentCmd", 0.0)),
        mode=Mode(int(st.get("Mode", Mode.ACTIVE))),
        faults=Fault(int(st.get("FaultFlags", 0))),
    )


def plant_inputs(cmd: Command, brake_status: dict[str, float] | None = None) -> PlantInputs:
    """Inputs for the plant: the command, and the ECU's applied torques when it is on the bus."""
    if brake_status is None:
        return PlantInputs(rudder_cmd_rad=cmd.rudder_cmd_rad, brake_cmd_left_Nm=cmd.brake_left_Nm, brake_cmd_right_Nm=cmd.brake_right_Nm)
    return PlantInputs(
        rudder_cmd_rad=cmd.rudder_cmd_rad,
        brake_cmd_left_Nm=cmd.brake_left_Nm,
        brake_cmd_right_Nm=cmd.brake_right_Nm,
        brake_applied_left_Nm=float(brake_status["LeftBrakeTorqueApplied"]),
        brake_applied_right_Nm=float(brake_status["RightBrakeTorqueApplied"]),
    )


def brake_status_frame(st: BrakeStatus) -> dict[str, float]:
    return {
        "LeftBrakeTorqueApplied": st.left_applied_Nm,
        "RightBrakeTorqueApplied": st.right_applied_Nm,
        "AntiskidActiveLeft": int(st.antiskid_left),
        "AntiskidActiveRight": int(st.antiskid_right),
        "Fault": int(st.fault),
    }


class WireQuantiser:
    """The SIL runner's stand-in for the bus: every value the plant and the controller exchange
    is saturated and quantised exactly as encoding and decoding its frame would.

    ``measure`` and ``actuate`` run once a period each in every SIL run, so they take a short
    cut: one precomputed row per signal (range, scale, offset, raw limits), the same arithmetic
    as ``through`` without the frames' dicts. Any value the short cut would not pass as it is
    (NaN, a raw value off its field) goes the long way, so the codec says what is wrong."""

    def __init__(self, codec):
        self.codec = codec
        self.ranges = SignalRanges(codec.db)
        self.saturated = 0
        self._sensor_rows = self._rows([(m, s) for m, s, _ in _SENSOR_SIGNALS], [f for _, _, f in _SENSOR_SIGNALS])
        cmd = [("RUDDER_CMD", "RudderAngleCmd"), ("BRAKE_TORQUE_CMD", "LeftBrakeTorqueCmd"), ("BRAKE_TORQUE_CMD", "RightBrakeTorqueCmd")]
        self._command_rows = self._rows(cmd, ["rudder_cmd_rad", "brake_left_Nm", "brake_right_Nm"])

    def _rows(self, signals, attrs):
        rows = []
        for (msg, sig), attr in zip(signals, attrs, strict=True):
            lo, hi = self.ranges._ranges[(msg, sig)]
            row = next((r for r in self.codec._spec(msg).table if r[0] == sig), None)
            if row is None or row[8] is not None or not (row[3] <= lo and hi <= row[4]):
                return None  # a value table, or a clamp range the codec would refuse: the long way
            _, scale, offset, _, _, raw_lo, raw_hi, identity, _ = row
            rows.append((attr, lo, hi, scale, offset, raw_lo, raw_hi, identity))
        return rows

    @staticmethod
    def _quantised(obj, rows, degrees_first: bool = False):
        """[physical value after the wire] per row, and how many were saturated; None where a
        value needs the codec's own checks."""
        out, clipped = [], 0
        for attr, lo, hi, scale, offset, raw_lo, raw_hi, identity in rows:
            v = getattr(obj, attr)
            if degrees_first and not out:
                v = math.degrees(v)  # RudderAngleCmd is in degrees on the wire
            if v < lo:
                v, clipped = lo, clipped + 1
            elif v > hi:
                v, clipped = hi, clipped + 1
            elif v != v:
                return None, 0
            raw = round((v - offset) / scale)  # cantools' rounding (half to even)
            if raw < raw_lo or raw > raw_hi:
                return None, 0
            out.append(float(raw) if identity else raw * scale + offset)
        return out, clipped

    def through(self, frames: dict[str, dict[str, float]]) -> dict[str, dict[str, float]]:
        out = {}
        for msg, values in frames.items():
            values, clipped = self.ranges.clamp(msg, values)
            self.saturated += len(clipped)
            out[msg] = self.codec.quantise(msg, values)
        return out

    def measure(self, sensors: Sensors) -> Measurement:
        if self._sensor_rows is not None:
            values, clipped = self._quantised(sensors, self._sensor_rows)
            if values is not None:
                self.saturated += clipped
                return Measurement(*values)
        return measurement_from(self.through(sensor_frames(sensors)))

    def actuate(self, cmd: Command) -> PlantInputs:
        if self._command_rows is not None:
            values, clipped = self._quantised(cmd, self._command_rows, degrees_first=True)
            if values is not None:
                self.saturated += clipped
                return PlantInputs(rudder_cmd_rad=math.radians(values[0]), brake_cmd_left_Nm=values[1], brake_cmd_right_Nm=values[2])
        return plant_inputs(command_from(self.through(command_frames(cmd))))
