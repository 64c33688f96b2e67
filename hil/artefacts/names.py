"""The names a run's files carry, in one place: its time series' columns and its metrics'
keys. ``hil test`` checks a spec's predicates against them when it reads the spec, so that a
misspelt name is a spec error (exit 2) before anything runs, not a failed check after it.
Light on purpose (no numpy, no kernels): the spec reader imports it."""

from __future__ import annotations

from enum import StrEnum


class RunStatus(StrEnum):
    """A run's ``status`` in metrics.json (written as the string: ``completed``...)."""

    COMPLETED = "completed"  # the plant ended the run (stopped, time up, off the runway...)
    CONTROLLER_ERROR = "controller_error"  # completed, but the controller failed and its guard held it safe
    ABORTED = "aborted"  # the plant ended it early (a peer lost in lockstep, its own failure)
    NODE_LOST = "node_lost"  # a node exited or went silent before the run ended
    INTERRUPTED = "interrupted"  # SIGTERM, SIGINT or SIGHUP to hil run
    IO_ERROR = "io_error"  # a file of the run that the disk refused


# a run's time series (hil.sil.loop's rows, timeseries.csv), in column order
SERIES_COLUMNS = (
    "t_s", "x_m", "y_m", "heading_deg", "sideslip_deg", "speed_mps", "vx_mps", "vy_mps",
    "yaw_rate_degps", "ax_mps2", "ay_mps2", "rudder_cmd_deg", "rudder_deg", "yaw_moment_cmd_Nm",
    "brake_yaw_moment_Nm", "rudder_yaw_moment_Nm", "brake_cmd_left_Nm", "brake_cmd_right_Nm",
    "brake_left_Nm", "brake_right_Nm", "slip_nose", "slip_left", "slip_right", "target_slip_left",
    "target_slip_right", "fz_nose_N", "fz_left_N", "fz_right_N", "left_main_y_m", "right_main_y_m",
    "left_main_vy_mps", "right_main_vy_mps", "distance_m", "est_vy_mps", "mode", "solve_time_us",
    "wheel_nose_radps", "wheel_left_radps", "wheel_right_radps", "fx_nose_N", "fy_nose_N", "fx_left_N",
    "fy_left_N", "fx_right_N", "fy_right_N", "alpha_nose_deg", "alpha_main_deg", "nose_y_m", "mu_left_gear",
    "mu_right_gear", "rudder_rate_degps", "faults", "yaw_moment_delivered_est_Nm", "braking_given_up_N",
)  # fmt: skip
BUS_SERIES_COLUMNS = ("command_timeout",)  # a bus run's plant adds these (hil.nodes.plant_node)

# what a run's metrics.json may hold (hil.artefacts.metrics, hil.sil.loop, hil.nodes.launcher);
# tests/nodes/test_rig.py holds every key a SIL and a bus run write to this list
RUN_METRICS = (
    "scenario", "controller", "brakes", "left_runway", "exit_distance_m", "exit_time_s", "max_abs_lateral_m",
    "rms_lateral_m", "max_abs_heading_deg", "max_abs_sideslip_deg", "max_abs_rudder_deg", "max_abs_rudder_cmd_deg",
    "max_abs_yaw_moment_Nm", "max_abs_brake_yaw_moment_Nm", "min_tlc_s", "stop_distance_m", "stop_time_s",
    "mean_decel_mps2", "max_slip_left", "max_slip_right", "solve_time_p50_us", "solve_time_p99_us",
    "solve_time_max_us", "fallback_periods", "sim_time_s", "wall_time_s", "realtime_factor", "compile_s",
    "stop_distance_cost_m", "decel_given_up_mps2", "end_reason", "status", "status_reason", "controller_failed_at_s",
    "commands_limited", "run_id",
)  # fmt: skip
BUS_METRICS = ("mode", "bus", "nodes", "silent_nodes")  # a bus run's besides
# a fault case's row in faults.json (hil.campaigns.faultcases, hil.campaigns.fault_judges)
FAULT_ROW_KEYS = (
    "case", "mode", "expected", "exit_code", "left_processes", "wall_s", "left_runway", "max_abs_lateral_m",
    "end_reason", "status", "recorder_frames_lost", "injected", "detected", "reaction_s", "notes", "failed", "passed", "dtcs",
)  # fmt: skip
# an oracle's point besides its metrics (hil.oracle.witness)
ORACLE_METRICS = (
    "oracle_verdict", "oracle_objective", "oracle_solve_s", "oracle_status", "oracle_iterations", "oracle_decel_mps2",
    "oracle_horizon_s", "oracle_margin_m", "oracle_defect", "oracle_decel_bound_mps2", "oracle_warm",
    "oracle_warm_max_lateral_m", "oracle_trajectory",
)  # fmt: skip
CAMPAIGN_ROW_KEYS = ("case_id", "point", "sample", "run_status", "error")  # a campaign case's row besides (hil.campaigns.grid)
