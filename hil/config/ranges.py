"""What the rig puts in each signal must fit the DBC's range: checked before anything runs.

The strict encoder (``hil.bus.codec``) rejects a value outside a signal's [minimum, maximum],
which on a bus means a node dying on its first frame with an encode error, long after start-up
and far from the DBC line at fault. A DBC can be self-consistent and still too narrow for the
rig: a BRAKE_TORQUE_CMD that stops at 60 kN m while the aircraft's brakes give 90 kN m. Each
``Need`` says which values the rig sends in a signal and why; ``check_needs`` compares them with
the DBC and names the file, the message, the signal, its range and the value needed.

- ``FIXED_NEEDS`` come from the rig's own codes (phases, modes, fault flags, counts the nodes
  clip to a maximum); the codec checks them when it is built.
- ``scenario_needs`` come from the physics of one scenario (the aircraft's brake torque and
  rudder limit, the runway's half-width, the start speed); ``check_ranges`` checks them where
  scenario and codec meet (``hil sil``, ``hil run`` and the node commands, before any process
  or loop starts).

Every value a node sends saturates at its DBC range and is counted (``hil.nodes.node.Node.send``,
docs/bus.md), so none crashes a node; sensors and commands are still checked against what the
scenario needs, because a lateral position or a wheel speed stuck at a bound inside the runway,
or a brake torque the DBC cannot carry to the gear's maximum, would run without any error and
wrongly. Status and diagnostic values (CTRL_STATUS's yaw moment Mt*) have no such need: a
controller may ask for any Mt*, and a saturated one is counted, not refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controllers.types import Fault, Mode
from hil.bus.signals import Phase
from hil.errors import ConfigError, Said
from plant.ecu_model import EcuFault

OVERRUN_COUNT_MAX = 65535  # the plant sends min(overruns, 65535) (hil.nodes.plant_node)
SOLVE_TIME_US_MAX = 65535  # ctrl_status clips the solve time there (hil.bus.signals)


@dataclass(frozen=True)
class Need:
    """The rig sends values in [low, high] (the signal's DBC unit) in ``message.signal``."""

    message: str
    signal: str
    low: float
    high: float
    why: str


FIXED_NEEDS: tuple[Need, ...] = (
    Need("PLANT_STATUS", "Phase", 0, max(Phase), f"every run phase, {Phase(0).name}..{Phase(max(Phase)).name}"),
    Need("PLANT_STATUS", "OnRunway", 0, 1, "a flag"),
    Need("PLANT_STATUS", "CommandTimeout", 0, 3, "bit 0 the rudder path, bit 1 the brake path timed out"),
    Need("PLANT_STATUS", "OverrunCount", 0, OVERRUN_COUNT_MAX, "the plant counts deadline misses up to 65535"),
    Need("CTRL_STATUS", "Mode", 0, max(Mode), f"every controller mode, {Mode(0).name}..{Mode(max(Mode)).name}"),
    Need("CTRL_STATUS", "FaultFlags", 0, int(Fault(sum(Fault))), "every fault flag OR-ed"),
    Need("CTRL_STATUS", "SolveTimeUs", 0, SOLVE_TIME_US_MAX, "solve times are clipped to 65535 us"),
    Need("BRAKE_STATUS", "AntiskidActiveLeft", 0, 1, "a flag"),
    Need("BRAKE_STATUS", "AntiskidActiveRight", 0, 1, "a flag"),
    Need("BRAKE_STATUS", "Fault", 0, max(EcuFault), f"every brake ECU fault, {EcuFault(0).name}..{EcuFault(max(EcuFault)).name}"),
)


def scenario_needs(scenario) -> tuple[Need, ...]:
    """What one scenario's physics puts on the bus, each with the scenario key it comes from."""
    src = scenario.source
    p = scenario.plant
    ac = p.aircraft
    torque = ac.main_gear.max_brake_torque_Nm
    rudder_deg = math.degrees(ac.rudder.angle_limit_rad)
    half_width = 0.5 * p.runway.width_m
    speed = p.initial_speed_mps
    heading = abs(p.initial_heading_rad)
    ac_name = f"{src}: aircraft {ac.name}"
    return (
        Need("BRAKE_TORQUE_CMD", "LeftBrakeTorqueCmd", 0.0, torque, f"{ac_name}: the controllers command up to the max brake torque per main gear"),
        Need("BRAKE_TORQUE_CMD", "RightBrakeTorqueCmd", 0.0, torque, f"{ac_name}: the controllers command up to the max brake torque per main gear"),
        Need("BRAKE_STATUS", "LeftBrakeTorqueApplied", 0.0, torque, f"{ac_name}: the brake ECU applies up to the max brake torque per main gear"),
        Need("BRAKE_STATUS", "RightBrakeTorqueApplied", 0.0, torque, f"{ac_name}: the brake ECU applies up to the max brake torque per main gear"),
        Need("RUDDER_CMD", "RudderAngleCmd", -rudder_deg, rudder_deg, f"{ac_name}: the controllers command the rudder to its limit"),
        Need("RUNWAY_POSITION", "LateralPosition", -half_width, half_width, f"{src}: runway.width_m / 2, where the aircraft leaves the runway"),
        Need("RUNWAY_POSITION", "GroundSpeed", 0.0, speed, f"{src}: initial.speed_mps"),
        Need("RUNWAY_POSITION", "Heading", -heading, heading, f"{src}: initial.heading_deg"),
        Need("WHEEL_SPEEDS", "NoseWheelSpeed", 0.0, speed / ac.nose_gear.rolling_radius_m,
             f"{src}: initial.speed_mps over the nose wheel's rolling radius"),
        Need("WHEEL_SPEEDS", "LeftMainWheelSpeed", 0.0, speed / ac.main_gear.rolling_radius_m,
             f"{src}: initial.speed_mps over the main wheels' rolling radius"),
        Need("WHEEL_SPEEDS", "RightMainWheelSpeed", 0.0, speed / ac.main_gear.rolling_radius_m,
             f"{src}: initial.speed_mps over the main wheels' rolling radius"),
        Need("INERTIAL", "LongitudinalAccel", -scenario.target_decel_mps2, 0.0,
             f"{src}: braking.target_decel_mps2, which the braking function trims on"),
        Need("PLANT_STATUS", "SimTime", 0.0, scenario.max_time_s, f"{src}: sim.max_time_s"),
    )  # fmt: skip



def check_needs(codec, needs) -> None:
    """ConfigError for the first need the codec's DBC cannot carry, naming file, message,
    signal, the DBC's range and the range needed."""
    for need in needs:
        try:
            sig = codec.db.get_message_by_name(need.message).get_signal_by_name(need.signal)
        except KeyError:
            continue  # not a rig message or signal: the codec names those when it is built
        # the tolerance the strict encoder applies (cantools, and hil.bus.codec.quantise)
        tol = abs(sig.conversion.scale) * 1e-6
        lo = -math.inf if sig.minimum is None else sig.minimum
        hi = math.inf if sig.maximum is None else sig.maximum
        if need.low >= lo - tol and need.high <= hi + tol:
            continue
        unit = f" {sig.unit}" if sig.unit else ""
        source, key = codec.where(need.message, need.signal)
        short = need.low < lo - tol
        value = need.low if short else need.high
        raise ConfigError(source, key, f"a range reaching {value:g}{unit} ([{need.low:g}, {need.high:g}] needed; {need.why})",
                          Said(f"[{lo:g}|{hi:g}]{unit}"))  # fmt: skip


def check_ranges(codec, scenario) -> None:
    """The DBC's ranges against what ``scenario`` will send: ConfigError naming the DBC file,
    message, signal, its range and the value needed (``scenario_needs``)."""
    check_needs(codec, scenario_needs(scenario))
