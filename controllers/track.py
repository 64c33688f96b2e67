"""Full-state tracking of a reference trajectory: time-varying LQR about the oracle's optimum.

What ``hil oracle`` proves possible, the rig's own plant must do: this law follows the oracle's
trajectory with the optimal commands plus a gain on the full state's deviation from it,
``u_k = u*_k - K_k (x - x*_k)``, period by period. The gains are the finite-horizon discrete
LQR of the plant's period map linearised along the trajectory (``hil.oracle.tracking``, which
also loads ``track:DIR``); open-loop replay cannot show it, because the braking aircraft on a
split is unstable and the wire's quantisation alone grows into metres.

It reads the plant's own state (``observe_plant_state``, the SIL loop's hook), which no bus
carries: it is a check of the oracle in SIL, not a law for an aircraft.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.base import ControllerContext
from controllers.types import Command, Diagnostics, Measurement
from plant.kernel import S_Y


@dataclass(frozen=True)
class Reference:
    """A trajectory to follow and its gains, one row a control period."""

    states: np.ndarray  # (N + 1, N_STATE): the plant's state at each period's start (plant.kernel order)
    inputs: np.ndarray  # (N, 3): rudder [rad], brake torque left, right [N m]
    gains: np.ndarray  # (N, 3, N_STATE): u = inputs[k] - gains[k] @ (x - states[k])
    control_period_s: float
    mu_left: float  # the runway it was solved for, checked against the run's
    mu_right: float
    mass_kg: float
    source: str = ""  # where it came from, for messages


class TrajectoryTracker:
    """``track:DIR``: the oracle's trajectory in DIR, followed in the rig's plant (SIL only)."""

    name = "track"
    reference: Reference | None = None  # set by hil.oracle.tracking on the class it builds for DIR
    full_state = True  # hil sil hands it the plant's state each period; a bus node cannot

    def __init__(self, ctx: ControllerContext, reference: Reference | None = None):
        ref = reference or self.reference
        if ref is None:
            raise ValueError("track: no reference trajectory (give --controller track:DIR, DIR a hil oracle folder)")
        mine = (ref.mu_left, ref.mu_right, ref.mass_kg, ref.control_period_s)
        theirs = (ctx.mu_left, ctx.mu_right, ctx.aircraft.mass_kg, ctx.control_period_s)
        if not np.allclose(mine, theirs, rtol=1e-9, atol=0.0):
            raise ValueError(f"track: {ref.source} was solved for mu {mine[0]:g}/{mine[1]:g}, {mine[2]:g} kg, period {mine[3]:g} s; "
                             f"this run is mu {theirs[0]:g}/{theirs[1]:g}, {theirs[2]:g} kg, period {theirs[3]:g} s")  # fmt: skip
        self._ref = ref
        self._period = ctx.control_period_s
        self._rudder_lim = ctx.aircraft.rudder.angle_limit_rad
        self._brake_max = ctx.aircraft.main_gear.max_brake_torque_Nm
        self._x: np.ndarray | None = None

    def observe_plant_state(self, state: np.ndarray) -> None:
        """The plant's state (plant.kernel's order) at the start of this period."""
        self._x = state

    def step(self, t_s: float, meas: Measurement) -> Command:
        if self._x is None:
            raise RuntimeError("track: the plant's state was not given; it runs only in hil sil (no bus carries the full state)")
        ref = self._ref
        k = min(int(round(t_s / self._period)), len(ref.inputs) - 1)  # past the horizon: the last period's law
        u = ref.inputs[k] - ref.gains[k] @ (self._x - ref.states[k])
        rudder = float(np.clip(u[0], -self._rudder_lim, self._rudder_lim))
        left, right = (float(np.clip(v, 0.0, self._brake_max)) for v in u[1:])
        return Command(rudder_cmd_rad=rudder, brake_left_Nm=left, brake_right_Nm=right, yaw_moment_cmd_Nm=0.0)

    def diagnostics(self) -> Diagnostics:
        return Diagnostics(est_y_m=float(self._x[S_Y]) if self._x is not None else 0.0)
