"""``hil oracle``: the optimal-control limit of a scenario, solved by IPOPT over the symbolic
plant, written as a run folder and judged against physics the test works out itself: a stop
that even braking can make is made straight, a stop that the runway's friction cannot make is
not keepable, and the re-flown trajectory is the rig's own kernel's."""

from __future__ import annotations

import json

import pytest

from hil.oracle.problem import DEFECT_TOL, SOLVED
from hil.recording.read import entity_rows
from tests.conftest import hil, scenario, scenario_file
from tests.sil.conftest import PAPER30

pytestmark = pytest.mark.slow  # IPOPT solves of whole stops: tens of seconds each

G = 9.80665


def _main_load_per_side_N(sc, decel_mps2: float) -> float:
    """Static main-gear load per side less the load braking at ``decel`` moves to the nose."""
    ac = sc.plant.aircraft
    wheelbase = ac.nose_to_cg_m + ac.main_to_cg_m
    return 0.5 * (ac.mass_kg * ac.gravity_mps2 * ac.nose_to_cg_m - ac.mass_kg * decel_mps2 * ac.cg_height_m) / wheelbase


def test_a_stop_that_even_braking_can_make_is_made_straight_and_re_flown_on_the_kernel(paper30):
    sc = scenario(**PAPER30)
    decel = sc.target_decel_mps2
    low_side_N = min(sc.plant.runway.mu_left, sc.plant.runway.mu_right) * _main_load_per_side_N(sc, decel)
    half_force_N = 0.5 * sc.plant.aircraft.mass_kg * decel
    assert low_side_N > 1.2 * half_force_N, f"the case must allow even braking: low side {low_side_N:.0f} N, half the force {half_force_N:.0f} N"
    out, stdout, _ = paper30
    m = json.loads((out / "metrics.json").read_text())
    assert m["oracle_verdict"] == "keepable" and m["oracle_status"] in SOLVED, (m["oracle_status"], stdout)
    # even braking makes no yaw moment: the least max |y| is none at all, below what lqr leaves
    assert m["oracle_objective"] < 0.01, f"least max |y| {m['oracle_objective']:.4f} m, where even braking gives 0"
    assert m["oracle_objective"] <= m["oracle_warm_max_lateral_m"] + 1e-3, (m["oracle_objective"], m["oracle_warm_max_lateral_m"])
    # the stop asked, made: below 1 m/s within (v0 - 1) / decel
    assert m["end_reason"] == "stopped" and m["stop_time_s"] <= m["oracle_horizon_s"] + 0.01, (m["end_reason"], m["stop_time_s"])
    assert m["mean_decel_mps2"] >= 0.97 * decel, f"mean deceleration {m['mean_decel_mps2']:.3f} m/s^2, asked {decel}"
    # the kernel, started at each of the optimiser's states, ends each period at the next one
    assert m["oracle_defect"] < DEFECT_TOL, f"kernel against optimiser, largest scaled difference {m['oracle_defect']:.2e}"
    assert abs(m["max_abs_lateral_m"] - m["oracle_objective"]) < 1e-3, (m["max_abs_lateral_m"], m["oracle_objective"])
    assert m["oracle_margin_m"] > 0.5 * sc.plant.runway.width_m - 2 * sc.plant.aircraft.half_track_m, m["oracle_margin_m"]
    assert f"keepable ({m['oracle_status']}" in stdout and m["controller"] == "oracle", stdout
    rows = entity_rows(out / "recording.rrd")
    assert any(k.startswith("plant/") and n > 1000 for k, n in rows.items()), sorted(rows)[:10]


def test_a_stop_the_runways_friction_cannot_make_is_not_keepable(tmp_path):
    over = {"initial.speed_mps": 20.0, "surface.mu_left": 0.05, "surface.mu_right": 0.05}
    sc = scenario(**over)
    decel = sc.target_decel_mps2
    assert 0.05 * G < 0.5 * decel, f"friction alone ({0.05 * G:.2f} m/s^2) must be far below the stop asked ({decel} m/s^2)"
    out = tmp_path / "oracle"
    p = hil("oracle", "--scenario", str(scenario_file(tmp_path, name="ice20", **over)), "--out", str(out), "--no-plot", timeout=900)
    assert p.returncode == 0, (p.returncode, p.stdout[-1500:], p.stderr[-1500:])
    m = json.loads((out / "metrics.json").read_text())
    assert m["oracle_verdict"] == "not_keepable", (m["oracle_verdict"], m["oracle_status"], m["oracle_iterations"])
    # decided by the bound, before any solve (IPOPT alone ran 400 iterations, 380 s, to no verdict here)
    assert m["oracle_status"].startswith("Deceleration_Bound") and m["oracle_iterations"] == 0, m["oracle_status"]
    assert 0.05 * G < m["oracle_decel_bound_mps2"] < decel, m["oracle_decel_bound_mps2"]
    assert m["oracle_objective"] is None and "no solve" in m["oracle_trajectory"], m["oracle_trajectory"]
    assert m["mean_decel_mps2"] <= m["oracle_decel_bound_mps2"], (m["mean_decel_mps2"], m["oracle_decel_bound_mps2"])


@pytest.mark.parametrize("mu", [0.05, 0.2])
def test_no_run_decelerates_faster_than_the_bound(mu):
    # the braking function asked for far more than the runway gives: it brakes at the tyres' peak
    from hil.oracle.problem import deceleration_bound_mps2
    from hil.sil.loop import run_sil

    sc = scenario(**{"surface.mu_left": mu, "surface.mu_right": mu, "braking.target_decel_mps2": 6.0, "sim.max_time_s": 6.0})
    bound = deceleration_bound_mps2(sc)
    run = run_sil(sc, "none", wire=False)
    hardest = float(-run.series["ax_mps2"].min())
    assert 0.7 * mu * G < hardest <= bound, f"mu {mu}: hardest deceleration {hardest:.3f} m/s^2, bound {bound:.3f} m/s^2"


@pytest.mark.parametrize("args, key", [
    (["--decel", "-1"], "--decel"), (["--decel", "nan"], "--decel"), (["--warm", "no-such"], "--warm"), (["--max-iter", "0"], "--max-iter"),
])  # fmt: skip
def test_bad_oracle_options_are_one_line_and_exit_2(tmp_path, args, key):
    p = hil("oracle", "--scenario", "paper-0.9-0.3", "--out", str(tmp_path / "o"), *args, timeout=120)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and key in lines[0], (p.returncode, p.stderr)
    assert not (tmp_path / "o").exists()


def test_a_trajectory_the_kernel_does_not_fly_is_no_witness():
    # the kernel's own flight is a witness (defect 0); the same with 1 cm moved at one period is not
    import dataclasses

    from hil.oracle.problem import OracleAnswer, warm_start
    from hil.oracle.witness import witness_run
    from plant import kernel as K

    sc = scenario(**{"initial.speed_mps": 20.0})
    states, inputs, _ = warm_start(sc, "lqr", 200)
    flown = OracleAnswer(verdict="keepable", status="Solve_Succeeded", iterations=1, objective_m=float(abs(states[:, K.S_Y]).max()),
                         decel_mps2=2.0, horizon_s=2.0, states=states, inputs=inputs, warm_max_lateral_m=0.0)  # fmt: skip
    m = witness_run(sc, flown, solve_s=1.0, warm="lqr").metrics
    assert m["oracle_verdict"] == "keepable" and m["oracle_defect"] < 1e-12, (m["oracle_verdict"], m["oracle_defect"])
    moved = states.copy()
    moved[100, K.S_Y] += 0.01
    m = witness_run(sc, dataclasses.replace(flown, states=moved), solve_s=1.0, warm="lqr").metrics
    assert m["oracle_verdict"] == "not_converged" and abs(m["oracle_defect"] - 0.01) < 1e-3, (m["oracle_verdict"], m["oracle_defect"])


def test_ctrl_c_stops_the_oracle_with_130_and_writes_no_answer(tmp_path):
    import signal
    import time

    from tests.conftest import hil_start

    out = tmp_path / "oracle"
    # as from a terminal: a child of a background job (a CI runner's) inherits SIGINT ignored, and keeps it so
    run = hil_start("oracle", "--scenario", str(scenario_file(tmp_path, name="paper30", **{"initial.speed_mps": 30.0})), "--out", str(out),
                    preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # fmt: skip
    try:
        said = run.stderr.readline()
        assert said.startswith("hil oracle:"), said
        time.sleep(8.0)  # into the warm start or IPOPT: either way a stop, not an answer
        run.send_signal(signal.SIGINT)
        stdout, stderr = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert run.returncode == 130, (run.returncode, stdout[-1000:], stderr[-1000:])
    assert not (out / "metrics.json").exists() and "oracle:" not in stdout, stdout[-1000:]
