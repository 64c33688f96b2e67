"""Recordings read back with rerun's own reader: one recording id, every signal under its
documented path with the rows its rate and the run's length imply, the layout stored, and
``rerun rrd verify`` passing, for SIL, compare and bus runs, and for a bus run that loses its
controller to SIGKILL half-way."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from collections import Counter
from pathlib import Path

import can
import numpy as np
import pytest

from hil.bus.codec import RigCodec
from hil.config.scenario import load_scenario
from hil.recording import log as entities
from hil.recording.read import entity_rows, stores, verify
from hil.recording.render import software_vulkan
from hil.recording.runs import write_compare, write_sil
from hil.sil.loop import run_sil
from tests.conftest import hil, hil_start, pid_of, short_scenario
from tests.rig_events import run_events_of, watch_bus_log

def _check_file(path: Path) -> dict[str, int]:
    ok, said = verify(path)
    assert ok, f"rerun rrd verify {path}: {said}"
    st = stores(path)
    ids = {e.recording_id for e in st["recordings"]}
    assert len(ids) == 1, f"one recording id expected, got {ids}"
    assert st["blueprints"], "the default layout (blueprint) must be in the file"
    assert {e.application_id for e in st["recordings"]} == {"aog-hil-rig"}
    return entity_rows(path)


@pytest.fixture(scope="module")
def sil_mpc(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "mpc"
    out.mkdir()
    result = run_sil(load_scenario(str(short_scenario(out, 6.0))), "mpc", diagnostics=True)
    return result, write_sil(result, out)


def test_a_sil_recording_holds_every_plant_state_and_controller_signal(sil_mpc):
    result, path = sil_mpc
    rows = _check_file(path)
    n = len(result.series["t_s"])  # one row per control period
    plant_paths = [p for c, p in entities.PLANT_PATHS.items() if c != "command_timeout"]  # a bus run's alone
    missing = [p for p in (*plant_paths, *entities.DIAGNOSTIC_PATHS.values()) if p not in rows]
    assert not missing, f"not in the recording: {missing}"
    wrong = {p: rows[p] for p in plant_paths if rows[p] != n}
    assert not wrong, f"expected {n} rows (6 s at 100 Hz, and the first period), got {wrong}"
    for gear in ("left_main", "right_main", "nose"):
        assert rows[f"plant/gear/{gear}/edge_margin_m"] == n
    # the MPC's plan at every step, as a line strip ahead of the aircraft and as input series
    assert rows["world/prediction"] == n and rows["controller/plan/rudder_deg"] == n
    assert rows["world/runway"] == n and rows["world/aircraft"] == n, "the top view is posed every period"
    assert rows["controller/events"] >= 1 and rows["plant/phase"] == 1
    static = entity_rows(path, static=True)
    for part in ("world/runway/surface", "world/runway/edges", "world/runway/centre_line", "world/runway/path",
                 "world/aircraft/outline", "world/aircraft/wheels"):  # fmt: skip
        assert static.get(part) == 1, f"{part}: the top view's static parts, {static.get(part)} rows"


def test_the_recorded_values_are_the_runs_own(sil_mpc):
    from rerun.chunk import RrdReader

    result, path = sil_mpc
    for chunk in RrdReader(str(path)).stream():
        if str(chunk.entity_path) == "/plant/state/y_m":
            batch = chunk.to_record_batch()
            col = next(c for c in batch.schema.names if c.endswith("scalars"))
            got = np.concatenate([np.asarray(v, dtype=float) for v in batch.column(col).to_pylist()])
            t = np.asarray(batch.column("sim_time").cast("int64").to_pylist()) * 1e-9
            break
    else:
        pytest.fail("plant/state/y_m is not in the recording")
    order = np.argsort(t)
    assert np.allclose(got[order], result.series["y_m"]), "the recorded lateral position is not the run's"
    assert np.allclose(t[order], result.series["t_s"], atol=1e-9)


def test_compare_puts_each_controller_under_its_own_prefix(tmp_path):
    sc = load_scenario(str(short_scenario(tmp_path, 2.0)))
    results = [run_sil(sc, c, diagnostics=True) for c in ("none", "lqr")]
    rows = _check_file(write_compare(results, tmp_path))
    n = len(results[0].series["t_s"])
    for c in ("none", "lqr"):
        assert rows.get(f"{c}/plant/state/y_m") == n, (c, sorted(k for k in rows if k.startswith(c))[:5])
    assert "plant/state/y_m" not in rows, "nothing outside a controller's prefix"


def _hil_run(out: Path, *args: str) -> subprocess.Popen:
    return hil_start("run", "--bus", "udp_multicast", "--out", str(out), *args)


@pytest.mark.bus
@pytest.mark.slow
def test_a_bus_run_records_every_dbc_signal_and_every_plant_state(tmp_path):
    out = tmp_path / "bus"
    p = _hil_run(out, "--scenario", str(short_scenario(tmp_path, 3.0)), "--controller", "mpc", "--brakes", "ecu")
    stdout, stderr = p.communicate(timeout=600)
    assert p.returncode == 0, stderr
    assert str(out / "recording.rrd") in stdout, "hil run prints the recording's path"
    rows = _check_file(out / "recording.rrd")
    codec = RigCodec()
    with can.LogReader(str(out / "bus.log")) as reader:
        decoded = [codec.decode(m) for m in reader]
    per_msg = Counter(d.name for d in decoded if d.reason is None)
    periods = json.loads((out / "nodes" / "plant.json").read_text())["periods"]
    missing, wrong = [], {}
    for msg in codec.message_names():
        for sig in codec.signal_names(msg):
            path = f"bus/{msg}/{sig}"
            if path not in rows:
                missing.append(path)
            elif rows[path] != per_msg[msg]:
                wrong[path] = (rows[path], per_msg[msg])
        expected = periods * codec.cycle_time_s("WHEEL_SPEEDS") / codec.cycle_time_s(msg)
        assert per_msg[msg] >= 0.9 * expected, f"{msg}: {per_msg[msg]} frames in {periods} periods"
    assert not missing and not wrong, f"missing {missing}; rows vs frames {wrong}"
    plant_missing = [p for p in entities.PLANT_PATHS.values() if rows.get(p) != periods]
    assert not plant_missing, f"plant entities without one row per period ({periods}): {plant_missing}"
    for path in ("controller/command/rudder_deg", "ecu/applied_left_Nm", "controller/estimate/vy_mps"):
        assert rows.get(path, 0) >= periods - 1, (path, rows.get(path), periods)
    assert rows["bus/frames"] == len(decoded) and rows["bus/timing/latency_ms/sensor_to_command"] > 0.9 * periods


@pytest.mark.realtime
@pytest.mark.bus
@pytest.mark.slow
def test_a_bus_run_that_loses_its_controller_still_leaves_a_verified_merged_recording(tmp_path):
    out = tmp_path / "killed"
    p = _hil_run(out, "--scenario", "paper-0.9-0.3", "--controller", "lqr", "--mode", "realtime", "--duration", "8")
    pid = pid_of(out, "controller")
    # half-way, as the rig reports it: the plant at SimTime 3 s and the controller's answers on
    # the bus (bus.log, the recorder's), not a file's size and a sleep
    ev = watch_bus_log(out, p, lambda ev: ev.sim_time_s >= 3.0 and ev.after_rolling["RUDDER_CMD"] >= 100,
                       what="SimTime 3 s with 100 RUDDER_CMD answered")  # fmt: skip
    killed = time.time()
    os.kill(pid, signal.SIGKILL)
    stdout, stderr = p.communicate(timeout=300)
    ev = run_events_of(out / "bus.log")
    print(f"\nSIGKILL {killed - ev.rolling_s:.2f} s after ROLLING; the run's end ({ev.end_phase and ev.end_phase.name}) "
          f"{ev.end_s - killed if ev.ended else float('nan'):.2f} s after it")  # fmt: skip
    assert ev.rolling_s < killed and ev.ended and killed < ev.end_s, f"the SIGKILL at {killed:.3f} was not inside the run: {ev.window()}"
    assert p.returncode != 0, "losing the controller is not a good run"
    assert "controller" in stderr and "SIGKILL" in stderr, stderr
    rows = _check_file(out / "recording.rrd")
    assert rows.get("plant/state/y_m", 0) > 100, "the plant's part must be there"
    assert rows.get("controller/command/rudder_deg", 0) > 50, "what the controller logged before it died is kept"
    assert rows.get("bus/frames", 0) > 100


@pytest.mark.skipif(software_vulkan() is None, reason="Mesa's Vulkan driver is not installed (./rig test installs it)")
def test_snapshot_renders_the_default_layout_to_a_png(sil_mpc, tmp_path):
    _, path = sil_mpc
    png = tmp_path / "snap.png"
    hil("snapshot", str(path.parent), "--png", str(png), "--time", "3", "--size", "1200x800", timeout=300, ok=True)
    import matplotlib.image

    img = matplotlib.image.imread(png)
    assert img.shape[:2] == (800, 1200), img.shape
    # not a blank or welcome screen: the runway's two surfaces, the plots' lines
    assert img[..., :3].std() > 0.05 and len(np.unique((img[..., :3] * 15).astype(int).reshape(-1, 3), axis=0)) > 50
