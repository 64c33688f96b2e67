"""Run metrics from a time series. Each definition is in docs/scenarios.md, "Metrics"."""

from __future__ import annotations

import math

import numpy as np

from controllers.types import Fault

TLC_MIN_SPEED_MPS = 5.0  # time-to-line-crossing and sideslip are read only above this speed
STOP_SPEED_MPS = 1.0


def _first_crossing(series: dict[str, np.ndarray], half_width: float) -> int | None:
    out = (np.abs(series["left_main_y_m"]) > half_width) | (np.abs(series["right_main_y_m"]) > half_width)
    idx = np.flatnonzero(out)
    return int(idx[0]) if idx.size else None


def _interp_crossing(series: dict[str, np.ndarray], k: int, half_width: float) -> float:
    """Distance rolled when the outer main gear first passed an edge, interpolated."""
    d = series["distance_m"]
    if k == 0:
        return float(d[0])
    beyond = np.maximum(np.abs(series["left_main_y_m"][k - 1 : k + 1]), np.abs(series["right_main_y_m"][k - 1 : k + 1])) - half_width
    frac = -beyond[0] / (beyond[1] - beyond[0])  # beyond[0] <= 0 < beyond[1]
    return float(d[k - 1] + (d[k] - d[k - 1]) * frac)


def min_time_to_line_crossing(series: dict[str, np.ndarray], half_width: float) -> float | None:
    """Smallest first-order TLC of either main gear while faster than 5 m/s (0 once past an edge)."""
    fast = series["speed_mps"] > TLC_MIN_SPEED_MPS
    best = math.inf
    for side in ("left", "right"):
        y = series[f"{side}_main_y_m"][fast]
        vy = series[f"{side}_main_vy_mps"][fast]
        dist = np.where(vy > 0.0, half_width - y, y + half_width)
        with np.errstate(divide="ignore", invalid="ignore"):
            tlc = np.where((dist <= 0.0) | (np.abs(y) > half_width), 0.0, dist / np.abs(vy))
        tlc = tlc[np.isfinite(tlc)]
        if tlc.size:
            best = min(best, float(tlc.min()))
    return None if math.isinf(best) else best


def percentile(values, q: float) -> float | None:
    """The ``q``-th percentile (numpy's linear rule) of ``values``; None for none. The one
    percentile of the rig's reports: metrics, timing, node stats."""
    values = np.asarray(values, dtype=float)
    return float(np.percentile(values, q)) if values.size else None


def compute_metrics(
    series: dict[str, np.ndarray], *, scenario: str, controller: str, runway_width_m: float, wall_time_s: float
) -> dict:
    half = 0.5 * runway_width_m
    t = series["t_s"]
    speed = series["speed_mps"]
    fast = speed > TLC_MIN_SPEED_MPS
    k_exit = _first_crossing(series, half)
    stopped = np.flatnonzero(speed < STOP_SPEED_MPS)
    k_stop = int(stopped[0]) if stopped.size else None
    sim_time = float(t[-1] - t[0])
    solve = series["solve_time_us"][1:] if series["solve_time_us"].size > 1 else series["solve_time_us"]

    def amax(name: str, mask=None) -> float:
        v = series[name] if mask is None else series[name][mask]
        return float(np.max(np.abs(v))) if v.size else 0.0

    braking_t = t[k_stop] if k_stop is not None else t[-1]
    mean_decel = float((speed[0] - (speed[k_stop] if k_stop is not None else speed[-1])) / braking_t) if braking_t > 0 else 0.0
    return {
        "scenario": scenario,
        "controller": controller,
        "left_runway": k_exit is not None,
        "exit_distance_m": None if k_exit is None else _interp_crossing(series, k_exit, half),
        "exit_time_s": None if k_exit is None else float(t[k_exit]),
        "max_abs_lateral_m": amax("y_m"),
        "rms_lateral_m": float(np.sqrt(np.mean(series["y_m"] ** 2))),
        "max_abs_heading_deg": amax("heading_deg"),
        "max_abs_sideslip_deg": amax("sideslip_deg", fast),
        "max_abs_rudder_deg": amax("rudder_deg"),
        "max_abs_rudder_cmd_deg": amax("rudder_cmd_deg"),
        "max_abs_yaw_moment_Nm": amax("yaw_moment_cmd_Nm"),
        "max_abs_brake_yaw_moment_Nm": amax("brake_yaw_moment_Nm"),
        "min_tlc_s": min_time_to_line_crossing(series, half),
        "stop_distance_m": None if k_stop is None else float(series["distance_m"][k_stop]),
        "stop_time_s": None if k_stop is None else float(t[k_stop]),
        "mean_decel_mps2": mean_decel,
        "max_slip_left": amax("slip_left", fast),
        "max_slip_right": amax("slip_right", fast),
        "solve_time_p50_us": percentile(solve, 50),
        "solve_time_p99_us": percentile(solve, 99),
        "solve_time_max_us": float(solve.max()) if solve.size else None,
        # periods whose command a fallback law gave (mpc: OSQP had no solved answer)
        "fallback_periods": int(np.count_nonzero(series["faults"].astype(np.int64) & int(Fault.SOLVER_FALLBACK))),
        "sim_time_s": sim_time,
        "wall_time_s": wall_time_s,
        "realtime_factor": sim_time / wall_time_s if wall_time_s > 0 else None,
    }


def trade_metrics(metrics: dict, series: dict[str, np.ndarray], *, target_decel_mps2: float, mass_kg: float) -> dict:
    """What direction cost in braking (the policy's trade, controllers/braking.py):
    ``stop_distance_cost_m``, the stop's length beyond one at the target deceleration from the
    same speed (plant truth: any shortfall counts, also the runway's); ``decel_given_up_mps2``,
    the braking function's own account of the force it gave up for the yaw moment, as a mean
    deceleration (the controller's, so a SIL figure: the bus does not carry it, 0 there)."""
    v0 = float(series["speed_mps"][0])
    stop = metrics.get("stop_distance_m")
    given = series.get("braking_given_up_N")
    return {
        "stop_distance_cost_m": None if stop is None else stop - v0 * v0 / (2.0 * target_decel_mps2),
        "decel_given_up_mps2": float(np.mean(given)) / mass_kg if given is not None and given.size else 0.0,
    }
