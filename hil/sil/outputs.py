"""The files a SIL run leaves in its folder (``hil sil``, ``hil oracle``, ``hil compare``'s run
folders, ``hil test``'s SIL checks): metrics.json, the time series, the recording, plot.png."""

from __future__ import annotations

import math
from pathlib import Path

from hil.artefacts.folder import write_json, write_timeseries
from hil.sil.loop import RunResult
from hil.artefacts.names import RunStatus


def write_run(result: RunResult, out_dir: Path, *, run_id: str, plot: bool = True, record: bool = True) -> dict[str, Path]:
    """A SIL run's folder (``out_dir`` already prepared)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = write_timeseries(result.series, out / "timeseries.csv")
    files = {
        "metrics": write_json({"status": RunStatus.COMPLETED, **result.metrics, "brakes": result.brakes}, out / "metrics.json", run_id),
        "timeseries": csv_path,
        "timeseries (parquet)": csv_path.with_suffix(".parquet"),
    }
    if record:
        from hil.recording.runs import write_sil  # rerun loads only where a run records

        files["recording"] = write_sil(result, out, recording_id=run_id)
    if plot:
        from hil.artefacts.plot import plot_runs  # matplotlib loads only where a run plots

        files["plot"] = plot_runs(
            [(result.controller, result.series)],
            runway_width_m=result.scenario.plant.runway.width_m,
            rudder_limit_deg=math.degrees(result.scenario.plant.aircraft.rudder.angle_limit_rad),
            title=f"{result.scenario.name}: controller {result.controller}, brakes {result.brakes}",
            path=out / "plot.png",
        )
    return files
