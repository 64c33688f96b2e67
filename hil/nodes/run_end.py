"""The end of a bus run: what its nodes left, put together into the run's files.

timing.json and metrics.json first (with the controller's solve times and the run's status), in
the room the run kept for them, then plot.png, bus.mf4 and the merged recording; each from what
exists, so a run that lost a node still leaves everything its survivors wrote. Only files
stamped with this run's id are read. A file the disk refuses is named in ``status_reason``
(status ``io_error``) and the others are still tried. The merged recording and its check are
made in a thread beside the plot and the MF4 (measured: the end takes about the longer of the
two, not their sum); ``timing.json`` gets where the wall time went last.
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from pathlib import Path

from hil.artefacts import folder
from hil.artefacts.folder import read_timeseries
from hil.artefacts.names import RunStatus
from hil.artefacts.phases import Phases
from hil.artefacts.plot import plot_runs
from hil.artefacts.timing import run_timing
from hil.bus.codec import load_codec
from hil.config.scenario import load_scenario
from hil.errors import HilError, RunIOError
from hil.nodes.supervise import Losses


def gather(plan, out: Path, run_id: str, status: str, reason: str, losses: Losses, phases: Phases) -> dict:
    """The run's files from what the nodes left (``plan``: the launcher's RunPlan); the result
    dict: run_id, timing, metrics, status and status_reason, mf4, recording, recording_verified.
    metrics.json is written again if a file the disk refused changed the status."""
    result: dict = {"run_id": run_id}
    end_started = time.monotonic()
    folder.reserve(out, keep=False)  # the room kept for these files
    codec = load_codec(plan.dbc, plan.signal_map)
    result["timing"] = timing = run_timing(out, codec, plan.mode, plan.bus, run_id)
    timing_written = _write(losses, lambda: folder.write_json(timing, out / "timing.json", run_id))
    metrics = _metrics(plan, out, run_id, timing, losses)
    failed = timing["controller"].get("controller_error")
    if failed and status == RunStatus.COMPLETED:  # the plant ran on, in the safe state the guard put the controller in
        status, reason = RunStatus.CONTROLLER_ERROR, failed
        metrics["controller_failed_at_s"] = timing["controller"].get("controller_failed_at_s")

    def write_metrics() -> tuple[str, str]:
        st, why = losses.status(status) if losses.io_errors else (status, reason)
        metrics.update(status=st, status_reason=why)
        if not _write(losses, lambda: folder.write_json(metrics, out / "metrics.json", run_id)):
            st, why = losses.status(status)
            metrics.update(status=st, status_reason=why)
        return st, why

    written = write_metrics()
    phases.span("timing_and_metrics_s", end_started, time.monotonic())
    merging = threading.Thread(target=_recording, args=(plan, out, run_id, codec, result, phases), name="recording", daemon=True)
    merging.start()
    if plan.plot and (out / "timeseries.csv").exists():
        with phases.timed("plot_s"):
            _write(losses, lambda: _plot(plan, out))
    with phases.timed("mf4_s"):
        result["mf4"] = _mf4(plan, out, losses, codec)
    merging.join()
    phases.span("artefacts_s", end_started, time.monotonic())
    timing["launcher_phases_s"] = phases.as_dict()
    if timing_written:  # once more, with where the wall time went (a disk that refused it is named once)
        _write(losses, lambda: folder.write_json(timing, out / "timing.json", run_id))
    final = losses.status(status) if losses.io_errors else (status, reason)
    if final != written:
        final = write_metrics()
    result["metrics"], (result["status"], result["status_reason"]) = metrics, final
    return result


def _metrics(plan, out: Path, run_id: str, timing: dict, losses: Losses) -> dict:
    """The plant's metrics.json (this run's only), with what the launcher knows added."""
    metrics = {}
    if (out / "metrics.json").exists():
        metrics = json.loads((out / "metrics.json").read_text())
        if metrics.get("run_id") != run_id:
            metrics = {}  # not this run's: an earlier run's file cannot be in a prepared folder, but be sure
    metrics.update(controller=plan.label, mode=plan.mode, bus=plan.bus, brakes=plan.brakes, nodes=timing["nodes"],
                   silent_nodes=list(losses.silent.values()))  # fmt: skip
    for key in ("solve_time_p50_us", "solve_time_p99_us", "solve_time_max_us"):
        metrics[key] = timing["controller"].get(key)  # the controller's own measurements, every period
    if plan.controller != "external":
        metrics["commands_limited"] = timing["controller"].get("commands_limited") or {}  # as hil sil counts them
    return metrics


def _plot(plan, out: Path) -> None:
    scenario = load_scenario(plan.scenario)
    plot_runs(
        [(f"{plan.label} ({plan.mode}, bus)", read_timeseries(out / "timeseries.csv"))],
        runway_width_m=scenario.plant.runway.width_m,
        rudder_limit_deg=math.degrees(scenario.plant.aircraft.rudder.angle_limit_rad),
        title=f"{scenario.name}: controller {plan.label} on {plan.bus}, {plan.mode}, brakes {plan.brakes}",
        path=out / "plot.png",
    )


def _mf4(plan, out: Path, losses: Losses, codec) -> Path | None:
    """bus.mf4 from bus.log (hil.artefacts.mf4): a disk that refuses it is the run's io_error as
    any other file; asammdf missing is said and the run goes on without it. Under a signal map
    the DBC embedded is bus.dbc, the bus as it ran: the supplier's frames under the rig's names."""
    from hil.artefacts.mf4 import write_mf4, write_wire_dbc

    if not (out / "bus.log").exists():
        return None
    dbc = plan.dbc
    if plan.signal_map is not None:
        dbc = out / folder.WIRE_DBC
        if not _write(losses, lambda: write_wire_dbc(codec, dbc)):
            return None
    try:
        if _write(losses, lambda: write_mf4(out / "bus.log", out / "bus.mf4", dbc)):
            return out / "bus.mf4"
    except HilError as exc:
        print(f"hil run: no bus.mf4: {exc}", file=sys.stderr)
    return None


def _write(losses: Losses, write) -> bool:
    """One of the run's own files; False (and the file named in ``losses``) if the disk refused."""
    try:
        write()
        return True
    except RunIOError as exc:
        losses.io_errors.append(f"hil run: {exc}")
        print(f"hil run: {exc}", file=sys.stderr, flush=True)
        return False


def _recording(plan, out: Path, run_id: str, codec, result: dict, phases: Phases) -> None:
    """recording.rrd merged and checked by ``rerun rrd verify``, into ``result`` (a thread of its own)."""
    result["recording"], result["recording_verified"] = None, False
    try:
        with phases.timed("recording_merge_s"):
            result["recording"] = _record(plan, out, run_id, codec)
    except (HilError, OSError, RuntimeError) as exc:  # the run's other files stand; say what is missing
        print(f"hil run: no merged recording: {exc}", file=sys.stderr)
    if result["recording"] is not None:
        from hil.recording.read import verify

        with phases.timed("recording_verify_s"):
            result["recording_verified"], said = verify(result["recording"])
        if not result["recording_verified"]:
            print(f"hil run: rerun rrd verify {result['recording']} failed: {said}", file=sys.stderr)


def _record(plan, out: Path, recording_id: str, codec=None) -> Path | None:
    """DIR/recording.rrd: the nodes' files, the bus (from bus.log) and the layout, merged."""
    from hil.recording import layout
    from hil.recording.bus import log_bus
    from hil.recording.stream import Recording, merge

    parts = out / "recordings"
    codec = codec or load_codec(plan.dbc, plan.signal_map)
    period_s = load_scenario(plan.scenario).control_period_s
    rec = Recording(parts / "launcher.rrd", recording_id, None if plan.live is None else plan.live.url)  # the bus, live too
    try:
        if (out / "bus.log").exists():
            log_bus(rec, out / "bus.log", codec, period_s=period_s)
        rec.blueprint(layout.build(bus=True))
    finally:
        rec.close()
    return merge(sorted(parts.glob("*.rrd")), out / "recording.rrd")
