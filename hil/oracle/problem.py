"""The oracle's optimal-control problem: the least max |y| the plant's physics allow while the
aircraft stops at a required mean deceleration, over the plant's own discrete equations.

Multiple shooting over control periods: the unknowns are the state at the start of every
period and the three commands held over it (rudder, left and right brake torque, the inputs a
controller gives); each period's end state is ``plant.symbolic``'s ten physics steps from its
start, the same map as the rig's compiled kernel (``tests/plant/test_symbolic.py``). The runway,
its mu and patches, the wind and the aircraft are known exactly: this is the limit, not a
controller. IPOPT (shipped in the casadi wheel) solves it from a warm start, a controller's own
SIL run replayed through the kernel, so the first iterate is a trajectory the plant can fly.

The requirement: be below ``STOP_SPEED_MPS`` at the horizon ``(v0 - STOP) / decel``; ``decel``
is the scenario's floor (``braking.min_decel_mps2``) or, without one, its target, since a floor of
zero would let the oracle not brake at all and roll straight.

Verdicts (``verdict``): ``keepable`` when IPOPT solved it and the main gears of the optimal
trajectory stay on the runway; that trajectory is a witness, re-checked period by period on the
compiled kernel (``defect``). ``not_keepable`` when IPOPT reports the requirement locally
infeasible (e.g. a stop at 2 m/s^2 asked on ice) or its optimum leaves the runway: a local
certificate for a nonconvex problem, said as such in the docs. ``not_converged`` otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hil.artefacts.metrics import STOP_SPEED_MPS
from hil.config.scenario import Scenario
from plant import kernel as K
from plant.aircraft import AircraftPlant
from plant.records import PlantInputs

SOLVED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
INFEASIBLE = ("Infeasible_Problem_Detected",)
DEFECT_TOL = 1e-4  # the kernel's end of a period against the optimiser's, scaled: beyond it, no witness
SMOOTHING = 1e-3  # weight of the commands' period-to-period changes (scaled), against metres of |y|: picks one of many optima
_SCALE = {  # typical magnitudes, so that every unknown and every defect is of order one for IPOPT
    K.S_X: 1000.0, K.S_Y: 1.0, K.S_PSI: 0.05, K.S_VX: 50.0, K.S_VY: 0.5, K.S_R: 0.05, K.S_WN: 100.0, K.S_WL: 100.0,
    K.S_WR: 100.0, K.S_DR: 0.3, K.S_DR_RATE: 0.5, K.S_DR_INT: 0.01, K.S_TB_L: 1e4, K.S_TB_R: 1e4, K.S_AX: 2.0,
    K.S_AY: 0.5, K.S_DIST: 1000.0,
}  # fmt: skip


@dataclass(frozen=True)
class OracleOptions:
    decel_mps2: float | None = None  # None: the scenario's floor, or its target without one
    warm: str = "lqr"  # the controller whose SIL run is the first iterate
    max_iter: int = 400
    tol: float = 1e-6
    hessian: str = "limited-memory"  # L-BFGS, or exact (docs/oracle.md: L-BFGS solved in 34 s what exact had not in 193 s)


@dataclass
class OracleAnswer:
    verdict: str  # keepable, not_keepable, not_converged
    status: str  # IPOPT's return status
    iterations: int
    objective_m: float | None  # the least max |y| of the centre of gravity found [m]; None: no solve
    decel_mps2: float  # the mean deceleration asked
    horizon_s: float
    states: np.ndarray  # (N + 1, K.N_STATE): the state at each period's start
    inputs: np.ndarray  # (N, 3): rudder [rad], brake torque left, right [N m] held over each period
    warm_max_lateral_m: float  # the warm start's own max |y|
    decel_bound_mps2: float = math.inf  # deceleration_bound_mps2: none faster, whatever the commands
    solved: bool = True  # False: the trajectory is the warm start's, the verdict came before any solve


def scale() -> np.ndarray:
    """Each state's typical magnitude, in the kernel's order."""
    return np.array([_SCALE[i] for i in range(K.N_STATE)])


def required_decel(scenario: Scenario, decel_mps2: float | None = None) -> float:
    if decel_mps2 is not None:
        return float(decel_mps2)
    return scenario.min_decel_mps2 if scenario.min_decel_mps2 > 0.0 else scenario.target_decel_mps2


def deceleration_bound_mps2(scenario: Scenario) -> float:
    """No command decelerates the plant faster than this, at any moment: every tyre's force is
    at most its load times the highest mu on the runway (the Magic Formula's sine peaks at one,
    and combined slip shares that peak), the loads sum to the weight plus what the roll term
    moves onto one main gear when the other is lifted (at most h / 2c of the lateral force), and
    the air's forces are at their largest at touchdown speed with the wind added (the aircraft
    has no thrust). A mean deceleration above it is not keepable on any trajectory."""
    cfg = scenario.plant
    ac, rw = cfg.aircraft, cfg.runway
    mu = max([rw.mu_left, rw.mu_right] + [max(q.mu_left, q.mu_right) for q in rw.patches])
    p = K.pack_parameters(cfg)
    q = (cfg.initial_speed_mps + 1.0 + abs(cfg.crosswind_mps)) ** 2
    air = q * (p[K.P_DRAG] + p[K.P_RUD] * p[K.P_D_LIM] + abs(p[K.P_FIN_Y]) * math.pi)
    lever = ac.cg_height_m / (2.0 * ac.half_track_m)
    if mu * lever >= 1.0:
        return math.inf  # the bound says nothing: the roll term could lift a gear on friction alone
    loads = (ac.mass_kg * ac.gravity_mps2 + lever * air) / (1.0 - mu * lever)
    return (mu * loads + air) / ac.mass_kg


def horizon_periods(scenario: Scenario, decel_mps2: float) -> int:
    v0 = scenario.plant.initial_speed_mps
    return max(1, math.ceil((v0 - STOP_SPEED_MPS) / decel_mps2 / scenario.control_period_s))


def steps_per_period(scenario: Scenario) -> int:
    return round(scenario.control_period_s / scenario.plant.physics_dt_s)


def fly(scenario: Scenario, inputs: np.ndarray) -> np.ndarray:
    """The kernel's states, open loop, under ``inputs`` (N, 3): (N + 1, N_STATE)."""
    plant = AircraftPlant(scenario.plant, steps_per_call=steps_per_period(scenario))
    out = [plant.state_array()]
    for k, (rud, left, right) in enumerate(inputs):
        plant.step(k * scenario.control_period_s, PlantInputs(float(rud), float(left), float(right)))
        out.append(plant.state_array())
    return np.array(out)


def warm_start(scenario: Scenario, controller: str, n: int) -> tuple[np.ndarray, np.ndarray, float]:
    """A controller's SIL run (no wire: floats, as the oracle's commands) as the first iterate:
    its commands over ``n`` periods (held at the last once it has stopped) and the states the
    kernel flies with them; and that run's max |y|."""
    from hil.sil.loop import run_sil

    run = run_sil(scenario, controller, wire=False)
    ser = run.series
    u = np.column_stack([np.radians(ser["rudder_cmd_deg"]), ser["brake_cmd_left_Nm"], ser["brake_cmd_right_Nm"]])
    u = u[:n] if len(u) >= n else np.vstack([u, np.repeat(u[-1:], n - len(u), axis=0)])
    return fly(scenario, u), u, float(run.metrics["max_abs_lateral_m"])


def period_expression(scenario: Scenario):
    """(s, u, x): SX symbols of a period's start state and commands, and its end state, the
    symbolic plant's physics steps of one control period."""
    import casadi as ca

    from plant.symbolic import N_CONTROLS, step_function

    cfg = scenario.plant
    step = step_function(K.pack_parameters(cfg), K.pack_patches(cfg))
    s, u = ca.SX.sym("s", K.N_STATE), ca.SX.sym("u", N_CONTROLS)
    x = s
    for _ in range(steps_per_period(scenario)):
        x = step(x, u)
    return s, u, x


def _transcription(scenario: Scenario, n: int):
    """The NLP in scaled unknowns w = [X (N_STATE x n+1, by column), U (3 x n), z]."""
    import casadi as ca

    from plant.symbolic import N_CONTROLS

    cfg = scenario.plant
    s, u, x = period_expression(scenario)
    period = ca.Function("period", [s, u], [x])
    ac = cfg.aircraft
    ds = scale()
    du = np.array([ac.rudder.angle_limit_rad, ac.main_gear.max_brake_torque_Nm, ac.main_gear.max_brake_torque_Nm])
    xs, us, z = ca.MX.sym("X", K.N_STATE, n + 1), ca.MX.sym("U", N_CONTROLS, n), ca.MX.sym("z")
    states, commands = xs * ca.DM(ds), us * ca.DM(du)  # column-wise broadcast
    defect = (period.map(n, "serial")(states[:, :n], commands) - states[:, 1:]) / ca.DM(ds)
    y = states[K.S_Y, :].T
    g = ca.vertcat(ca.vec(defect), y - z, -y - z)
    smooth = ca.sumsqr(us[:, 1:] - us[:, :-1]) * (SMOOTHING / max(n - 1, 1)) if n > 1 else 0
    w = ca.veccat(xs, us, z)
    return w, z + smooth, g, ds, du


def _bounds(scenario: Scenario, n: int, touchdown: np.ndarray, ds: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Scaled bounds of the unknowns: the touchdown state fixed, the physics where it lives
    (forward, within a runway's width either side, brakes and rudder in their travel), stopped
    at the horizon, commands within the actuators' limits, z >= 0."""
    nx = K.N_STATE * (n + 1)
    lbw, ubw = np.full(size, -np.inf), np.full(size, np.inf)
    lbw[: K.N_STATE] = ubw[: K.N_STATE] = touchdown / ds
    st = np.arange(nx).reshape(n + 1, K.N_STATE)[1:]
    ac, width = scenario.plant.aircraft, scenario.plant.runway.width_m
    lim, t_max = ac.rudder.angle_limit_rad, ac.main_gear.max_brake_torque_Nm
    for i, lo, hi in ((K.S_VX, 0.0, scenario.plant.initial_speed_mps + 1.0), (K.S_Y, -width, width), (K.S_PSI, -0.6, 0.6),
                      (K.S_WN, 0.0, np.inf), (K.S_WL, 0.0, np.inf), (K.S_WR, 0.0, np.inf), (K.S_DR, -lim, lim),
                      (K.S_TB_L, 0.0, t_max), (K.S_TB_R, 0.0, t_max)):  # fmt: skip
        lbw[st[:, i]], ubw[st[:, i]] = lo / ds[i], hi / ds[i]
    ubw[nx - K.N_STATE + K.S_VX] = STOP_SPEED_MPS / ds[K.S_VX]
    cmd = np.arange(nx, nx + 3 * n).reshape(n, 3)
    lbw[cmd[:, 0]], ubw[cmd[:, 0]] = -1.0, 1.0
    lbw[cmd[:, 1:]], ubw[cmd[:, 1:]] = 0.0, 1.0
    lbw[-1] = 0.0
    return lbw, ubw


def solve(scenario: Scenario, options: OracleOptions = OracleOptions()) -> OracleAnswer:
    import casadi as ca

    decel = required_decel(scenario, options.decel_mps2)
    n = horizon_periods(scenario, decel)
    bound = deceleration_bound_mps2(scenario)
    s0, u0, warm_y = warm_start(scenario, options.warm, n)
    if decel > bound:  # no need for the solver: no trajectory at all does it
        return OracleAnswer(verdict="not_keepable", status=f"Deceleration_Bound ({bound:.3g} m/s^2 at most)", iterations=0,
                            objective_m=None, decel_mps2=decel, horizon_s=n * scenario.control_period_s, states=s0, inputs=u0,
                            warm_max_lateral_m=warm_y, decel_bound_mps2=bound, solved=False)  # fmt: skip
    w, f, g, ds, du = _transcription(scenario, n)
    nx = K.N_STATE * (n + 1)
    lbw, ubw = _bounds(scenario, n, s0[0], ds, w.shape[0])
    w0 = np.concatenate([(s0 / ds).ravel(), (np.clip(u0, [-du[0], 0, 0], du) / du).ravel(), [np.abs(s0[:, K.S_Y]).max()]])
    ng = K.N_STATE * n
    lbg = np.concatenate([np.zeros(ng), np.full(2 * (n + 1), -np.inf)])
    ubg = np.zeros(ng + 2 * (n + 1))
    # IPOPT's own constraint tolerances (1e-4, 1e-2 where it stops at an acceptable point) are not what makes a
    # witness: the kernel's re-flight is (hil.oracle.witness, DEFECT_TOL); 1e-8 here took 132 iterations for 19
    opts = {"ipopt.max_iter": options.max_iter, "ipopt.tol": options.tol, "ipopt.acceptable_tol": 1e-4,
            "ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False, "ipopt.mu_init": 1e-3,
            "ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-6, "ipopt.warm_start_mult_bound_push": 1e-6,
            "ipopt.hessian_approximation": options.hessian}  # fmt: skip
    solver = ca.nlpsol("oracle", "ipopt", {"x": w, "f": f, "g": g}, opts)
    sol = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg)
    stats = solver.stats()
    wopt = np.array(sol["x"]).ravel()
    states = wopt[:nx].reshape(n + 1, K.N_STATE) * ds
    inputs = wopt[nx : nx + 3 * n].reshape(n, 3) * du
    status = str(stats.get("return_status", "unknown"))
    if status == "NonIpopt_Exception_Thrown":  # casadi turns Ctrl-C into this (the problem has no Python callbacks)
        raise KeyboardInterrupt
    return OracleAnswer(verdict=_verdict(status, states, scenario), status=status, iterations=int(stats.get("iter_count", 0)),
                        objective_m=float(np.abs(states[:, K.S_Y]).max()), decel_mps2=decel,
                        horizon_s=n * scenario.control_period_s, states=states, inputs=inputs, warm_max_lateral_m=warm_y,
                        decel_bound_mps2=bound)  # fmt: skip


def gear_margin_m(scenario: Scenario, states: np.ndarray) -> float:
    """Half the runway's width less the farthest main gear's |y| (positive: on the runway)."""
    ac = scenario.plant.aircraft
    b, c = ac.main_to_cg_m, ac.half_track_m
    psi, y = states[:, K.S_PSI], states[:, K.S_Y]
    gears = np.concatenate([y - b * np.sin(psi) + c * np.cos(psi), y - b * np.sin(psi) - c * np.cos(psi)])
    return 0.5 * scenario.plant.runway.width_m - float(np.abs(gears).max())


def _verdict(status: str, states: np.ndarray, scenario: Scenario) -> str:
    if status in INFEASIBLE:
        return "not_keepable"
    if status not in SOLVED:
        return "not_converged"
    return "keepable" if gear_margin_m(scenario, states) > 0.0 else "not_keepable"
