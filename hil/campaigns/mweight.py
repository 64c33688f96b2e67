"""The study's Fig. 10 (``hil sweep-m``): minimum time-to-line-crossing against the weighted
MPC's parameter M (eq. 34), one mpc-paper run per value on the campaign engine."""

from __future__ import annotations

import csv
from pathlib import Path

from controllers.mpc_paper import MpcPaperTuning
from hil.artefacts.folder import write_text
from hil.artefacts.plot import pyplot
from hil.artefacts.tables import metrics_table
from hil.campaigns.engine import SilCase, run_sil_cases

KEYS = ("min_tlc_s", "max_abs_lateral_m", "rms_lateral_m", "max_abs_heading_deg", "max_abs_yaw_moment_Nm", "left_runway")


def sweep(scenario, values: list[float], dask: str | None = None) -> dict[float, dict]:
    """The metrics of one mpc-paper run per M, on the dask engine (``--dask``; default local).
    With the study's brakes (eq. 20): Fig. 10 is about rejecting the split's braking moment,
    which the rig's brakes do not leave (controllers/braking.py)."""
    cases = [SilCase(f"M={m:g}", scenario, "mpc-paper", {"tuning": MpcPaperTuning(weight_m=m), "study_brakes": True})
             for m in values]  # fmt: skip
    results = run_sil_cases(cases, dask=dask)
    return {m: results[f"M={m:g}"].metrics for m in values}


def write_sweep(out: Path, scenario, rows: dict[float, dict]) -> str:
    """sweep_m.csv, sweep_m.md and sweep_m.png in ``out``; returns the table."""
    values = list(rows)
    out = Path(out)
    with open(out / "sweep_m.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["M", *KEYS])
        for m, met in rows.items():
            w.writerow([m, *(met[k] for k in KEYS)])
    table = metrics_table({f"{m:g}": met for m, met in rows.items()}, first_header="M")
    write_text(f"# {scenario.name}: mpc-paper, minimum TLC against M\n\n{table}", out / "sweep_m.md")
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    xs = list(range(len(values)))
    ax.plot(xs, [rows[m]["min_tlc_s"] or 0.0 for m in values], "o-")
    ax.set_xticks(xs, [f"{m:g}" for m in values])
    ax.set(xlabel="M (eq. 34)", ylabel="minimum TLC [s]", title=f"{scenario.name}: mpc-paper, Fig. 10")
    ax.grid(alpha=0.3)
    fig.savefig(out / "sweep_m.png", dpi=100)
    plt.close(fig)
    return table
