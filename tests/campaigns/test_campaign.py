"""Campaigns (hil sweep): parsing and its one-line errors, the grid x Monte-Carlo expansion, and
real runs on dask (a LocalCluster, and a scheduler and worker started apart as processes)."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil.campaigns.engine import SilCase, run_sil_cases
from hil.campaigns.grid import TIMING_METRICS, open_campaign_folder, run_case
from hil.config.campaign import load_campaign, parse_campaign
from hil.config.scenario import load_scenario
from hil.errors import ConfigError
from hil.sil.loop import run_sil
from tests.conftest import HIL

DASK = str(Path(sys.executable).parent / "dask")

ENVELOPE = {
    "base": "paper-0.9-0.3",
    "controllers": ["lqr", "mpc"],
    "set": {"model.weathercock": True},
    "grid": {"surface.mu_right": [0.1, 0.2, 0.3], "wind.crosswind_mps": [-10.0, 0.0, 10.0]},
    "montecarlo": {"samples": 20, "seed": 7, "aircraft.mass_kg": {"uniform": [55000.0, 66000.0]},
                   "initial.heading_deg": {"normal": [0.0, 1.0]}},
}  # fmt: skip


def with_(doc: dict, **tables) -> dict:
    out = json.loads(json.dumps(doc))
    for name, value in tables.items():
        if value is None:
            out.pop(name, None)
        elif isinstance(value, dict) and isinstance(out.get(name), dict):
            out[name].update(value)
        else:
            out[name] = value
    return out


def error_of(doc: dict) -> str:
    with pytest.raises(ConfigError) as e:
        parse_campaign(doc, "c.toml")
    msg = str(e.value)
    assert "\n" not in msg, msg
    assert msg.startswith("c.toml: "), msg
    return msg


# --- parsing and validation ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "tables, needles",
    [
        ({"grid": {"surface.mu_rite": [0.1]}}, ["surface.mu_rite", "an unknown key"]),
        ({"set": {"aircraft.mass": 60000.0}}, ['set."aircraft.mass"', "an unknown key"]),
        ({"grid": {"surface.mu_right": [0.1, 1.5]}}, ['grid."surface.mu_right"', "[0.02, 1.2]", "1.5"]),
        ({"grid": {"surface.mu_right": 0.1}}, ['grid."surface.mu_right"', "non-empty array"]),
        ({"controllers": ["lqr", "pid"]}, ["controllers", "'pid'"]),
        ({"montecarlo": {"aircraft.mass_kg": {"uniform": [66000.0, 55000.0]}}}, ["uniform", "lo < hi", "66000"]),
        ({"montecarlo": {"initial.heading_deg": {"gauss": [0.0, 1.0]}}}, ["initial.heading_deg", "'gauss'"]),
        ({"montecarlo": {"initial.heading_deg": {"normal": [0.0, -1.0]}}}, ["normal", "sd > 0", "-1.0"]),
        ({"montecarlo": {"seed": -1}}, ["montecarlo.seed", "-1"]),
        ({"wind": 3}, ["wind", "an unknown key"]),
        ({"grid": {"initial.heading_deg": [0.0]}}, ['montecarlo."initial.heading_deg"', "also in [grid]"]),
        ({"grid": {"surface.mu_left,initial.speed_mps": [[0.9, 60.0], [0.5]]}}, ["surface.mu_left, initial.speed_mps", "2 values each"]),
        ({"grid": {"surface.mu_left,initial.speed_mps": [[0.9, 60.0], [0.9, 60.0]]}}, ["each value once"]),
        ({"grid": {"surface.mu_left,surface.mu_rite": [[0.9, 0.1]]}}, ["surface.mu_rite", "an unknown key"]),
    ],
)
def test_bad_campaigns_are_one_line_naming_file_key_value(tables, needles):
    msg = error_of(with_(ENVELOPE, **tables))
    for n in needles:
        assert n in msg, f"{n!r} not in {msg!r}"


def test_a_draw_outside_the_scenario_bounds_is_rejected_at_load_naming_the_sample():
    doc = with_(ENVELOPE, montecarlo={"initial.heading_deg": {"normal": [0.0, 40.0]}})
    msg = error_of(doc)
    m = re.search(r'montecarlo\."initial\.heading_deg": expected a number in \[-30, 30\] at .*, got sample (\d+): '
                  r"(-?[\d.]+)", msg)  # fmt: skip
    assert m, msg
    assert abs(float(m.group(2))) > 30, msg


def test_crosswind_without_weathercock_names_the_campaign_key():
    msg = error_of(with_(ENVELOPE, set=None))
    assert 'grid."wind.crosswind_mps"' in msg and "weathercock" in msg, msg


def test_unreadable_files_are_one_line(tmp_path):
    with pytest.raises(ConfigError, match=r"^nope\.toml: file: "):
        load_campaign("nope.toml")
    bad = tmp_path / "c.toml"
    bad.write_text('base = "no-such-scenario"\ncontrollers = ["lqr"]\n')
    with pytest.raises(ConfigError, match="no-such-scenario: file: ") as e:
        load_campaign(str(bad))
    assert "\n" not in str(e.value)


def test_cli_error_is_one_line_exit_2(tmp_path):
    bad = tmp_path / "c.toml"
    bad.write_text('base = "paper-0.9-0.3"\ncontrollers = ["lqr"]\n[grid]\n"surface.mu_right" = [9.0]\n')
    p = subprocess.run(HIL + ["sweep", str(bad), "--out", str(tmp_path / "o")], capture_output=True, text=True,
                       timeout=60)  # fmt: skip
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and 'grid."surface.mu_right"' in lines[0] and "9.0" in lines[0], p.stderr
    assert not (tmp_path / "o").exists()


# --- expansion --------------------------------------------------------------------------------


def test_grid_times_montecarlo_times_controllers():
    c = parse_campaign(ENVELOPE, "c.toml")
    assert len(c.cases) == 3 * 3 * 20 * 2, len(c.cases)
    ids = [k.case_id for k in c.cases]
    assert len(set(ids)) == len(ids), "case ids collide"
    # every grid point has every sample, each with both controllers
    combos = {(k.point, k.sample, k.controller) for k in c.cases}
    assert len(combos) == len(c.cases)
    mass = [dict(k.params)["aircraft.mass_kg"] for k in c.cases]
    assert all(55000.0 <= m <= 66000.0 for m in mass), (min(mass), max(mass))
    # the case's values reached its scenario
    k = c.cases[-1]
    p = dict(k.params)
    assert k.scenario.plant.aircraft.mass_kg == p["aircraft.mass_kg"]
    assert k.scenario.plant.runway.mu_right == p["surface.mu_right"] == 0.3
    assert k.scenario.plant.crosswind_mps == p["wind.crosswind_mps"] == 10.0
    assert math.isclose(math.degrees(k.scenario.plant.initial_heading_rad), p["initial.heading_deg"])


def test_without_montecarlo_and_without_grid():
    assert len(parse_campaign(with_(ENVELOPE, montecarlo=None), "c.toml").cases) == 9 * 2
    only_mc = parse_campaign(with_(ENVELOPE, grid=None), "c.toml")
    assert len(only_mc.cases) == 20 * 2 and {k.point for k in only_mc.cases} == {0}


def test_draws_repeat_for_a_seed_and_ids_are_stable():
    a, b = parse_campaign(ENVELOPE, "c.toml"), parse_campaign(ENVELOPE, "elsewhere.toml")
    assert [k.case_id for k in a.cases] == [k.case_id for k in b.cases]
    assert [k.params for k in a.cases] == [k.params for k in b.cases]
    other = parse_campaign(with_(ENVELOPE, montecarlo={"seed": 8}), "c.toml")
    heading = lambda c: [dict(k.params)["initial.heading_deg"] for k in c.cases]  # noqa: E731
    assert heading(other) != heading(a)
    # a key's draws come from its own stream: dropping the other key leaves them as they were
    mc = dict(ENVELOPE["montecarlo"])
    del mc["aircraft.mass_kg"]
    fewer = parse_campaign(with_(ENVELOPE, montecarlo=None) | {"montecarlo": mc}, "c.toml")
    assert heading(fewer) == heading(a)
    # the id names physics and controller, not the campaign's layout: reordered controllers and
    # grid values give the same set of ids
    shuffled = with_(ENVELOPE, controllers=["mpc", "lqr"], grid={"surface.mu_right": [0.3, 0.1, 0.2]})
    assert {k.case_id for k in parse_campaign(shuffled, "c.toml").cases} == {k.case_id for k in a.cases}


def test_a_run_sil_exception_is_recorded_not_raised():
    case = parse_campaign(with_(ENVELOPE, montecarlo=None), "c.toml").cases[0]
    broken = dataclasses.replace(case, controller="no-such-controller")  # run_sil itself raises
    rec = run_case(broken)
    assert rec["status"] == "error" and "no-such-controller" in rec["error"], rec


def test_a_different_campaign_in_the_folder_is_refused(tmp_path):
    c = parse_campaign(ENVELOPE, "c.toml")
    (tmp_path / "campaign.json").write_text(json.dumps({"fingerprint": "something else"}))
    (tmp_path / "cases").mkdir()
    with pytest.raises(ConfigError, match="holds a different campaign") as e:
        open_campaign_folder(tmp_path, c, force=False, command="test")
    assert "\n" not in str(e.value)
    assert (tmp_path / "cases").exists()
    assert open_campaign_folder(tmp_path, c, force=True, command="test") is False
    assert not (tmp_path / "cases").exists()


def test_the_same_campaign_from_other_code_is_refused(tmp_path):
    """Resuming after an edit to plant/ or controllers/ would put two versions' results in one
    table: refused with one line naming both code fingerprints; the same code resumes."""
    from plant.jit import code_fingerprint

    c = parse_campaign(ENVELOPE, "c.toml")
    (tmp_path / "cases").mkdir()
    (tmp_path / "campaign.json").write_text(json.dumps({"fingerprint": c.fingerprint, "code": "0123456789abcdef"}))
    with pytest.raises(ConfigError, match="other plant/controller code: 0123456789abcdef, now " + code_fingerprint()) as e:
        open_campaign_folder(tmp_path, c, force=False, command="test")
    assert "\n" not in str(e.value)
    (tmp_path / "campaign.json").write_text(json.dumps({"fingerprint": c.fingerprint, "code": code_fingerprint()}))
    assert open_campaign_folder(tmp_path, c, force=False, command="test") is True


def test_builtin_example_loads():
    c = load_campaign("example")
    assert len(c.cases) == 3 * 3 * 3 * 2 and c.controllers == ("lqr", "mpc")


def test_a_zipped_grid_axis_moves_its_keys_together():
    """Both orientations of a split as one axis: [mu_left, mu_right] pairs, not their product."""
    c = parse_campaign({"base": "paper-0.9-0.3", "controllers": ["none"],
                        "grid": {"surface.mu_left,surface.mu_right": [[0.9, 0.1], [0.1, 0.9], [0.5, 0.5]],
                                 "initial.heading_deg": [0.0, 1.0]}}, "t.toml")  # fmt: skip
    got = [(k.scenario.plant.runway.mu_left, k.scenario.plant.runway.mu_right, round(math.degrees(k.scenario.plant.initial_heading_rad), 9))
           for k in c.cases]  # fmt: skip
    assert got == [(0.9, 0.1, 0.0), (0.9, 0.1, 1.0), (0.1, 0.9, 0.0), (0.1, 0.9, 1.0), (0.5, 0.5, 0.0), (0.5, 0.5, 1.0)]
    assert c.grid_keys == ["surface.mu_left", "surface.mu_right", "initial.heading_deg"]
    assert c.grid_values("surface.mu_left") == [0.1, 0.5, 0.9]


def test_builtin_envelope_is_issue_11s():
    """mu_left in {0.9, 0.7, 0.5} as the dry side, the other from 0.05 up to it, both
    orientations; at least 1000 cases per controller, all five; weathercock on."""
    c = load_campaign("envelope")
    assert set(c.controllers) == {"none", "pilot", "lqr", "mpc-paper", "mpc"}
    pairs = {(k.scenario.plant.runway.mu_left, k.scenario.plant.runway.mu_right) for k in c.cases}
    for dry in (0.9, 0.7, 0.5):
        for wet in (0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9):
            if wet <= dry:
                assert (dry, wet) in pairs and (wet, dry) in pairs, (dry, wet)
    assert all(len([k for k in c.cases if k.controller == n]) >= 1000 for n in c.controllers)
    assert all(k.scenario.plant.weathercock for k in c.cases)
    assert set(c.mc_keys) >= {"initial.speed_mps", "braking.target_decel_mps2", "wind.crosswind_mps",
                              "initial.lateral_offset_m", "initial.heading_deg", "aircraft.mass_kg"}  # fmt: skip


def test_builtin_robustness_is_the_must_show_envelope():
    """Issue 10's must-show: at least 500 cases over mu_right x crosswind (weathercock on) x
    initial heading, for lqr and mpc; found by name as ``hil sweep robustness`` finds it."""
    c = load_campaign("robustness")
    assert c.source == "builtin:robustness" and c.controllers == ("lqr", "mpc")
    assert c.grid_keys == ["surface.mu_right", "wind.crosswind_mps", "initial.heading_deg"]
    assert dict(c.fixed) == {"model.weathercock": True}
    assert len(c.cases) >= 500, len(c.cases)
    assert all(k.scenario.plant.weathercock for k in c.cases)
    assert len({k.scenario.plant.crosswind_mps for k in c.cases}) == 7
    assert len({k.point for k in c.cases}) * 2 == len(c.cases)  # a grid: every point with both controllers


# --- real runs on dask (slow) -------------------------------------------------------------------

TINY = """\
base = "paper-0.9-0.3"
controllers = ["lqr", "none"]
[set]
"sim.max_time_s" = 3.0
[grid]
"surface.mu_right" = [0.2, 0.3]
"initial.lateral_offset_m" = [0.0, 1.0]
[montecarlo]
samples = 1
seed = 3
"initial.heading_deg" = { normal = [0.0, 1.0] }
"""  # 2 x 2 grid x 1 sample x 2 controllers = 8 cases of 3 simulated seconds


def sweep(campaign: Path, out: Path, dask: str, *extra: str) -> subprocess.CompletedProcess:
    p = subprocess.run(HIL + ["sweep", str(campaign), "--out", str(out), "--dask", dask, *extra],
                       capture_output=True, text=True, timeout=180)  # fmt: skip
    return p


def counts(stdout: str) -> tuple[int, int, int]:
    m = re.search(r"ran (\d+), reused (\d+), errors (\d+)", stdout)
    assert m, stdout
    return int(m.group(1)), int(m.group(2)), int(m.group(3))


def table(path: Path) -> dict[tuple[str, str], dict]:
    with open(path, newline="") as fh:
        return {(r["case_id"], r["controller"]): r for r in csv.DictReader(fh)}


def comparable(row: dict) -> dict:
    return {k: v for k, v in row.items() if k not in TIMING_METRICS}


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("campaign")
    (d / "tiny.toml").write_text(TINY)
    p = sweep(d / "tiny.toml", d / "out", "local:2")
    assert p.returncode == 0, p.stderr[-3000:]
    return d, p


@pytest.mark.slow
def test_tiny_campaign_on_local_cluster_writes_table_plots_summary_equal_to_run_sil(local_run):
    import pyarrow.parquet as pq

    d, p = local_run
    out = d / "out"
    assert counts(p.stdout) == (8, 0, 0), p.stdout
    for name in ("results.parquet", "results.csv", "summary.md", "max_abs_lateral.png", "exit_share.png",
                 "exit_share_by_axis.png"):  # fmt: skip
        assert (out / name).stat().st_size > 0, name
    assert len(list((out / "cases").glob("*.json"))) == 8
    pt = pq.read_table(out / "results.parquet").to_pylist()
    assert len(pt) == 8 and {r["status"] for r in pt} == {"ok"}, [(r["case_id"], r["error"]) for r in pt]
    summary = (out / "summary.md").read_text()
    assert "| 1 |" in summary and "| 2 |" in summary and "lqr" in summary and "none" in summary, summary

    campaign = load_campaign(str(d / "tiny.toml"))
    by_id = {r["case_id"]: r for r in pt}
    for case in campaign.cases:
        want = run_sil(case.scenario, case.controller).metrics
        got = by_id[case.case_id]
        for k, v in want.items():
            if k in TIMING_METRICS:
                continue
            col = "run_status" if k == "status" else k  # the row's status is the case's (ok, error)
            cell = json.loads(got[col]) if isinstance(v, dict) else got[col]  # a per-name count is a cell's JSON text
            assert cell == v, f"{case.case_id} {case.controller} {k}: campaign {got[col]!r}, run_sil {v!r}"
        for k, v in case.params:
            assert got[k] == v, (k, got[k], v)


@pytest.mark.slow
def test_resume_runs_only_the_missing_cases(local_run, tmp_path):
    d, _ = local_run
    out = d / "out"
    files = sorted((out / "cases").glob("*.json"))
    before = {f.name: f.stat().st_mtime_ns for f in files}
    old = table(out / "results.csv")
    for f in files[:3]:
        f.unlink()
    p = sweep(d / "tiny.toml", out, "local:2")
    assert p.returncode == 0, p.stderr[-3000:]
    assert counts(p.stdout) == (3, 5, 0), p.stdout
    assert "(resumed)" in p.stdout, p.stdout
    for f in files[3:]:
        assert f.stat().st_mtime_ns == before[f.name], f"{f.name} was rewritten"
    new = table(out / "results.csv")
    assert {k: comparable(v) for k, v in new.items()} == {k: comparable(v) for k, v in old.items()}
    p = sweep(d / "tiny.toml", out, "local:2")
    assert counts(p.stdout) == (0, 8, 0), p.stdout
    # a changed campaign is refused on this folder, before anything runs
    changed = d / "changed.toml"
    changed.write_text(TINY.replace("seed = 3", "seed = 4"))
    p = sweep(changed, out, "local:2")
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "holds a different campaign" in p.stderr, p.stderr
    assert len(list((out / "cases").glob("*.json"))) == 8


def alive_in_group(pgid: int) -> list[int]:
    """Processes of the group that still run (a zombie is dead: it only waits to be reaped)."""
    alive = []
    for d in Path("/proc").iterdir():
        try:
            stat = (d / "stat").read_text()
        except (OSError, ValueError):
            continue
        fields = stat[stat.rindex(")") + 2:].split()  # after "pid (comm) ": state, ppid, pgrp, ...
        if d.name.isdigit() and int(fields[2]) == pgid and fields[0] != "Z":
            alive.append(int(d.name))
    return alive


def assert_group_gone(proc: subprocess.Popen, what: str) -> None:
    """Within 10 s no process of ``proc``'s group runs any more."""
    deadline = time.monotonic() + 10
    while alive_in_group(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not alive_in_group(proc.pid), f"processes of the {what} sweep still run"


def kill_group(proc: subprocess.Popen) -> None:
    """What a test started and left running: SIGKILL to its whole group."""
    if proc.poll() is None or alive_in_group(proc.pid):
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(30)


@pytest.mark.slow
def test_a_sweep_killed_part_way_resumes_with_only_the_missing_cases(local_run, tmp_path):
    """SIGKILL to the whole campaign (hil sweep, its scheduler, its workers) part-way through:
    the restart runs exactly the cases that have no file, leaves the others' files as they
    were, and its table equals the uninterrupted run's."""
    d, _ = local_run
    out = tmp_path / "killed"
    log = open(tmp_path / "killed.log", "w")
    proc = subprocess.Popen(HIL + ["sweep", str(d / "tiny.toml"), "--out", str(out), "--dask", "local:1"],
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 90
        while len(list((out / "cases").glob("*.json"))) < 3:  # of 8; one worker runs them one by one
            assert proc.poll() is None, "the sweep ended before it was killed: " + (tmp_path / "killed.log").read_text()
            assert time.monotonic() < deadline, (tmp_path / "killed.log").read_text()
            time.sleep(0.005)
        os.killpg(proc.pid, signal.SIGKILL)
        assert proc.wait(30) == -signal.SIGKILL
        assert_group_gone(proc, "killed")
    finally:
        kill_group(proc)
        log.close()
    kept = {f.name: (f.stat().st_mtime_ns, f.read_bytes()) for f in (out / "cases").glob("*.json")}
    assert 0 < len(kept) < 8, f"killed with {len(kept)} of 8 cases done: not part-way"
    assert not (out / "results.csv").exists()

    p = sweep(d / "tiny.toml", out, "local:1")
    assert p.returncode == 0, p.stderr[-3000:]
    assert counts(p.stdout) == (8 - len(kept), len(kept), 0), p.stdout
    assert "(resumed)" in p.stdout, p.stdout
    ran = re.findall(r"^\[\d+/8\] ([0-9a-f]{16}) ", p.stderr, re.M)  # one line a case without a terminal
    everything = {f"{k.case_id}.json" for k in load_campaign(str(d / "tiny.toml")).cases}
    assert sorted(f"{i}.json" for i in ran) == sorted(everything - set(kept)), p.stderr
    for name, (mtime, content) in kept.items():
        f = out / "cases" / name
        assert (f.stat().st_mtime_ns, f.read_bytes()) == (mtime, content), f"{name} was rewritten"
    whole = {k: comparable(v) for k, v in table(d / "out" / "results.csv").items()}
    assert {k: comparable(v) for k, v in table(out / "results.csv").items()} == whole


@pytest.mark.slow
def test_a_sweep_sent_sigterm_says_so_and_leaves_no_process(local_run, tmp_path):
    """SIGTERM to ``hil sweep`` alone (not its group): it shuts its workers down, says how many
    cases are on disk and that the same command resumes, and exits 143."""
    d, _ = local_run
    out = tmp_path / "termed"
    proc = subprocess.Popen(HIL + ["sweep", str(d / "tiny.toml"), "--out", str(out), "--dask", "local:1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 90
        while not list((out / "cases").glob("*.json")):
            assert proc.poll() is None and time.monotonic() < deadline, "the sweep ended or stalled before SIGTERM"
            time.sleep(0.005)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 128 + signal.SIGTERM, err[-2000:]
        on_disk = len(list((out / "cases").glob("*.json")))
        assert f"stopped by SIGTERM with {on_disk} of 8 cases on disk" in err, err[-2000:]
        assert "the same command resumes" in err, err[-2000:]
        assert_group_gone(proc, "stopped")
    finally:
        kill_group(proc)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop(proc: subprocess.Popen) -> None:
    """SIGTERM to a child this test started (its own session), then SIGKILL to what is left of
    its process group: a ``dask worker`` has a nanny and a worker process below it."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    if alive_in_group(proc.pid):
        os.killpg(proc.pid, signal.SIGKILL)


@pytest.mark.slow
def test_a_scheduler_started_apart_gives_the_same_table(local_run, tmp_path):
    """``dask scheduler`` and ``dask worker`` as processes of their own, on loopback only: the
    campaign's table equals a ``--dask local:1`` run's (and the fixture's ``local:2``)."""
    d, _ = local_run
    one = sweep(d / "tiny.toml", tmp_path / "local1", "local:1")
    assert one.returncode == 0 and counts(one.stdout) == (8, 0, 0), one.stderr[-3000:]
    port = free_port()
    log = open(tmp_path / "dask.log", "w")
    loopback = ["--no-dashboard", "--dashboard-address", "127.0.0.1:0"]  # its health routes too
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port), *loopback],
                              stdout=log, stderr=subprocess.STDOUT, start_new_session=True)]  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while True:  # the scheduler is up once it accepts a connection
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert procs[0].poll() is None and time.monotonic() < deadline, (tmp_path / "dask.log").read_text()
                time.sleep(0.2)
        procs.append(subprocess.Popen([DASK, "worker", f"tcp://127.0.0.1:{port}", "--nthreads", "1", "--nworkers", "1",
                                       "--host", "127.0.0.1", *loopback],
                                      stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path,
                                      start_new_session=True))  # fmt: skip
        p = sweep(d / "tiny.toml", tmp_path / "remote", f"tcp://127.0.0.1:{port}")
        assert p.returncode == 0, p.stderr[-3000:] + (tmp_path / "dask.log").read_text()[-3000:]
        assert counts(p.stdout) == (8, 0, 0), p.stdout
    finally:
        for proc in reversed(procs):
            stop(proc)
        log.close()
    remote = {k: comparable(v) for k, v in table(tmp_path / "remote" / "results.csv").items()}
    for name, other in (("local:1", tmp_path / "local1"), ("local:2", d / "out")):
        local = {k: comparable(v) for k, v in table(other / "results.csv").items()}
        assert remote.keys() == local.keys(), name
        for k in local:
            diff = {c: (local[k][c], remote[k].get(c)) for c in local[k] if local[k][c] != remote[k].get(c)}
            assert not diff, f"{k}: {name} vs scheduler: {diff}"


@pytest.mark.slow
def test_sil_cases_on_dask_come_back_whole_as_run_sil_gives_them():
    """hil compare's and hil sweep-m's cases on the engine: the whole RunResult (every series,
    metrics, diagnostics) equal to an in-process run_sil, bit for bit, but for the clock's."""
    import numpy as np

    from controllers.mpc_paper import MpcPaperTuning

    def same(a, b) -> bool:  # one value, or a diagnostics' field: floats, strings, arrays
        a, b = np.asarray(a), np.asarray(b)
        return np.array_equal(a, b, equal_nan=a.dtype.kind == "f" and b.dtype.kind == "f")

    sc = dataclasses.replace(load_scenario("paper-0.9-0.3"), max_time_s=3.0)
    cases = [SilCase("lqr", sc, "lqr", diagnostics=True), SilCase("mpc", sc, "mpc", diagnostics=True),
             SilCase("M=1", sc, "mpc-paper", {"tuning": MpcPaperTuning(weight_m=1.0)})]  # fmt: skip
    got = run_sil_cases(cases, dask="local:2", quiet=True)
    assert list(got) == ["lqr", "mpc", "M=1"]
    for case in cases:
        want = run_sil(sc, case.controller, controller_options=case.options, diagnostics=case.diagnostics)
        res = got[case.label]
        assert res.end_reason == want.end_reason and res.series.keys() == want.series.keys()
        for k in want.series:
            if k != "solve_time_us":  # the controller's wall-clock solve time
                assert same(res.series[k], want.series[k]), (case.label, k)
        assert {k: v for k, v in res.metrics.items() if k not in TIMING_METRICS} == {
            k: v for k, v in want.metrics.items() if k not in TIMING_METRICS}, case.label  # fmt: skip
        if want.diagnostics is None:
            assert res.diagnostics is None, case.label
        else:
            assert len(res.diagnostics) == len(want.diagnostics) > 0, case.label
            for r, w in zip(res.diagnostics, want.diagnostics, strict=False):
                bad = [f.name for f in dataclasses.fields(w) if not same(getattr(r, f.name), getattr(w, f.name))]
                assert not bad, (case.label, bad)


@pytest.mark.slow
def test_a_failing_case_is_recorded_and_the_campaign_goes_on(tmp_path):
    from hil.campaigns.grid import run_campaign, write_outputs

    c = load_campaign("example")
    c = dataclasses.replace(c, cases=(dataclasses.replace(c.cases[0], controller="no-such-controller"),
                                      dataclasses.replace(c.cases[1], scenario=dataclasses.replace(
                                          c.cases[1].scenario, max_time_s=1.0))))  # fmt: skip
    report = run_campaign(c, tmp_path, dask="local:1", quiet=True)
    assert (report.ran, report.errors) == (2, 1), report
    statuses = {r["controller"]: (r["status"], r["error"]) for r in report.rows}
    assert statuses["no-such-controller"][0] == "error" and "no-such-controller" in statuses["no-such-controller"][1]
    assert statuses["mpc"] == ("ok", None), statuses
    write_outputs(c, report, tmp_path)
    assert "## Errors (1)" in (tmp_path / "summary.md").read_text()
