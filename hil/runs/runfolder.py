"""What a run writes into its folder: metrics.json, timeseries.csv, plot.png, recording.rrd."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from hil.runs import folder
from hil.runs.plot import plot_runs
from hil.runs.sil import RunResult

check_out_dir = folder.check_writable


def write_timeseries(series: dict[str, np.ndarray], path: Path) -> Path:
    def write(tmp: Path) -> None:
        names = list(series)
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(names)
            w.writerows(zip(*(np.round(series[n], 9).tolist() for n in names)))

    return folder.replace_with(path, write)


def read_timeseries(path: Path) -> dict[str, np.ndarray]:
    table = np.genfromtxt(path, delimiter=",", names=True)
    return {name: np.atleast_1d(table[name]) for name in table.dtype.names}


write_json = folder.write_json


def write_run(result: RunResult, out_dir: Path, *, run_id: str, plot: bool = True, record: bool = True) -> dict[str, Path]:
    """A SIL run's folder (``out_dir`` already prepared, see ``hil.runs.folder``)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {
        "metrics": write_json({**result.metrics, "status": "completed"}, out / "metrics.json", run_id),
        "timeseries": write_timeseries(result.series, out / "timeseries.csv"),
    }
    if record:
        from hil.runs.recording.runs import write_sil  # rerun loads only where a run records

        files["recording"] = write_sil(result, out, recording_id=run_id)
    if plot:
        files["plot"] = plot_runs(
            [(result.controller, result.series)],
            runway_width_m=result.scenario.plant.runway.width_m,
            title=f"{result.scenario.name}: controller {result.controller}",
            path=out / "plot.png",
        )
    return files
