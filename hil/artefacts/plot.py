"""PNG figures in the layout of the study's Fig. 11: panels (a)-(g), one line per run."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def pyplot():
    """matplotlib's pyplot on the file-only Agg backend (CI has no display), imported on first
    use: it costs 0.2 s on the host and about 25 s in the micro-VM, and a node process that only
    runs must not pay it at start-up."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


_PANELS = (
    ("(b) longitudinal velocity", "speed_mps", "v [m/s]"),
    ("(c) direction angle", "heading_deg", "heading [deg]"),
    ("(d) sideslip angle of the C.G.", "sideslip_deg", "beta [deg]"),
    ("(e) rudder angle", "rudder_deg", "rudder [deg]"),
    ("(f) additional yaw moment (solid Mt*, dashed from brakes)", "yaw_moment_cmd_Nm", "[kN m]"),
)


def plot_runs(runs: list[tuple[str, dict[str, np.ndarray]]], *, runway_width_m: float, title: str, path: Path) -> Path:
    """Write one figure overlaying ``runs`` (label, time series) and return its path."""
    plt = pyplot()
    # fixed margins, not matplotlib's constrained layout: that measured every label's extent at
    # every save, about half of the plot's time, which every bus run pays at its end
    fig = plt.figure(figsize=(13, 11))
    grid = fig.add_gridspec(4, 2, left=0.065, right=0.985, bottom=0.05, top=0.925, hspace=0.55, wspace=0.17)
    ax_traj = fig.add_subplot(grid[0, :])
    half = 0.5 * runway_width_m
    x_end = max(float(s["x_m"][-1]) for _, s in runs)
    ax_traj.axhspan(-half, half, color="0.92", zorder=0)
    for edge in (-half, half):
        ax_traj.axhline(edge, color="0.4", lw=1.0)
    for label, s in runs:
        ax_traj.plot(s["x_m"], s["y_m"], label=label)
    ax_traj.set(title="(a) aircraft movement (CG; grey: runway, +y left)", xlabel="x [m]", ylabel="y [m]", xlim=(0, max(x_end, 1.0)))
    ax_traj.set_ylim(-1.6 * half, 1.6 * half)
    ax_traj.legend(loc="upper left", ncol=min(len(runs), 5), fontsize=8)

    for i, (name, col, unit) in enumerate(_PANELS):
        ax = fig.add_subplot(grid[1 + (i + 1) // 2, (i + 1) % 2])  # (g) takes the first cell
        for label, s in runs:
            y = s[col] / 1e3 if col.endswith("_Nm") else s[col]
            line = ax.plot(s["t_s"], y, label=label)[0]
            if col == "yaw_moment_cmd_Nm":  # what the brakes really gave, dashed
                ax.plot(s["t_s"], s["brake_yaw_moment_Nm"] / 1e3, ls="--", color=line.get_color())
        ax.set(title=name, xlabel="t [s]", ylabel=unit)
        ax.grid(alpha=0.3)
        if col == "rudder_deg":
            for lim in (-20, 20):
                ax.axhline(lim, color="0.5", ls=":", lw=1)
    ax_slip = fig.add_subplot(grid[1, 0])
    for label, s in runs:
        line = ax_slip.plot(s["t_s"], s["slip_left"], label=f"{label} left")[0]
        ax_slip.plot(s["t_s"], s["slip_right"], ls="--", color=line.get_color(), label=f"{label} right")
    ax_slip.set(title="(g) slip ratio of main wheels (solid left, dashed right)", xlabel="t [s]", ylabel="slip")
    ax_slip.grid(alpha=0.3)
    fig.suptitle(title)
    from hil.artefacts.folder import replace_with

    path = replace_with(Path(path), lambda tmp: fig.savefig(tmp, dpi=90, format="png"))
    plt.close(fig)
    return path
