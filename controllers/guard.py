"""Every controller behind one guard: a step that raises, or a command that is not a finite
number, puts the aircraft in the safe state for the rest of the run, and the guard says when and
why. A finite command past what the aircraft can do (rudder beyond its stop, a brake torque below
zero or above the gear's maximum) is sent clamped to that limit with the fault bit
COMMAND_LIMITED, for that period alone, and counted per command (``limited``): a law that asks
for more than the actuators give is a law at saturation, not a broken one.

The rig runs controllers it did not write (plugins, ``controllers.base``); whatever they do, the
loop around them (SIL, the controller node) must go on and end the run with the failure named,
not die with it. The safe command is the one the nodes already use when their inputs go stale:
rudder neutral, both brakes at the mean of the last good torques (no yaw moment, braking kept),
Mt* = 0, Mode SAFE.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from controllers.types import Command, Diagnostics, Fault, Measurement, Mode

# a command this far past a limit is out of range (a controller that clips to the limit itself
# may land an ulp beyond it)
LIMIT_TOLERANCE = 1e-6


@dataclass(frozen=True)
class ControllerFailure:
    t_s: float  # the step at which it failed
    reason: str  # one line: the exception's last line, or what was wrong with the command


class GuardedController:
    """``inner`` with its failures caught: ``step`` never raises and always returns a finite
    command within the aircraft's limits; ``failure`` is None until the first failure."""

    def __init__(self, inner, rudder_limit_rad: float, max_brake_torque_Nm: float):
        self.inner = inner
        self.name = getattr(inner, "name", type(inner).__name__)
        self._last_left = self._last_right = 0.0
        # (field, low, high, size): what _clamped holds each command to, built once, not every step
        self._bounds = (("rudder_cmd_rad", -rudder_limit_rad, rudder_limit_rad, rudder_limit_rad),
                        ("brake_left_Nm", 0.0, max_brake_torque_Nm, max_brake_torque_Nm),
                        ("brake_right_Nm", 0.0, max_brake_torque_Nm, max_brake_torque_Nm))  # fmt: skip
        self.failure: ControllerFailure | None = None
        self.limited: dict[str, int] = {}  # command field -> periods it was sent clamped to the aircraft's limit
        self._t_s = 0.0  # the last step's time, for a failure of diagnostics()

    def step(self, t_s: float, meas: Measurement) -> Command:
        self._t_s = t_s
        if self.failure is None:
            try:
                cmd = _as_command(self.inner.step(t_s, meas))
                problem = self._problem(cmd)
                if problem is None:
                    cmd = self._clamped(cmd)
            except Exception as exc:  # noqa: BLE001 - a plugin may raise anything; the run goes on safe
                cmd, problem = None, last_line(exc)
            if problem is None:
                self._last_left, self._last_right = cmd.brake_left_Nm, cmd.brake_right_Nm
                return cmd
            self.failure = ControllerFailure(t_s, problem)
        mean = 0.5 * (self._last_left + self._last_right)
        return Command(rudder_cmd_rad=0.0, brake_left_Nm=mean, brake_right_Nm=mean, yaw_moment_cmd_Nm=0.0, mode=Mode.SAFE,
                       faults=Fault.CONTROLLER_ERROR)  # fmt: skip

    def report(self) -> dict:
        """What a run's files say of it: ``controller_error`` ("" while it runs),
        ``controller_failed_at_s`` (None) and ``commands_limited`` (field -> periods clamped)."""
        f = self.failure
        limited = dict(sorted(self.limited.items()))
        if f is None:
            return {"controller_error": "", "controller_failed_at_s": None, "commands_limited": limited}
        return {"controller_error": f"controller {self.name} at t = {f.t_s:.2f} s: {f.reason}", "controller_failed_at_s": f.t_s,
                "commands_limited": limited}  # fmt: skip

    def diagnostics(self) -> Diagnostics | None:
        """The inner controller's (None if it has none); once it failed, empty ones."""
        diagnose = getattr(self.inner, "diagnostics", None)
        if diagnose is None:
            return None
        if self.failure is None:
            try:
                got = diagnose()
                if isinstance(got, Diagnostics):
                    return got
                problem = f"diagnostics() returned {type(got).__name__}, expected controllers.types.Diagnostics"
            except Exception as exc:  # noqa: BLE001
                problem = f"diagnostics(): {last_line(exc)}"
            self.failure = ControllerFailure(self._t_s, problem)
        return Diagnostics()

    def _problem(self, cmd) -> str | None:
        if not isinstance(cmd, Command):
            return f"step() returned {type(cmd).__name__}, expected a controllers.types.Command (or an object with its {', '.join(_NUMBERS)})"
        for field in _NUMBERS:
            v = getattr(cmd, field)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                return f"step() returned {field} = {v!r}, expected a finite number"
        return None

    def _clamped(self, cmd: Command) -> Command:
        """``cmd`` within the aircraft's limits, flagged and counted where it was not; a command
        within ``LIMIT_TOLERANCE`` of a limit is clamped silently (an ulp past it is not a request)."""
        changed = {}
        for field, lo, hi, size in self._bounds:
            v = getattr(cmd, field)
            if lo <= v <= hi:
                continue
            changed[field] = lo if v < lo else hi
            if v < lo - size * LIMIT_TOLERANCE or v > hi + size * LIMIT_TOLERANCE:
                self.limited[field] = self.limited.get(field, 0) + 1
                changed["faults"] = Fault(cmd.faults | Fault.COMMAND_LIMITED)
        return dataclasses.replace(cmd, **changed) if changed else cmd


def _as_command(got):
    """A ``Command``, or any object with its four numbers (a law written without this project,
    e.g. examples/outside-controller) made into one; anything else as it came."""
    if isinstance(got, Command) or not all(hasattr(got, f) for f in _NUMBERS):
        return got
    return Command(**{f: getattr(got, f) for f in _NUMBERS})


_NUMBERS = ("rudder_cmd_rad", "brake_left_Nm", "brake_right_Nm", "yaw_moment_cmd_Nm")


def last_line(exc: BaseException) -> str:
    """An exception in one line: its type and the last line of its message."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[-1]}" if text else type(exc).__name__
