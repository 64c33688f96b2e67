"""The oracle's trajectory as something a controller follows: the plant's period map linearised
along it, the time-varying LQR gains about it, and the file ``hil oracle`` writes them to
(``oracle.npz`` in its run folder), which ``--controller track:DIR`` loads
(``controllers.track``).

The gains are the finite-horizon discrete Riccati recursion on the period map's Jacobians
(CasADi's exact derivatives of ``plant.symbolic``'s ten physics steps), in units where a state's
weight is one over the deviation that matters for it (``TOLERANCE``) and a command's one over
its travel, so the law cares for centimetres of position and milliradians of heading and
leaves the wheels, servo and brake lags to the optimal commands; ``COMMAND_TOLERANCE`` is the one
design choice, measured in docs/oracle.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controllers.track import Reference, TrajectoryTracker
from hil.config.scenario import Scenario
from hil.errors import ConfigError, Said
from plant import kernel as K

REFERENCE_FILE = "oracle.npz"
TOLERANCE = {  # the deviation of each state the law weighs as one; unlisted states are not weighed
    K.S_X: 0.05, K.S_Y: 0.01, K.S_PSI: 1e-3, K.S_VX: 0.05, K.S_VY: 0.02, K.S_R: 5e-3,
}  # fmt: skip
COMMAND_TOLERANCE = 1e-3  # a command's deviation weighed as one, as a share of its travel
FINAL_WEIGHT = 10.0  # the last period's state weighs this much more: stopped where the oracle stops


def period_jacobians(scenario: Scenario, states: np.ndarray, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A_k = d x_{k+1} / d x_k (N, N_STATE, N_STATE) and B_k = d x_{k+1} / d u_k (N, N_STATE, 3)
    of one control period of the symbolic plant, at each period of the trajectory."""
    import casadi as ca

    from hil.oracle.problem import period_expression
    from plant.symbolic import N_CONTROLS

    s, u, x = period_expression(scenario)
    jac = ca.Function("period_jacobians", [s, u], [ca.jacobian(x, s), ca.jacobian(x, u)])
    n = len(inputs)
    a, b = jac.map(n, "serial")(states[:n].T, inputs.T)
    a = np.array(a).reshape(K.N_STATE, n, K.N_STATE).transpose(1, 0, 2)
    b = np.array(b).reshape(K.N_STATE, n, N_CONTROLS).transpose(1, 0, 2)
    return a, b


def tvlqr_gains(a: np.ndarray, b: np.ndarray, command_travel: np.ndarray) -> np.ndarray:
    """K_k (N, 3, N_STATE) of the finite-horizon discrete LQR: u_k = u*_k - K_k (x_k - x*_k)."""
    q = np.zeros(K.N_STATE)
    for i, tol in TOLERANCE.items():
        q[i] = 1.0 / tol**2
    # lighter command weights (a tolerance of 3e-3 of the travel or more) lock a wheel on the low side when the law
    # corrects a displaced start, and the linearisation no longer holds: 0.5 m and 0.5 deg off at touchdown end 4.5 m
    # off; 1e-3 brings it back within 0.03 m; heavier ones correct it late (3e-4: 0.23 m)
    r = np.diag(1.0 / (COMMAND_TOLERANCE * np.asarray(command_travel, dtype=float)) ** 2)
    p = np.diag(q * FINAL_WEIGHT)
    gains = np.empty((len(a), b.shape[2], K.N_STATE))
    for k in range(len(a) - 1, -1, -1):
        ak, bk = a[k], b[k]
        pb = p @ bk
        gk = np.linalg.solve(r + bk.T @ pb, pb.T @ ak)
        gains[k] = gk
        p = np.diag(q) + ak.T @ p @ (ak - bk @ gk)
        p = 0.5 * (p + p.T)  # rounding would otherwise make it drift from symmetric over thousands of periods
    return gains


def reference(scenario: Scenario, states: np.ndarray, inputs: np.ndarray, source: str = "") -> Reference:
    ac = scenario.plant.aircraft
    travel = np.array([ac.rudder.angle_limit_rad, ac.main_gear.max_brake_torque_Nm, ac.main_gear.max_brake_torque_Nm])
    a, b = period_jacobians(scenario, states, inputs)
    rw = scenario.plant.runway
    return Reference(states=states, inputs=inputs, gains=tvlqr_gains(a, b, travel), control_period_s=scenario.control_period_s,
                     mu_left=rw.mu_left, mu_right=rw.mu_right, mass_kg=ac.mass_kg, source=source)  # fmt: skip


def write_reference(ref: Reference, folder: Path) -> Path:
    from hil.artefacts.folder import replace_with

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            np.savez(fh, states=ref.states, inputs=ref.inputs, gains=ref.gains,
                     runway=np.array([ref.control_period_s, ref.mu_left, ref.mu_right, ref.mass_kg]))  # fmt: skip

    return replace_with(Path(folder) / REFERENCE_FILE, write)


def load_reference(folder: Path, key: str = "--controller") -> Reference:
    """The reference ``hil oracle`` wrote in ``folder``; ConfigError (naming ``key``) if none."""
    path = Path(folder).expanduser() / REFERENCE_FILE
    try:
        with np.load(path) as f:
            period, mu_l, mu_r, mass = (float(v) for v in f["runway"])
            return Reference(states=f["states"], inputs=f["inputs"], gains=f["gains"], control_period_s=period, mu_left=mu_l,
                             mu_right=mu_r, mass_kg=mass, source=str(folder))  # fmt: skip
    except FileNotFoundError:
        raise ConfigError(key, "controller", f"track:DIR, DIR a hil oracle run folder holding {REFERENCE_FILE}",
                          Said(f"no {path}")) from None  # fmt: skip
    except (OSError, KeyError, ValueError) as exc:
        raise ConfigError(key, "controller", f"a readable {REFERENCE_FILE} in {folder}", Said(str(exc))) from None


def tracker_class(folder: str, key: str = "--controller") -> type:
    """A controller class following the reference in ``folder`` (what ``track:DIR`` names)."""
    ref = load_reference(Path(folder), key)
    return type("OracleTracker", (TrajectoryTracker,), {"reference": ref, "name": "track", "__module__": __name__})


def track_controller(folder: str, key: str = "--controller"):
    """``track:DIR`` for ``hil.plugins.resolve`` (this module's entry point in the group
    ``aog_hil.controller_schemes``): the tracker of the trajectory in DIR."""
    from hil.plugins import ControllerSpec

    if not folder:
        raise ConfigError(key, "controller", "track:DIR, DIR a hil oracle run folder", "track:")
    path = Path(folder).expanduser().resolve()
    return ControllerSpec(f"track:{path}", "track", tracker_class(str(path), key), False)
