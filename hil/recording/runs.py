"""A whole run's recording, from the columns a runner or a node has gathered."""

from __future__ import annotations

from pathlib import Path

from hil.recording import layout, log
from hil.recording.stream import Recording, new_recording_id

RECORDING = "recording.rrd"


def scene(rec: Recording, scenario) -> None:
    """The static parts of the top view: the runway and the aircraft's outline."""
    rw, ac = scenario.plant.runway, scenario.plant.aircraft
    log.runway(rec, width_m=rw.width_m, length_m=rw.length_m, mu_left=rw.mu_left, mu_right=rw.mu_right, patches=rw.patches)
    log.aircraft_shape(rec, nose_to_cg_m=ac.nose_to_cg_m, main_to_cg_m=ac.main_to_cg_m, half_track_m=ac.half_track_m)


def sil_run(rec: Recording, result) -> None:
    """Everything a SIL run knows: plant, controller (with its diagnostics), events."""
    s = result.series
    t = s["t_s"]
    sc = result.scenario
    scene(rec, sc)
    log.plant(rec, s, runway_width_m=sc.plant.runway.width_m, period_s=sc.control_period_s)
    log.path(rec, s["x_m"], s["y_m"])
    log.phase(rec, float(t[-1]), result.end_reason.upper(), 0)
    log.controller(rec, t, s, period_s=sc.control_period_s)
    log.events(rec, t, s["mode"], s["faults"])
    if result.diagnostics:
        log.diagnostics(rec, t, result.diagnostics, speed_mps=s["speed_mps"])


def write_sil(result, out_dir: Path, *, recording_id: str | None = None) -> Path:
    path = Path(out_dir) / RECORDING
    rec = Recording(path, recording_id or new_recording_id())
    try:
        sil_run(rec, result)
        rec.blueprint(layout.build())
    finally:
        rec.close()
    return path


def write_compare(results: list, out_dir: Path, *, recording_id: str | None = None) -> Path:
    """Several controllers on one scenario in one file, each under its own name, overlaid in
    every panel (the study's Fig. 11)."""
    path = Path(out_dir) / RECORDING
    rid = recording_id or new_recording_id()
    rec = Recording(path, rid)
    try:
        for r in results:
            sil_run(rec.with_prefix(r.controller), r)
        rec.blueprint(layout.build([r.controller for r in results]))
    finally:
        rec.close()
    return path
