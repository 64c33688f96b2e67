"""The emulated brake ECU: what stands where the real brake-by-wire ECU stands on the bench.

It tracks the torque commands with the same hydraulics as the plant's internal brakes
(first-order lag, rate limit, torque limit), and runs a slip-based anti-skid: when a main
gear's slip passes ``release_slip`` the ECU scales that gear's torque down quickly, and lets it
back up slowly once the slip is below ``reapply_slip``. The reference speed is the unbraked
nose wheel's, as the controllers use it.

Without a valid command for ``command_timeout_s`` it holds the mean of the last valid command's
two torques on both gears, under the smaller of the two anti-skid scales: symmetric braking
keeps decelerating without yawing the aircraft. It reports CMD_TIMEOUT. Without valid wheel
speeds the anti-skid holds its scales (slip from stale speeds would never recover).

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


class BrakeEcu:
    def __init__(
        self, aircraft: AircraftParams, antiskid: AntiskidParams = AntiskidParams(), *,
        command_timeout_s: float = 0.05, inner_dt_s: float = 0.001,
    ):  # fmt: skip
        self.ac = aircraft
        self.antiskid = antiskid
        self.command_timeout_s = command_timeout_s
        self.inner_dt_s = inner_dt_s
        self.applied = [0.0, 0.0]
        self.scale = [1.0, 1.0]  # anti-skid torque scale per gear
        self._last_cmd = (0.0, 0.0)
        self._last_cmd_t: float | None = None

    def step(
        self, t_s: float, dt_s: float, cmd: tuple[float, float] | None,
        wheel_speeds_radps: tuple[float, float, float] | None,
    ) -> BrakeStatus:  # fmt: skip
        """Advance ``dt_s`` from ``t_s``. ``cmd`` (left, right torque) is None when no valid
        command came this period; ``wheel_speeds_radps`` (nose, left, right) None when they
        are not valid."""
        fault = EcuFault.NONE
        if cmd is not None:
            self._last_cmd, self._last_cmd_t = cmd, t_s
            target = cmd
        elif self._last_cmd_t is not None and t_s - self._last_cmd_t <= self.command_timeout_s:
            target = self._last_cmd
        else:
            mean = 0.5 * (self._last_cmd[0] + self._last_cmd[1])
            target, fault = (mean, mean), EcuFault.CMD_TIMEOUT
        if wheel_speeds_radps is not None:
            self._antiskid(dt_s, wheel_speeds_radps)
        active = (self.scale[0] < 1.0, self.scale[1] < 1.0)
        scales = self.scale if fault == EcuFault.NONE else [min(self.scale)] * 2
        t_max = self.ac.main_gear.max_brake_torque_Nm
        hyd = self.ac.brakes
        n = max(1, round(dt_s / self.inner_dt_s))
        h = dt_s / n
        for i in (0, 1):
            goal = min(max(target[i], 0.0), t_max) * scales[i]
            step_max = hyd.rate_limit_Nmps * h
            x = self.applied[i]
            for _ in range(n):
                dx = (goal - x) * h / hyd.time_constant_s
                x += step_max if dx > step_max else (-step_max if dx < -step_max else dx)
            self.applied[i] = x
        return BrakeStatus(self.applied[0], self.applied[1], active[0], active[1], fault)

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
