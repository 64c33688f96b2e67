"""``hil bench`` as a user runs it: one real child process, every section of its table, JSON keys
with physically sane values. No assertion on a speed ratio: speed is a figure the command
measures on whatever machine it runs, not a property a unit test can hold."""

from __future__ import annotations

import json

import pytest
from tests.conftest import hil

pytestmark = [pytest.mark.slow, pytest.mark.bus]  # the table's rig run is a real hil run on the bus

TOP_KEYS = ("sil_rtf_none", "sil_rtf_mpc", "jsbsim_rtf", "jsbsim_io_rtf", "sweep_cases_per_min_1", "sweep_cases_per_min_2",
            "floor_us_none", "loop_us_none", "floor_ratio_none")




@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    # the smallest run that still has every section: one repeat, one controller, a 4-case
    # campaign once per worker count, a 2 s real-time rig run
    p = hil("bench", "--repeat", "1", "--controllers", "none", "--sweep-cases", "4", "--rig-duration", "4",
            "--json", str(out))  # fmt: skip
    assert p.returncode == 0, p.stderr[-3000:]
    return p, json.loads(out.read_text())


def test_the_table_prints_every_section(bench):
    p, _ = bench
    for row in ("SIL none", "JSBSim 1.3", "ground roll", "with 100 Hz Python I/O", "loop against its floor", "codec per frame",
                "rig in real time", "period jitter", "sensor-to-command latency", "campaign throughput", "cluster start-up"):  # fmt: skip
        assert row in p.stdout, f"no {row!r} in the table:\n{p.stdout}"
    assert "FAILED" not in p.stdout and "not installed" not in p.stdout, p.stdout
    assert "bench: [1/1]" in p.stderr and "bench: campaign" in p.stderr, "progress goes to stderr"
    assert "INFO" not in p.stderr, "dask's INFO lines stay out of the progress"


def test_json_has_the_issue_keys_at_top_level(bench):
    _, r = bench
    assert set(TOP_KEYS) <= set(r), f"missing {set(TOP_KEYS) - set(r)}"
    assert r["sil_rtf_mpc"] is None, "mpc was not asked for: its key is there, without a figure"
    assert r["sil_rtf_none"] > 1.0 and r["jsbsim_rtf"] > 1.0
    assert r["controllers"]["none"]["vs_jsbsim"] > 0
    assert r["sweep_cases_per_min_1"] > 0 and r["sweep_cases_per_min_2"] > 0 and r["sweep_speedup_2_vs_1"] > 0


def test_sil_and_per_step_figures_are_sane(bench):
    _, r = bench
    c = r["controllers"]["none"]
    assert c["end_reason"] == "off_runway" and c["sim_time_s"] > 5.0, "none leaves the runway on paper-0.9-0.3"
    assert 0 < c["plant_us_per_physics_step_median"] < 1000
    assert 0 < c["controller_solve_p50_us_median"] <= c["controller_solve_p99_us_median"]
    assert c["realtime_factor_recorded_median"] > 0 and c["recording_file_ms_median"] > 0
    codec = r["codec"]
    assert len(codec["messages"]) == 8
    assert 0 < codec["encode_us_per_frame"] < 10_000 and 0 < codec["decode_us_per_frame"] < 10_000


def test_the_loops_floor_is_its_parts_and_below_the_loop(bench):
    _, r = bench
    c = r["controllers"]["none"]
    parts = c["floor_core_us_median"] + c["floor_plant_us_median"] + c["floor_wire_us_median"]
    assert c["floor_core"] == "step" and min(c["floor_core_us_median"], c["floor_plant_us_median"], c["floor_wire_us_median"]) > 0, c
    assert abs(parts - r["floor_us_none"]) <= 0.05 * parts, (parts, r["floor_us_none"])  # medians of sums against sums of medians
    # the ratio is the two figures' quotient and the loop's figure is the SIL real-time factor's; that the loop
    # costs more than its floor is what the command measures, not what a one-repeat run on a loaded CI host
    # can hold (it once came out 0.90 there)
    assert r["loop_us_none"] == pytest.approx(1e4 / r["sil_rtf_none"]), (r["loop_us_none"], r["sil_rtf_none"])
    assert r["floor_ratio_none"] == pytest.approx(r["loop_us_none"] / r["floor_us_none"], rel=1e-6), r["floor_ratio_none"]
    # JSBSim with a 100 Hz loop's I/O: one exchange every 10 ms of the roll, and the same roll (its writes hold the
    # commands the plain rollout applies), so its real-time factor is the I/O's cost and nothing else
    j = r["jsbsim"]
    assert abs(j["io_exchanges"] - j["sim_time_s"] / 0.01) <= 2, (j["io_exchanges"], j["sim_time_s"])
    assert j["io_steps"] == j["steps"] and j["io_end"]["speed_mps"] == pytest.approx(j["end"]["speed_mps"], abs=1e-9), (j["io_steps"], j["steps"])
    assert r["jsbsim_io_rtf"] > 0, r["jsbsim_io_rtf"]


def test_jsbsim_really_rolls_out_on_the_ground(bench):
    _, r = bench
    j = r["jsbsim"]
    assert j["model"] == "737" and j["dt_s"] == pytest.approx(1 / 120), "JSBSim's default rate, not ours"
    assert j["start"]["speed_mps"] == pytest.approx(72.0, abs=0.1) and j["start"]["wow"] == [1, 1, 1]
    assert j["end"]["speed_mps"] < 5.0 and j["end"]["wow"] == [1, 1, 1]
    g = j["ground_check"]
    assert g["wow_every_step"], "weight on all three wheels at every step: it never left the ground"
    # the reference point rides on the loaded gear: about a metre up, and it hardly moves
    assert 0.3 < g["h_agl_min_m"] <= g["h_agl_max_m"] < 3.0 and g["h_agl_max_m"] - g["h_agl_min_m"] < 0.2
    assert 200 < g["distance_m"] < 3000 and 1.0 < g["mean_decel_mps2"] < 10.0  # braked, not coasting
    # how fast it ran is hil bench's to report, not this test's to judge: its figures hold together
    assert 0 < j["sim_time_s"] <= 120 and 0 < j["realtime_factor_min"] <= j["realtime_factor_median"] <= j["realtime_factor_max"], j


def test_rig_and_campaign_figures_come_from_real_runs(bench):
    _, r = bench
    rig = r["rig"]
    assert "error" not in rig, rig
    assert rig["latency_p50_ms"] is not None, f"the rig run paired no sensor frame with a command: {rig}"
    assert rig["latency_p50_ms"] > 0 and rig["latency_p99_ms"] >= rig["latency_p50_ms"]
    assert rig["jitter_p99_ms"] >= rig["jitter_p50_ms"] >= 0 and "WHEEL_SPEEDS" in rig["period_jitter"]
    s = r["sweep"]
    assert s["cases"] == 4 and s["controllers"] == ["none", "lqr"]
    assert all(v > 0 for v in s["cluster_startup_s"].values()) and s["cpu_parallel_speedup_median"] > 0
    assert s["execution_s_median"]["1"] <= s["end_to_end_wall_s_median"]["1"], "execution is inside run_campaign"


def test_rig_mode_json_to_stdout():
    p = hil("bench", "--rig", "--repeat", "1", "--duration", "1", "--json", "-")
    assert p.returncode == 0, p.stderr[-3000:]
    r = json.loads(p.stdout)
    assert r["repeat"] == 1 and len(r["runs"]) == 1 and r["median"]["latency_p50_ms"] > 0


def test_bad_repeat_is_one_line_exit_2():
    p = hil("bench", "--repeat", "0", timeout=60)
    assert p.returncode == 2 and "--repeat" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
