"""Which line ``mpc`` holds on a mu-split: the centre line, or one with both main gears on a half.

On the centre line of a split each main gear stands on its own half, so the braking yaw moment
one way is only what the wet gear can give (c mu_wet Fz: about 100 kN m at mu 0.1). A steady
yaw disturbance (a crosswind's weathercock moment, which the estimator carries) must be held
by the rudder and that moment. The rudder's moment falls with the square of the speed and the
weathercock moment only about linearly (it is q S b Cn_beta beta, with beta ~ w / v), so a
centre line that holds at 70 m/s may not hold at 40: on the envelope the rudder sat at its
stop for 30 s while the brakes gave all they could, until the aircraft slid off at 38 m/s.
With both gears on the dry half the brakes give a moment either way of c mu_dry Fz, ten times
more. The MPC's model cannot see that the bounds change with position (they jump at the split,
which a convex programme cannot carry), so this looks ahead for it.

The test, for a line: the moment needed from the brakes over the rest of the run, if the
disturbance d scales with speed as d x and the rudder's most as R x^2 (x = v'/v, the future
speed over the present), is at most max over x of (|d| x - R x^2): |d|^2 / 4R if |d| < 2R,
else |d| - R. A line holds if that is within ``usable`` of what the gears give there. The
centre line is kept while it holds; when it does not, the dry half's line is taken if it
holds better; back to the centre only once the centre holds with half that need (hysteresis,
so that estimator noise does not swing the aircraft between lines).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.braking_kernel import (B_COUNT, B_GEAR_FMAX_L, B_GEAR_FMAX_R, B_GEAR_FZ_L, B_GEAR_FZ_R, B_GEAR_MU_L, B_GEAR_MU_R,
                                        gear_most_N, yaw_moment_bounds)  # fmt: skip


@dataclass(frozen=True)
class LaneTuning:
    enabled: bool = True
    gear_margin_m: float = 1.0  # the inner main gear this far inside its half on a side line
    edge_margin_m: float = 1.5  # a side line only if its outer gear stays this far from the edge
    usable: float = 0.7  # share of the gears' moment the test may plan on (the rest: regulation)
    back: float = 0.5  # back to the centre once it needs this share of what ``usable`` allows
    min_speed_mps: float = 15.0  # below this the choice is held: too little run left to move
    # the disturbance the test reads, low-passed: the choice is for the rest of the run, and in
    # the first second the estimate still carries the start's transient
    filter_s: float = 2.0
    slew_mps: float = 1.0  # the line moves at most this fast: a step would swing the aircraft


def worst_brake_moment_Nm(disturbance_Nm: float, rudder_most_Nm: float) -> float:
    """The most the brakes must give over the rest of the run: max over x in (0, 1] of
    |d| x - R x^2 (the disturbance falls as the speed, the rudder's most as its square)."""
    d, r = abs(disturbance_Nm), max(rudder_most_Nm, 1e-9)
    return d * d / (4.0 * r) if d < 2.0 * r else d - r


class LanePlanner:
    """The lateral position ``mpc`` holds, the centre line or a side line (see the module)."""

    def __init__(self, mu_left: float, mu_right: float, half_track_m: float, runway_width_m: float | None,
                 period_s: float, tuning: LaneTuning = LaneTuning()):  # fmt: skip
        self.tuning = tuning
        self.period_s = period_s
        self._gain = period_s / (tuning.filter_s + period_s)
        self._disturbance = None  # the filtered estimate, N m
        self.y_ref_m = 0.0  # the line now, moving toward the chosen lane's
        self.mu = (mu_left, mu_right)
        side = half_track_m + tuning.gear_margin_m
        room = None if runway_width_m is None else 0.5 * runway_width_m - half_track_m - tuning.edge_margin_m
        self.active = tuning.enabled and mu_left != mu_right and (room is None or side <= room)
        self.lines = {0: 0.0, 1: side, -1: -side}  # +: the left half (+y)
        self.lane = 0
        self._dry = 1 if mu_left > mu_right else -1
        self._k = np.empty(B_COUNT)  # the braking function's numbers with the surfaces of a line

    def _gear_moment(self, numbers: np.ndarray, lane: int, v_mps: float, sign: float) -> float:
        """What the gears give in the needed direction on ``lane``, at the present loads."""
        k = self._k
        k[:] = numbers
        mu_l = self.mu[0] if lane >= 0 else self.mu[1]  # the centre: each gear on its own half
        mu_r = self.mu[1] if lane <= 0 else self.mu[0]
        k[B_GEAR_MU_L], k[B_GEAR_MU_R] = mu_l, mu_r
        k[B_GEAR_FMAX_L], k[B_GEAR_FMAX_R] = gear_most_N(k, mu_l, k[B_GEAR_FZ_L]), gear_most_N(k, mu_r, k[B_GEAR_FZ_R])
        lo, hi = yaw_moment_bounds(k, v_mps)
        return hi if sign > 0.0 else -lo

    def update(self, numbers: np.ndarray, v_mps: float, disturbance_Nm: float, rudder_most_Nm: float) -> float:
        """This period's line (y, m): ``numbers`` the braking function's, observed this period;
        ``disturbance_Nm`` the estimated external yaw moment; ``rudder_most_Nm`` the rudder's
        moment at its stop at this speed."""
        tn = self.tuning
        if not self.active:
            return 0.0
        f = disturbance_Nm if self._disturbance is None else self._disturbance + self._gain * (disturbance_Nm - self._disturbance)
        self._disturbance = f
        if v_mps >= tn.min_speed_mps:
            self._choose(numbers, v_mps, f, rudder_most_Nm)
        step = tn.slew_mps * self.period_s
        self.y_ref_m += min(max(self.lines[self.lane] - self.y_ref_m, -step), step)
        return self.y_ref_m

    def _choose(self, numbers: np.ndarray, v_mps: float, disturbance_Nm: float, rudder_most_Nm: float) -> None:
        tn = self.tuning
        need = worst_brake_moment_Nm(disturbance_Nm, rudder_most_Nm)
        sign = -disturbance_Nm  # the brakes must oppose it
        centre = self._gear_moment(numbers, 0, v_mps, sign)
        if self.lane == 0:
            if need > tn.usable * centre and self._gear_moment(numbers, self._dry, v_mps, sign) > centre:
                self.lane = self._dry
        elif need <= tn.back * tn.usable * centre:
            self.lane = 0
