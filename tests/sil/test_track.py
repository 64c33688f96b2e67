"""``--controller track:DIR``: what the oracle proves, the rig's own plant does. The full-state
tracker (time-varying LQR about the optimal trajectory, ``controllers.track``) follows the
oracle's answer in ``hil sil``, through the wire's quantisation, within 5 cm; from a displaced
touchdown it brings the aircraft back onto the trajectory, where the oracle's commands replayed
open loop drift away; and where it cannot be what it claims, it is refused in one line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hil.artefacts.folder import read_timeseries
from plant import kernel as K
from tests.conftest import hil, scenario, scenario_file
from tests.sil.conftest import PAPER30

pytestmark = pytest.mark.slow  # IPOPT solves of whole stops: tens of seconds each

FOLLOW_M = 0.05  # the bound on the tracked run's distance from the oracle's trajectory
MAX_Y_M = 0.1  # and on the difference of their max |y|


def test_the_tracker_follows_the_oracles_trajectory_in_the_rigs_plant(paper30, tmp_path):
    folder, _, file = paper30
    out = tmp_path / "track"
    p = hil("sil", "--scenario", str(file), "--controller", f"track:{folder}", "--out", str(out), "--no-plot", ok=True, timeout=300)
    oracle, tracked = read_timeseries(folder / "timeseries.csv"), read_timeseries(out / "timeseries.csv")
    m, mo = json.loads((out / "metrics.json").read_text()), json.loads((folder / "metrics.json").read_text())
    assert m["controller"] == "track" and m["end_reason"] == "stopped" and not m["status_reason"], (m["end_reason"], m["status_reason"], p.stdout)
    n = min(len(oracle["t_s"]), len(tracked["t_s"]))
    assert abs(len(oracle["t_s"]) - len(tracked["t_s"])) <= 2, f"stopped at period {len(tracked['t_s'])}, the oracle at {len(oracle['t_s'])}"
    apart = np.hypot(tracked["x_m"][:n] - oracle["x_m"][:n], tracked["y_m"][:n] - oracle["y_m"][:n])
    assert apart.max() <= FOLLOW_M, f"the tracked run is {apart.max():.4f} m from the oracle's at t {tracked['t_s'][apart.argmax()]:.2f} s"
    gap = abs(m["max_abs_lateral_m"] - mo["max_abs_lateral_m"])
    assert gap <= MAX_Y_M, f"max |y| tracked {m['max_abs_lateral_m']:.4f} m, oracle {mo['max_abs_lateral_m']:.4f} m"


def test_from_a_displaced_touchdown_feedback_brings_it_back_where_open_loop_drifts(paper30):
    from hil.oracle.problem import fly
    from hil.oracle.tracking import load_reference
    from hil.sil.loop import run_sil

    folder, _, _ = paper30
    ref = load_reference(folder)
    moved = scenario(**PAPER30, **{"initial.lateral_offset_m": 0.5, "initial.heading_deg": 0.5})
    run = run_sil(moved, f"track:{folder}")
    n = min(len(run.series["t_s"]), len(ref.states))
    off = np.abs(run.series["y_m"][:n] - ref.states[:n, K.S_Y])
    late = n // 2  # after half the stop: back on the trajectory
    assert off[late:].max() <= FOLLOW_M, f"tracked: {off[late:].max():.3f} m off the trajectory in the second half of the stop"
    assert off.max() <= 1.0, f"tracked: {off.max():.3f} m off at worst, from 0.5 m at touchdown"
    drift = np.abs(fly(moved, ref.inputs)[:, K.S_Y] - ref.states[:, K.S_Y])
    assert drift[late:].min() > 10 * off[late:].max(), (
        f"open loop {drift[late:].min():.3f} m off at least in the second half, tracked {off[late:].max():.4f} m at most")


def test_track_is_refused_where_it_cannot_be_what_it_says(paper30, tmp_path):
    folder, _, file = paper30
    cases = {  # argv -> what the one line must name
        ("run", "--scenario", str(file), "--controller", f"track:{folder}", "--out", str(tmp_path / "r")): "hil sil",
        ("sil", "--scenario", str(file), "--controller", f"track:{tmp_path / 'none'}", "--out", str(tmp_path / "s")): "oracle.npz",
        ("sil", "--scenario", str(scenario_file(tmp_path, name="dry", **{"surface.mu_right": 0.9})), "--controller",
         f"track:{folder}", "--out", str(tmp_path / "d")): "mu 0.9/0.3",
    }  # fmt: skip
    for argv, named in cases.items():
        p = hil(*argv, timeout=120)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and named in lines[0], (argv[0], p.returncode, p.stderr[-1500:])
        assert not any((tmp_path / d / "metrics.json").exists() for d in "rsd"), argv


def test_compare_overlays_the_oracle_and_gives_each_controllers_gap(paper30, tmp_path):
    from hil.recording.read import entity_rows

    folder, _, file = paper30
    out = tmp_path / "cmp"
    p = hil("compare", "--scenario", str(file), "--controllers", f"lqr,track:{folder}", "--oracle", str(folder), "--dask", "local:1",
            "--out", str(out), ok=True, timeout=600)  # fmt: skip
    best = json.loads((folder / "metrics.json").read_text())["max_abs_lateral_m"]
    runs = json.loads((out / "metrics.json").read_text())
    assert set(runs) >= {"lqr", "track", "oracle"} and runs["oracle"]["oracle_verdict"] == "keepable", sorted(runs)
    page = (out / "compare.md").read_text()
    for name in ("lqr", "track"):
        gap = runs[name]["max_abs_lateral_m"] - best
        assert f"- {name}: {runs[name]['max_abs_lateral_m']:.3f} m, {gap:+.3f} m" in page, page[-800:]
    assert runs["track"]["max_abs_lateral_m"] - best <= MAX_Y_M and "oracle" in p.stdout, p.stdout[-800:]
    rows = entity_rows(out / "recording.rrd")
    assert any(k.startswith("oracle/") for k in rows) and any(k.startswith("lqr/") for k in rows), sorted(rows)[:20]
    for bad, named in ((out / "lqr", "no oracle_verdict"), (tmp_path / "none", "metrics.json")):
        q = hil("compare", "--scenario", str(file), "--controllers", "none", "--oracle", str(bad), "--out", str(tmp_path / "c2"), timeout=120)
        assert q.returncode == 2 and len(q.stderr.strip().splitlines()) == 1 and named in q.stderr and "--oracle" in q.stderr, q.stderr
    q = hil("compare", "--controllers", "none", "--oracle", str(folder), "--out", str(tmp_path / "c3"), timeout=120)
    assert q.returncode == 2 and "paper30" in q.stderr and not (tmp_path / "c3" / "metrics.json").exists(), q.stderr
