"""The emulated brake ECU: what stands where the real brake-by-wire ECU stands on the bench.

It tracks the torque commands with the same hydraulics as the plant's internal brakes
(first-order lag, rate limit, torque limit), and runs a slip-based anti-skid: when a main
gear's slip passes ``release_slip`` the ECU scales that gear's torque down quickly, and lets it
back up slowly once the slip is below ``reapply_slip``. The reference speed is the unbraked
nose wheel's, as the controllers use it.

Without a valid command for ``command_timeout_s`` it holds the mean of the last valid command's
two torques on both gears, under the smaller of the two anti-skid scales: symmetric braking
keeps decelerating without yawing the aircraft. It reports CMD_TIMEOUT. ``degraded`` (the
caller's verdict on the aircraft data the ECU needs besides its commands: weight on wheels, air
data...) gives the same symmetric braking on the commands as they come, and DEGRADED: without
knowing the aircraft is on the ground and rolling, an ECU does not trust a differential
command. Without valid wheel speeds the anti-skid holds its scales (slip from stale speeds
would never recover).

A brake whose hydraulics fail (``capacity``, the share of its torque it can still give: a fault
the caller injects) follows its command only up to what is left. The ECU watches each brake as
a brake control unit watches its pressure transducers: against a model of a healthy brake run on
the same commands; a brake more than ``hydraulic_tolerance`` of the maximum torque short of that
model is HYDRAULIC (over CMD_TIMEOUT in the one Fault field; ``command_lost`` keeps the time-out).
It keeps braking what it can: the yaw of a lost brake is the controller's to answer, with the
rudder and the other brake, as a pilot's is (the ECU cannot tell which of the two a law wants).

Pure: time and the inputs are arguments; the node owns the bus and the clock.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from plant.params import AircraftParams


class EcuFault(IntEnum):
    """BRAKE_STATUS.Fault on the bus."""

    NONE = 0
    CMD_TIMEOUT = 1
    CMD_INVALID = 2
    HYDRAULIC = 3
    DEGRADED = 4  # the aircraft data it needs is missing or implausible: symmetric braking only


@dataclass(frozen=True)
class AntiskidParams:
    release_slip: float = 0.20  # beyond the peak on any runway (peak 0.12 at mu 0.9): a skid
    reapply_slip: float = 0.10
    release_rate_per_s: float = 20.0  # torque scale falls to 0 in 50 ms
    reapply_rate_per_s: float = 2.0  # and comes back in 0.5 s
    min_reference_speed_mps: float = 3.0  # below this slip is too coarse to act on


@dataclass(frozen=True, slots=True)
class BrakeStatus:
    left_applied_Nm: float
    right_applied_Nm: float
    antiskid_left: bool
    antiskid_right: bool
    fault: EcuFault
    command_lost: bool = False  # no valid command for the time-out (CMD_TIMEOUT, or under HYDRAULIC)


class BrakeEcu:
    def __init__(
        self, aircraft: AircraftParams, antiskid: AntiskidParams = AntiskidParams(), *,
        command_timeout_s: float = 0.05, inner_dt_s: float = 0.001, hydraulic_tolerance: float = 0.1,
    ):  # fmt: skip
        self.ac = aircraft
        self.antiskid = antiskid
        self.command_timeout_s = command_timeout_s
        self.inner_dt_s = inner_dt_s
        self.hydraulic_tolerance = hydraulic_tolerance
        self.applied = [0.0, 0.0]
        self.healthy = [0.0, 0.0]  # the monitor's model: what each brake would apply were it sound
        self.scale = [1.0, 1.0]  # anti-skid torque scale per gear
        self._last_cmd = (0.0, 0.0)
        self._last_cmd_t: float | None = None

    def step(
        self, t_s: float, dt_s: float, cmd: tuple[float, float] | None,
        wheel_speeds_radps: tuple[float, float, float] | None, capacity: tuple[float, float] = (1.0, 1.0),
        degraded: bool = False,
    ) -> BrakeStatus:  # fmt: skip
        """Advance ``dt_s`` from ``t_s``. ``cmd`` (left, right torque) is None when no valid
        command came this period; ``wheel_speeds_radps`` (nose, left, right) None when they
        are not valid; ``capacity`` each brake's share of its maximum torque its hydraulics can
        still give (1: sound, 0: no pressure); ``degraded`` symmetric braking, as above."""
        fault = EcuFault.NONE
        if cmd is not None:
            self._last_cmd, self._last_cmd_t = cmd, t_s
            target = cmd
        elif self._last_cmd_t is not None and t_s - self._last_cmd_t <= self.command_timeout_s:
            target = self._last_cmd
        else:
            mean = 0.5 * (self._last_cmd[0] + self._last_cmd[1])
            target, fault = (mean, mean), EcuFault.CMD_TIMEOUT
        if degraded and fault == EcuFault.NONE:
            mean = 0.5 * (target[0] + target[1])
            target, fault = (mean, mean), EcuFault.DEGRADED
        if wheel_speeds_radps is not None:
            self._antiskid(dt_s, wheel_speeds_radps)
        active = (self.scale[0] < 1.0, self.scale[1] < 1.0)
        scales = self.scale if fault == EcuFault.NONE else [min(self.scale)] * 2
        t_max = self.ac.main_gear.max_brake_torque_Nm
        n = max(1, round(dt_s / self.inner_dt_s))
        short = False
        for i in (0, 1):
            goal = min(max(target[i], 0.0), t_max) * scales[i]
            sound = capacity[i] >= 1.0 and self.healthy[i] == self.applied[i]
            self.applied[i] = self._track(self.applied[i], min(goal, max(capacity[i], 0.0) * t_max), dt_s, n)
            # a sound brake is its own model (the same arithmetic): tracked twice only once it differs
            self.healthy[i] = self.applied[i] if sound else self._track(self.healthy[i], goal, dt_s, n)
            short = short or self.healthy[i] - self.applied[i] > self.hydraulic_tolerance * t_max
        lost = fault == EcuFault.CMD_TIMEOUT
        return BrakeStatus(self.applied[0], self.applied[1], active[0], active[1], EcuFault.HYDRAULIC if short else fault, lost)

    def _track(self, x: float, goal: float, dt_s: float, n: int) -> float:
        """One brake's torque after ``dt_s`` towards ``goal``: first-order lag, rate limit."""
        hyd = self.ac.brakes
        h = dt_s / n
        step_max = hyd.rate_limit_Nmps * h
        for _ in range(n):
            dx = (goal - x) * h / hyd.time_constant_s
            x += step_max if dx > step_max else (-step_max if dx < -step_max else dx)
        return x

    def _antiskid(self, dt_s: float, w: tuple[float, float, float]) -> None:
        p = self.antiskid
        v_ref = w[0] * self.ac.nose_gear.rolling_radius_m
        if v_ref < p.min_reference_speed_mps:
            self.scale = [1.0, 1.0]
            return
        for i, wheel in ((0, w[1]), (1, w[2])):
            slip = 1.0 - wheel * self.ac.main_gear.rolling_radius_m / v_ref
            if slip > p.release_slip:
                self.scale[i] = max(0.0, self.scale[i] - p.release_rate_per_s * dt_s)
            elif slip < p.reapply_slip:
                self.scale[i] = min(1.0, self.scale[i] + p.reapply_rate_per_s * dt_s)
