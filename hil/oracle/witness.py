"""The oracle's answer as a run: its trajectory re-flown on the rig's compiled kernel, period by
period from each of the optimiser's states, into the time series, metrics and recording a SIL
run writes (so ``hil compare``, ``hil review`` and the plots take it as they take a controller).

Re-flying each period from the optimiser's own state, rather than the whole run open loop,
is what makes it a witness: a braking aircraft on a split is unstable, and an open-loop replay
grows the solver's 1e-8 residuals into metres; period by period, what is left is how far the
kernel's period ends from the optimiser's (``oracle_defect``, in the scaled units IPOPT sees).
"""

from __future__ import annotations

import numpy as np

from controllers.types import Command
from hil.artefacts.metrics import STOP_SPEED_MPS, compute_metrics, trade_metrics
from hil.oracle.problem import DEFECT_TOL, OracleAnswer, gear_margin_m, scale, steps_per_period
from hil.sil.loop import COLUMNS, RunResult, row
from hil.config.scenario import Scenario
from hil.artefacts.names import RunStatus
from plant.aircraft import AircraftPlant
from plant.records import PlantInputs

NAME = "oracle"


def solve_and_witness(scenario: Scenario, options) -> tuple[RunResult, OracleAnswer]:
    """``hil oracle``'s work without its files: the solve, timed, and its witness run."""
    import time

    from hil.oracle.problem import solve

    t0 = time.perf_counter()
    answer = solve(scenario, options)
    return witness_run(scenario, answer, solve_s=time.perf_counter() - t0, warm=options.warm), answer


def witness_run(scenario: Scenario, answer: OracleAnswer, *, solve_s: float, warm: str) -> RunResult:
    cfg = scenario.plant
    plant = AircraftPlant(cfg, steps_per_call=steps_per_period(scenario))
    period, ds = scenario.control_period_s, scale()
    out = plant.outputs(0.0)
    rows, defect = [], 0.0
    for k, (rud, left, right) in enumerate(answer.inputs):
        inputs = PlantInputs(float(rud), float(left), float(right))
        cmd = Command(rudder_cmd_rad=inputs.rudder_cmd_rad, brake_left_Nm=inputs.brake_cmd_left_Nm,
                      brake_right_Nm=inputs.brake_cmd_right_Nm, yaw_moment_cmd_Nm=0.0)  # fmt: skip
        rows.append(row(out, cmd, inputs, 0.0))
        plant.restart_from(answer.states[k])
        out = plant.step(k * period, inputs)
        defect = max(defect, float(np.max(np.abs(plant.state_array() - answer.states[k + 1]) / ds)))
    rows.append(row(out, cmd, inputs, 0.0))
    table = np.array(rows, dtype=float)
    series = {name: table[:, i] for i, name in enumerate(COLUMNS)}
    metrics = compute_metrics(series, scenario=scenario.name, controller=NAME, runway_width_m=cfg.runway.width_m, wall_time_s=solve_s)
    metrics.update(trade_metrics(metrics, series, target_decel_mps2=scenario.target_decel_mps2, mass_kg=cfg.aircraft.mass_kg))
    reason = "stopped" if out.speed_mps < STOP_SPEED_MPS else "horizon"
    verdict = answer.verdict
    if verdict == "keepable" and defect > DEFECT_TOL:  # the optimiser's trajectory is not one the kernel flies
        verdict = "not_converged"
    metrics.update(
        end_reason=reason, status=RunStatus.COMPLETED, status_reason=None, controller_failed_at_s=None,
        oracle_verdict=verdict, oracle_objective=answer.objective_m, oracle_solve_s=solve_s,
        oracle_status=answer.status, oracle_iterations=answer.iterations, oracle_decel_mps2=answer.decel_mps2,
        oracle_horizon_s=answer.horizon_s, oracle_margin_m=gear_margin_m(scenario, answer.states) if answer.solved else None,
        oracle_defect=defect, oracle_decel_bound_mps2=answer.decel_bound_mps2, oracle_warm=warm,
        oracle_warm_max_lateral_m=answer.warm_max_lateral_m,
        oracle_trajectory="optimum" if answer.solved else f"the warm start's ({warm}): the bound decided, no solve",
    )  # fmt: skip
    return RunResult(scenario=scenario, controller=NAME, series=series, metrics=metrics, end_reason=reason)
