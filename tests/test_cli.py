"""The ``hil`` command line as a user meets it: real child processes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from tests.conftest import hil

REQUIRED_KEYS = {
    "scenario", "controller", "left_runway", "exit_distance_m", "max_abs_lateral_m", "rms_lateral_m",
    "max_abs_heading_deg", "max_abs_sideslip_deg", "max_abs_rudder_deg", "max_abs_yaw_moment_Nm", "min_tlc_s",
    "stop_distance_m", "stop_time_s", "max_slip_left", "max_slip_right", "sim_time_s", "wall_time_s", "realtime_factor",
}  # fmt: skip




@pytest.mark.slow
def test_sil_writes_a_run_folder(tmp_path):
    p = hil("sil", "--scenario", "paper-0.9-0.3", "--controller", "none", "--out", str(tmp_path / "run"), plot=True)
    assert p.returncode == 0, p.stderr
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert REQUIRED_KEYS <= set(metrics), f"missing {REQUIRED_KEYS - set(metrics)}"
    assert metrics["left_runway"] is True and metrics["controller"] == "none"
    header = (tmp_path / "run" / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert {"t_s", "x_m", "y_m", "heading_deg", "rudder_deg", "slip_left"} <= set(header)
    png = (tmp_path / "run" / "plot.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000


def test_bad_scenario_value_is_one_line_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[surface]\nmu_left = "wet"\nmu_right = 0.3\n')
    p = hil("sil", "--scenario", str(bad), "--out", str(tmp_path / "o"))
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.toml" in lines[0] and "surface.mu_left" in lines[0] and "'wet'" in lines[0], p.stderr
    assert not (tmp_path / "o").exists(), "a rejected scenario must not leave a run folder"


def test_unknown_scenario_and_controller_are_exit_2(tmp_path):
    p = hil("sil", "--scenario", "no-such-runway", "--out", str(tmp_path / "o"))
    assert p.returncode == 2 and "paper-0.9-0.3" in p.stderr, p.stderr
    p = hil("sil", "--scenario", "paper-0.9-0.3", "--controller", "autopilot", "--out", str(tmp_path / "o"))
    assert p.returncode == 2 and "autopilot" in p.stderr and "none" in p.stderr, p.stderr


def test_debug_shows_the_traceback(tmp_path):
    p = hil("sil", "--debug", "--scenario", "no-such-runway", "--out", str(tmp_path / "o"))
    assert p.returncode != 0 and "Traceback" in p.stderr


def test_help_lists_every_subcommand_and_each_has_a_module_and_a_help_of_its_own():
    import argparse

    from hil.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    names = sorted(sub.choices)
    p = hil("--help")
    assert p.returncode == 0, p.stderr
    listed = [n for n in names if f"    {n} " in p.stdout or f"    {n}\n" in p.stdout]
    assert listed == names, f"hil --help does not list {sorted(set(names) - set(listed))}:\n{p.stdout}"
    commands = Path(__file__).resolve().parents[1] / "hil" / "commands"
    for name in names:
        assert (commands / f"{name.replace('-', '_')}.py").is_file(), f"hil {name}: no module hil/commands/{name.replace('-', '_')}.py"
        text = sub.choices[name].format_help()
        assert text.startswith(f"usage: hil {name}") and "--debug" in text, text
        description = sub.choices[name].description or ""
        assert len(description.split()) >= 8, f"hil {name} --help says too little to a newcomer: {description!r}"


@pytest.mark.slow
def test_compare_writes_figure_table_and_run_folders(tmp_path):
    out = tmp_path / "cmp"
    p = hil("compare", "--scenario", "paper-0.9-0.3", "--controllers", "none,lqr", "--out", str(out))
    assert p.returncode == 0, p.stderr
    table = (out / "compare.md").read_text().splitlines()
    rows = [line for line in table if line.startswith("| none") or line.startswith("| lqr")]
    assert len(rows) == 2, table
    assert "| none | True |" in rows[0] and "| lqr | False |" in rows[1], rows
    assert (out / "compare.png").read_bytes()[:4] == b"\x89PNG"
    both = json.loads((out / "metrics.json").read_text())
    assert set(both) - {"run_id"} == {"none", "lqr"} and (out / "lqr" / "timeseries.csv").exists()


def test_compare_rejects_unknown_controller(tmp_path):
    p = hil("compare", "--controllers", "none,autopilot", "--out", str(tmp_path / "c"))
    assert p.returncode == 2 and "autopilot" in p.stderr, p.stderr


@pytest.mark.slow
def test_sweep_m_writes_table_and_plot(tmp_path):
    p = hil("sweep-m", "--values", "0,1", "--out", str(tmp_path / "m"))
    assert p.returncode == 0, p.stderr
    csv_rows = (tmp_path / "m" / "sweep_m.csv").read_text().splitlines()
    assert csv_rows[0].startswith("M,min_tlc_s") and len(csv_rows) == 3, csv_rows
    assert (tmp_path / "m" / "sweep_m.png").read_bytes()[:4] == b"\x89PNG"
    p = hil("sweep-m", "--values", "0,-1", "--out", str(tmp_path / "m2"))
    assert p.returncode == 2 and "--values" in p.stderr
