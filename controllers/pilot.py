"""``pilot``: the study's human pilot, a modified optimal control model (MOCM), eq. (15)-(19).

The pilot's output u_p passes through a second-order Pade time delay to u_k = [delta_r*, Mt*]
(eq. 15/16), one per channel. The pilot minimises the infinite-horizon cost of eq. (17),
y'Q_y y + u_p'R u_p + du_p'f du_p, on the augmented state [x, x_k, u_p]; the rate penalty f
makes the optimal law a first-order lag, du_p = -G x_o (eq. 18), whose time constant on u_p is
the neuromotor lag tau_n = 1/g_{n+1} (eq. 19). As in the standard MOCM, f is not a free weight:
it is iterated until 1/g_{n+1} equals the cited tau_n, per channel.

Decisions, and why:

* Speed. The study blames the pilot's failure on its infinite-horizon, time-invariant
  optimisation: the pilot cannot deal with the decreasing speed (Section 3.4). The pilot here
  solves its Riccati equation once, at the speed of its first measurement (touchdown), and flies
  the whole roll on those gains: the MOCM describes a trained operator in a stationary task,
  and the roll is over in 35 s while the rudder's authority falls with the square of speed. A
  pilot that re-solves every second at the speed then (``replan_period_s=1.0``) is close to a
  gain-scheduled LQR and lacks the weakness the study names: on 0.9/0.3 it keeps within 1.2 m
  of the centre line, the frozen pilot within 3.4 m. Each solve takes 2-8 ms (f is iterated),
  so re-planning is an analysis option, not the default.
* Perception. The pilot reads the shared estimator's state (the same for every controller)
  and knows its own Pade and neuromotor states exactly. It has no Kalman filter of its own, so
  the MOCM's observation noise (-20 dB) and motor noise (-25 dB) [LBK69, KBL70] would only set
  that filter's gains and the pilot's remnant; neither is modelled, and the run is deterministic.
* The integral of lateral position, the automatic controllers' state (eq. 24), is not in the
  pilot's model: a pilot steers on the deviation he sees, not on its time integral.
* Delay: the true (2,2) Pade, (1 - s tau/2 + (s tau)^2/12) / (1 + s tau/2 + (s tau)^2/12). The
  study's text prints 1/8 for the quadratic term (the ratio of two Taylor series of e^(-s tau/2));
  both have unit gain and a group delay tau at low frequency; 1/12 follows e^(-s tau) further.

What this rig shows against the study (tests/controllers/test_pilot.py): on 0.9/0.7 the pilot stays on,
as in the study. On 0.9/0.3 it stays on too (3.4 m at most), where the study has it leave after
about 1100 m; heading grows after about 20 s and the rudder saturates near the end, as in the
study's figures, but too late to reach the edge. The plant's mu-split is milder than the
study's: the tyre curves keep their initial slope on every surface (eq. 13) and both gears get
the same target slip, so the split gives 15-31 kN m of braking yaw moment under this pilot.
Full rudder gives about 80 V^2 N m, more than that down to 15-20 m/s, and the airframe is
yaw-unstable only above 51 m/s (where a K_f > b K_r wins over the 1/V damping): a pilot that
holds the first ten seconds keeps the runway, and its frozen gains cost accuracy, not the
runway. The study's failure appears once the split's moment exceeds full rudder near 30 m/s:
on 0.9/0.15 the pilot leaves after about 1180 m.

Sources, cited by tag next to each value:
  [KBL70] Kleinman, Baron & Levison 1970, the optimal control model of the human operator
  [LBK69] Levison, Baron & Kleinman, "A model for human controller remnant", IEEE Trans.
          Man-Machine Systems MMS-10 (1969)
  [DS92]  Davidson & Schmidt, "Modified optimal control pilot model for computer-aided design
          and analysis", NASA TM-4384 (1992), the MOCM the study uses
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm, solve_continuous_are

from controllers.base import ControllerContext
from controllers.estimator import LateralEstimate
from controllers.lateral import LateralController, Weights
from controllers.refmodel import DesignModel
from controllers.types import Fault

N_AIR = 4  # the pilot's aircraft state: [vy, r, y, theta] (no y_int)
N_CH = 2  # channels: rudder target, additional yaw moment
N_PADE = 2 * N_CH
N_OWN = N_PADE + N_CH  # the pilot's own states: Pade states, then u_p


@dataclass(frozen=True)
class PilotTuning:
    delay_s: float = 0.2  # tau, eq. (15) [KBL70]
    neuromotor_s: float = 0.1  # tau_n, eq. (19) [KBL70]
    # Q_y of eq. (17): each output weighted by the inverse square of the deviation the pilot
    # allows (the usual OCM choice, Bryson's rule). The sizes are this project's choice; the
    # closed loop keeps the runway for any of 1-6 m, 1-3 deg, 0.2-0.4 s tried (no departure).
    lateral_m: float = 1.0  # the pilot aims at the centre line; twice the automatic controllers' 0.5 m
    heading_rad: float = math.radians(1.0)  # a heading error he sees at once against the edge lines
    yaw_rate_radps: float = math.radians(1.0)  # felt as well as seen; keeps the yaw motion smooth
    # R of eq. (17), the same rule on u_p (in units of u_k).
    rudder_rad: float = math.radians(20.0)  # full pedal is acceptable: the study's pilot uses it
    # Pilots steer with the rudder at high speed and keep differential braking for low speed;
    # 30 kN m is 8 kN of force difference per gear, 6 % of the braking force at 2 m/s^2.
    yaw_moment_Nm: float = 3e4
    replan_period_s: float | None = None  # None: gains of the first speed for the whole roll


def pade(delay_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(A, B, C, D) of one channel's (2,2) Pade delay, eq. (15)-(16); u_k = C x_k + D u_p."""
    a, b = delay_s / 2.0, delay_s * delay_s / 12.0
    # x1 = u_p / (b s^2 + a s + 1), x2 = dx1/dt; then u_k = u_p - 2 a x2 is the all-pass
    return (
        np.array([[0.0, 1.0], [-1.0 / b, -a / b]]),
        np.array([[0.0], [1.0 / b]]),
        np.array([[0.0, -2.0 * a]]),
        1.0,
    )


@dataclass(frozen=True)
class PilotGains:
    """One solution of eq. (17)-(18) and the pilot's own loop discretised at the control period."""

    speed_mps: float
    g: np.ndarray  # du_p = -g [x, x_k, u_p], u_p in units of the allowed size
    rate_weight: np.ndarray  # f, per channel, that gives the cited tau_n
    a_o: np.ndarray  # augmented model, for analysis
    b_o: np.ndarray
    phi: np.ndarray  # own[k+1] = phi own[k] + gamma x[k], x held over the period
    gamma: np.ndarray


class MocmDesign:
    """The pilot's augmented model and its Riccati solution at a given speed."""

    def __init__(self, design: DesignModel, tuning: PilotTuning, ts_s: float):
        self.design = design
        self.tuning = tuning
        self.ts = ts_s
        self.scale = np.array([tuning.rudder_rad, tuning.yaw_moment_Nm])  # u_p and u_k in these units
        ak, bk, ck, dk = pade(tuning.delay_s)
        eye = np.eye(N_CH)
        self.ak, self.bk, self.ck, self.dk = np.kron(eye, ak), np.kron(eye, bk), np.kron(eye, ck), dk * eye
        cy = np.zeros((3, N_AIR))
        cy[0, 2] = cy[1, 3] = cy[2, 1] = 1.0  # observed: y, theta, r
        qy = np.diag(1.0 / np.square([tuning.lateral_m, tuning.heading_rad, tuning.yaw_rate_radps]))
        self.q_air = cy.T @ qy @ cy

    def augmented(self, speed_mps: float) -> tuple[np.ndarray, np.ndarray]:
        """(A_o, B_o): state [x, x_k, u_p], input du_p."""
        ae, be = self.design.continuous(speed_mps)
        b = be[:N_AIR] * self.scale
        n = N_AIR + N_OWN
        a_o = np.zeros((n, n))
        a_o[:N_AIR, :N_AIR] = ae[:N_AIR, :N_AIR]
        a_o[:N_AIR, N_AIR : N_AIR + N_PADE] = b @ self.ck
        a_o[:N_AIR, N_AIR + N_PADE :] = b @ self.dk
        a_o[N_AIR : N_AIR + N_PADE, N_AIR : N_AIR + N_PADE] = self.ak
        a_o[N_AIR : N_AIR + N_PADE, N_AIR + N_PADE :] = self.bk
        b_o = np.zeros((n, N_CH))
        b_o[N_AIR + N_PADE :] = np.eye(N_CH)
        return a_o, b_o

    def solve(self, speed_mps: float, max_iter: int = 50, rtol: float = 1e-4) -> PilotGains:
        a_o, b_o = self.augmented(speed_mps)
        n = a_o.shape[0]
        q = np.zeros((n, n))
        q[:N_AIR, :N_AIR] = self.q_air
        q[N_AIR + N_PADE :, N_AIR + N_PADE :] = np.eye(N_CH)  # R, u_p already in allowed units
        target = 1.0 / self.tuning.neuromotor_s
        # a pure integrator with weights R and f has g = sqrt(R/f): start there, then correct
        f = np.full(N_CH, self.tuning.neuromotor_s**2)
        for _ in range(max_iter):
            p = solve_continuous_are(a_o, b_o, q, np.diag(f))
            g = (b_o.T @ p) / f[:, None]
            g_nn = np.diag(g[:, N_AIR + N_PADE :])
            if np.all(np.abs(g_nn / target - 1.0) < rtol):
                break
            f = f * np.square(g_nn / target)
        else:
            raise RuntimeError(f"rate weight did not converge at {speed_mps} m/s: 1/g_n+1 = {1.0 / g_nn} s")
        phi, gamma = self._own_loop(a_o, g)
        return PilotGains(speed_mps, g, f, a_o, b_o, phi, gamma)

    def _own_loop(self, a_o: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact discretisation of d(own)/dt = A_own own + A_x x, with du_p = -g x_o inside."""
        cont = np.zeros((N_OWN + N_AIR, N_OWN + N_AIR))
        own = slice(N_AIR, N_AIR + N_OWN)
        cont[:N_OWN, :N_OWN] = a_o[own, own]
        cont[N_PADE:N_OWN, :N_OWN] -= g[:, own]
        cont[N_PADE:N_OWN, N_OWN:] = -g[:, :N_AIR]
        e = expm(cont * self.ts)
        return e[:N_OWN, :N_OWN], e[:N_OWN, N_OWN:]

    def output(self, own: np.ndarray) -> np.ndarray:
        """u_k = [delta_r* rad, Mt* N m] from the pilot's own states."""
        return (self.ck @ own[:N_PADE] + self.dk @ own[N_PADE:]) * self.scale


class MocmPilot(LateralController):
    name = "pilot"
    study_brakes = True  # the study's pilot flies with the study's brakes: the split's moment is his to fight

    def __init__(self, ctx: ControllerContext, weights: Weights = Weights(), tuning: PilotTuning = PilotTuning(), *,
                 study_brakes: bool | None = None):
        super().__init__(ctx, weights, study_brakes=study_brakes)
        self.tuning = tuning
        self.mocm = MocmDesign(self.design, tuning, self.ts)
        self.own = np.zeros(N_OWN)
        self.gains: PilotGains | None = None
        self._since_plan_s = 0.0
        main = ctx.aircraft.main_gear
        # what differential braking can give at all, one gear at full torque and the other
        # released; the base class narrows it to what the split gives at the present speed
        self.yaw_moment_limit_Nm = ctx.aircraft.half_track_m * main.max_brake_torque_Nm / main.rolling_radius_m

    def law(self, x: np.ndarray, vx_mps: float, est: LateralEstimate) -> tuple[float, float, Fault]:
        replan = self.tuning.replan_period_s
        if self.gains is None or (replan is not None and self._since_plan_s >= replan - 1e-9):
            self.gains = self.mocm.solve(vx_mps)
            self._since_plan_s = 0.0
        self._since_plan_s += self.ts
        delta, mt = self.mocm.output(self.own)
        self.own = self.gains.phi @ self.own + self.gains.gamma @ x[:N_AIR]
        lim = self.yaw_moment_limit_Nm
        return float(delta), float(min(max(mt, -lim), lim)), Fault.NONE
