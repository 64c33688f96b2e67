"""PD on lateral position and heading, through the rudder and a yaw moment Mt*.

The smallest law that keeps the study's 0.9/0.3 runway: the rudder and Mt* push against the
lateral offset y and the heading psi (and their rates), and the rig's shared braking function
turns the target deceleration and Mt* into the two brake torques. The gains are hand-tuned on
the study's runways (docs/controllers.md, "A worked example"); it knows nothing of the tyres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controllers.base import ControllerContext
from controllers.braking import safe_command
from controllers.none import braking_for
from controllers.types import Command, Measurement


@dataclass(frozen=True)
class PdGains:
    rudder_per_m: float = math.radians(2.0)  # rudder per metre off the centre line
    rudder_per_rad: float = 2.0  # rudder per radian of heading
    rudder_per_radps: float = 1.5  # rudder per rad/s of yaw rate (the heading's rate)
    mt_per_m: float = 4.0e4  # N m of Mt* per metre off
    mt_per_rad: float = 1.5e6  # N m of Mt* per radian of heading
    mt_per_radps: float = 1.0e6


class PdLaw:
    name = "template-pd"

    def __init__(self, ctx: ControllerContext, gains: PdGains = PdGains()):
        self.gains = gains
        self.rudder_limit_rad = ctx.aircraft.rudder.angle_limit_rad
        self.braking = braking_for(ctx)

    def step(self, t_s: float, meas: Measurement) -> Command:
        if not meas.valid:  # the node's supervision does not trust these inputs
            return safe_command(self.braking)
        g = self.gains
        y, psi, r = meas.lateral_position_m, meas.heading_rad, meas.yaw_rate_radps
        # +y is left, +psi nose-left, and a positive rudder or Mt* yaws the nose further left: push against them
        rudder = -(g.rudder_per_m * y + g.rudder_per_rad * psi + g.rudder_per_radps * r)
        rudder = min(max(rudder, -self.rudder_limit_rad), self.rudder_limit_rad)
        mt = -(g.mt_per_m * y + g.mt_per_rad * psi + g.mt_per_radps * r)
        self.braking.observe(meas)
        lo, hi = self.braking.yaw_moment_bounds_Nm(meas.ground_speed_mps)
        mt = min(max(mt, lo), hi)
        b = self.braking.step(t_s, meas, mt)
        return Command(rudder_cmd_rad=rudder, brake_left_Nm=b.left_Nm, brake_right_Nm=b.right_Nm, yaw_moment_cmd_Nm=mt,
                       target_slip_left=b.target_slip_left, target_slip_right=b.target_slip_right)
