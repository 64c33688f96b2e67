"""PNG figures in the layout of the study's Fig. 11: panels (a)-(g) in reading order, one line
per run, every line in a legend.

Each axis is scaled to what the runs did, not to the limits: on the study's runways a good law
stays within millimetres of the centre line with a rudder of tenths of a degree, which drawn on
the runway's +-12 m or the rudder's +-20 deg would be flat lines. A limit (the runway's edges,
the rudder's stops) is drawn as a reference line where it lies within reach of the data, and
named in the panel's title where it would squash it. A lateral position under 10 cm is drawn
in millimetres.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

RUDDER_LIMIT_DEG = 20.0  # the study's aircraft (plant.params: rudder.angle_limit_rad), where a caller gives none
SQUASH = 4.0  # a limit more than this many times the data's extent is named, not drawn
MM_BELOW_M = 0.1  # a lateral position smaller than this everywhere is drawn in mm


def pyplot():
    """matplotlib's pyplot on the file-only Agg backend (CI has no display), imported on first
    use: it costs 0.2 s on the host and about 25 s in the micro-VM, and a node process that only
    runs must not pay it at start-up."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# (panel, column, axis label): (a) is the trajectory, (f) and (g) draw two lines a run
_PANELS = (
    ("(b) longitudinal velocity", "speed_mps", "v [m/s]"),
    ("(c) direction angle", "heading_deg", "heading [deg]"),
    ("(d) sideslip angle of the C.G.", "sideslip_deg", "beta [deg]"),
    ("(e) rudder angle", "rudder_deg", "rudder [deg]"),
    ("(f) additional yaw moment", "yaw_moment_cmd_Nm", "Mt [kN m]"),
    ("(g) slip ratio of the main wheels", "slip_left", "slip"),
)


def _extent(runs, col: str, scale: float = 1.0) -> float:
    """The largest |value| of ``col`` over the runs (0 for none)."""
    values = [np.max(np.abs(s[col])) for _, s in runs if s[col].size]
    return scale * float(max(values)) if values else 0.0


def _limits(ax, limits: tuple[float, ...], extent: float, what: str, unit: str) -> str:
    """Draw ``limits`` as reference lines if the data reaches near them; else leave the axis to
    the data and return the words that name them (for the panel's title)."""
    if not limits:
        return ""
    reach = max(abs(v) for v in limits)
    if extent > 0 and reach > SQUASH * extent:
        return f"; {what} {_pm(limits)} {unit}, off scale"
    for v in limits:
        ax.axhline(v, color="0.45", ls=":", lw=1.2, label=f"{what} {_pm(limits)} {unit}" if v == limits[0] else None)
    return ""


def _pm(limits: tuple[float, ...]) -> str:
    return f"±{abs(limits[0]):g}" if len(limits) == 2 and math.isclose(limits[0], -limits[1]) else "/".join(f"{v:g}" for v in limits)


def plot_runs(runs: list[tuple[str, dict[str, np.ndarray]]], *, runway_width_m: float, title: str, path: Path,
              rudder_limit_deg: float = RUDDER_LIMIT_DEG) -> Path:  # fmt: skip
    """Write one figure overlaying ``runs`` (label, time series) and return its path."""
    plt = pyplot()
    # fixed margins, not matplotlib's constrained layout: that measured every label's extent at
    # every save, about half of the plot's time, which every bus run pays at its end
    fig = plt.figure(figsize=(13, 11.5))
    grid = fig.add_gridspec(4, 2, left=0.065, right=0.985, bottom=0.045, top=0.925, hspace=0.6, wspace=0.17)
    _trajectory(fig.add_subplot(grid[0, :]), runs, 0.5 * runway_width_m)
    limits = {"rudder_deg": (("rudder stops", "deg"), (-rudder_limit_deg, rudder_limit_deg))}
    for i, (name, col, unit) in enumerate(_PANELS):
        ax = fig.add_subplot(grid[1 + i // 2, i % 2])  # reading order: left to right, then down
        note = ""
        for label, s in runs:
            if col == "yaw_moment_cmd_Nm":
                line = ax.plot(s["t_s"], s[col] / 1e3, label=f"{label}: Mt* commanded")[0]
                ax.plot(s["t_s"], s["brake_yaw_moment_Nm"] / 1e3, ls="--", color=line.get_color(),
                        label=f"{label}: from the brakes")  # fmt: skip
            elif col == "slip_left":
                line = ax.plot(s["t_s"], s["slip_left"], label=f"{label}: left")[0]
                ax.plot(s["t_s"], s["slip_right"], ls="--", color=line.get_color(), label=f"{label}: right")
            else:
                ax.plot(s["t_s"], s[col], label=label)
        if col in limits:
            (what, u), lims = limits[col]
            note = _limits(ax, lims, _extent(runs, col), what, u)
        ax.set(title=name + note, xlabel="t [s]", ylabel=unit)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=7, ncol=2 if len(runs) > 2 else 1)
    fig.suptitle(title)
    from hil.artefacts.folder import replace_with

    path = replace_with(Path(path), lambda tmp: fig.savefig(tmp, dpi=90, format="png"))
    plt.close(fig)
    return path


def _trajectory(ax, runs, half: float) -> None:
    """(a): the CG's path, y in mm where every run stayed within ``MM_BELOW_M``; the runway's
    edges drawn where the paths come near them, else named."""
    extent_m = _extent(runs, "y_m")
    mm = extent_m < MM_BELOW_M
    k, unit = (1e3, "mm") if mm else (1.0, "m")
    for label, s in runs:
        ax.plot(s["x_m"], k * s["y_m"], label=label)
    x_end = max(float(s["x_m"][-1]) for _, s in runs)
    note = ""
    if extent_m > 0 and half > SQUASH * extent_m:
        note = f"; runway edges ±{half:g} m, off scale"
        ax.axhline(0.0, color="0.6", lw=0.8)
    else:
        ax.axhspan(-k * half, k * half, color="0.92", zorder=0)
        for edge in (-half, half):
            ax.axhline(k * edge, color="0.4", lw=1.0, label="runway edges" if edge < 0 else None)
        ax.set_ylim(-1.6 * k * half, 1.6 * k * half)
    ax.set(title=f"(a) aircraft movement (CG, +y left{note})", xlabel="x [m]", ylabel=f"y [{unit}]", xlim=(0, max(x_end, 1.0)))
    ax.legend(loc="upper left", ncol=min(len(runs) + 1, 5), fontsize=8)
