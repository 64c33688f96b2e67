"""Markdown tables: the one table writer, and the table of run metrics."""

from __future__ import annotations

COMPARE_COLUMNS = (
    ("left_runway", "left runway", "{}"),
    ("exit_distance_m", "exit [m]", "{:.0f}"),
    ("max_abs_lateral_m", "max abs y [m]", "{:.3f}"),
    ("rms_lateral_m", "rms y [m]", "{:.3f}"),
    ("max_abs_heading_deg", "max abs heading [deg]", "{:.3f}"),
    ("max_abs_sideslip_deg", "max abs sideslip [deg]", "{:.3f}"),
    ("max_abs_rudder_deg", "max abs rudder [deg]", "{:.2f}"),
    ("max_abs_yaw_moment_Nm", "max abs Mt* [kN m]", "{:.1f}"),
    ("min_tlc_s", "min TLC [s]", "{:.1f}"),
    ("stop_distance_m", "stop [m]", "{:.0f}"),
    ("solve_time_p50_us", "solve p50 [us]", "{:.0f}"),
    ("solve_time_p99_us", "solve p99 [us]", "{:.0f}"),
)


def _cell(metrics: dict, key: str, fmt: str) -> str:
    v = metrics.get(key)
    if v is None:
        return "-"
    if key.endswith("_Nm"):
        v = v / 1e3
    return fmt.format(v)


def markdown_table(head, rows) -> str:
    """A GitHub Markdown table: ``head`` the column titles, ``rows`` one sequence of cells (text)
    each; a bar inside a cell is escaped."""

    def line(cells) -> str:
        return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"

    return "\n".join([line(head), "|" + "---|" * len(head), *(line(r) for r in rows)]) + "\n"


def metrics_table(rows: dict[str, dict], first_header: str = "controller", columns=COMPARE_COLUMNS) -> str:
    head = [first_header] + [title for _, title, _ in columns]
    return markdown_table(head, [[label] + [_cell(m, k, f) for k, _, f in columns] for label, m in rows.items()])


def point_cells(row: dict, keys: list[str]) -> list[str]:
    """A campaign point's values as a table's cells, in ``keys``' order (4 significant digits)."""
    return [f"{row[k]:.4g}" if isinstance(row[k], float) else str(row[k]) for k in keys]
