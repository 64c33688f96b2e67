"""What a run writes into its folder: metrics.json, timeseries.csv, plot.png, recording.rrd."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from hil.errors import ConfigError
from hil.runs.plot import plot_runs
from hil.runs.sil import RunResult


def check_out_dir(path: Path, option: str = "--out") -> Path:
    """Refuse a run folder that cannot be one before any work is done."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ConfigError(option, "out", "a folder to write (new or existing)", f"{path} (an existing file)")
    return path


def write_timeseries(series: dict[str, np.ndarray], path: Path) -> Path:
    names = list(series)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        w.writerows(zip(*(np.round(series[n], 9).tolist() for n in names)))
    return path


def read_timeseries(path: Path) -> dict[str, np.ndarray]:
    table = np.genfromtxt(path, delimiter=",", names=True)
    return {name: np.atleast_1d(table[name]) for name in table.dtype.names}


def write_json(data: dict, path: Path) -> Path:
    Path(path).write_text(json.dumps(data, indent=2, sort_keys=False) + "\n")
    return path


def write_run(result: RunResult, out_dir: Path, *, plot: bool = True, record: bool = True) -> dict[str, Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {
        "metrics": write_json(result.metrics, out / "metrics.json"),
        "timeseries": write_timeseries(result.series, out / "timeseries.csv"),
    }
    if record:
        from hil.runs.recording.runs import write_sil  # rerun loads only where a run records

        files["recording"] = write_sil(result, out)
    if plot:
        files["plot"] = plot_runs(
            [(result.controller, result.series)],
            runway_width_m=result.scenario.plant.runway.width_m,
            title=f"{result.scenario.name}: controller {result.controller}",
            path=out / "plot.png",
        )
    return files
