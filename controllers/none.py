"""``none``: the braking function alone, Mt* = 0 and the rudder at neutral (the study's
uncontrolled aircraft)."""

from __future__ import annotations

from controllers.base import ControllerContext
from controllers.braking import BrakingConfig, BrakingFunction, safe_command
from controllers.types import Command, Measurement


def braking_for(ctx: ControllerContext) -> BrakingFunction:
    return BrakingFunction(
        ctx.aircraft,
        BrakingConfig(
            target_decel_mps2=ctx.target_decel_mps2,
            mu_left=ctx.mu_left,
            mu_right=ctx.mu_right,
            control_period_s=ctx.control_period_s,
            min_decel_mps2=ctx.min_decel_mps2,
        ),
    )


class NoControl:
    name = "none"

    def __init__(self, ctx: ControllerContext):
        self.braking = braking_for(ctx)

    def step(self, t_s: float, meas: Measurement) -> Command:
        if not meas.valid:
            return safe_command(self.braking)
        b = self.braking.study_step(t_s, meas)
        return Command(
            rudder_cmd_rad=0.0,
            brake_left_Nm=b.left_Nm,
            brake_right_Nm=b.right_Nm,
            yaw_moment_cmd_Nm=0.0,
            target_slip_left=b.target_slip_left,
            target_slip_right=b.target_slip_right,
        )
