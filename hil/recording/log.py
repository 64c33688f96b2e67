"""What each part of the rig logs, under which entity path (the package docstring lists them).

Every function takes columns (one array per signal, one row per control period) and sends
them in one batch per entity; the callers buffer. Screen coordinates: rerun's 2-D views draw +y
downward, so the top view negates y (the aircraft's left, +y, is up on the screen) and heading.
"""

from __future__ import annotations

import math

import numpy as np

from hil.recording.stream import Recording, rerun

# time-series column -> entity path, for what the plant (and the SIL runner) records
PLANT_PATHS = {
    "x_m": "plant/state/x_m", "y_m": "plant/state/y_m", "heading_deg": "plant/state/heading_deg",
    "sideslip_deg": "plant/state/sideslip_deg", "speed_mps": "plant/state/speed_mps", "vx_mps": "plant/state/vx_mps",
    "vy_mps": "plant/state/vy_mps", "yaw_rate_degps": "plant/state/yaw_rate_degps", "ax_mps2": "plant/state/ax_mps2",
    "ay_mps2": "plant/state/ay_mps2", "distance_m": "plant/state/distance_m",
    "rudder_deg": "plant/actuators/rudder_deg", "rudder_rate_degps": "plant/actuators/rudder_rate_degps",
    "brake_left_Nm": "plant/actuators/brake_left_Nm", "brake_right_Nm": "plant/actuators/brake_right_Nm",
    "rudder_cmd_deg": "plant/inputs/rudder_cmd_deg", "brake_cmd_left_Nm": "plant/inputs/brake_cmd_left_Nm",
    "brake_cmd_right_Nm": "plant/inputs/brake_cmd_right_Nm", "command_timeout": "plant/inputs/command_timeout",
    "brake_yaw_moment_Nm": "plant/moments/brake_yaw_moment_Nm", "rudder_yaw_moment_Nm": "plant/moments/rudder_yaw_moment_Nm",
    "slip_nose": "plant/tyres/nose/slip", "slip_left": "plant/tyres/left/slip", "slip_right": "plant/tyres/right/slip",
    "fz_nose_N": "plant/tyres/nose/fz_N", "fz_left_N": "plant/tyres/left/fz_N", "fz_right_N": "plant/tyres/right/fz_N",
    "fx_nose_N": "plant/tyres/nose/fx_N", "fx_left_N": "plant/tyres/left/fx_N", "fx_right_N": "plant/tyres/right/fx_N",
    "fy_nose_N": "plant/tyres/nose/fy_N", "fy_left_N": "plant/tyres/left/fy_N", "fy_right_N": "plant/tyres/right/fy_N",
    "alpha_nose_deg": "plant/tyres/nose/slip_angle_deg", "alpha_main_deg": "plant/tyres/main/slip_angle_deg",
    "mu_left_gear": "plant/tyres/left/mu", "mu_right_gear": "plant/tyres/right/mu",
    "wheel_nose_radps": "plant/wheels/nose_radps", "wheel_left_radps": "plant/wheels/left_radps",
    "wheel_right_radps": "plant/wheels/right_radps",
    "left_main_y_m": "plant/gear/left_main/y_m", "right_main_y_m": "plant/gear/right_main/y_m", "nose_y_m": "plant/gear/nose/y_m",
}  # fmt: skip

# what the controller said, as its own node (or the SIL runner) saw it
CONTROLLER_PATHS = {
    "rudder_cmd_deg": "controller/command/rudder_deg", "yaw_moment_cmd_Nm": "controller/command/yaw_moment_Nm",
    "brake_cmd_left_Nm": "controller/command/brake_left_Nm", "brake_cmd_right_Nm": "controller/command/brake_right_Nm",
    "target_slip_left": "controller/command/target_slip_left", "target_slip_right": "controller/command/target_slip_right",
    "mode": "controller/status/mode", "faults": "controller/status/faults", "solve_time_us": "controller/solve/time_us",
}  # fmt: skip

DIAGNOSTIC_PATHS = {
    "est_vy_mps": "controller/estimate/vy_mps", "est_yaw_rate_radps": "controller/estimate/yaw_rate_radps",
    "est_y_m": "controller/estimate/y_m", "est_heading_rad": "controller/estimate/heading_rad",
    "yaw_moment_disturbance_Nm": "controller/estimate/yaw_moment_disturbance_Nm",
    "side_force_disturbance_N": "controller/estimate/side_force_disturbance_N",
    "line_y_m": "controller/plan/line_y_m",
}  # fmt: skip

ECU_PATHS = {
    "cmd_left_Nm": "ecu/cmd_left_Nm", "cmd_right_Nm": "ecu/cmd_right_Nm", "applied_left_Nm": "ecu/applied_left_Nm",
    "applied_right_Nm": "ecu/applied_right_Nm", "antiskid_left": "ecu/antiskid_left", "antiskid_right": "ecu/antiskid_right",
    "fault": "ecu/fault",
}  # fmt: skip

# what adhesion looks like: dry dark asphalt at 0.9 down to pale ice blue at 0.05
_DRY, _ICE = np.array([70, 70, 75]), np.array([200, 225, 245])
AIRCRAFT_RGB = (230, 120, 30)
PREDICTION_RGB = (40, 180, 80)


def surface_colour(mu: float) -> list[int]:
    f = float(np.clip((mu - 0.05) / 0.85, 0.0, 1.0))
    return [*(_ICE + f * (_DRY - _ICE)).astype(int).tolist(), 255]


def runway(rec: Recording, *, width_m: float, length_m: float, mu_left: float, mu_right: float, patches=()) -> None:
    """The runway, static: its two halves coloured by adhesion (and any patches), the edges and
    the centre line. Drawn under world/runway, which moves with the aircraft (see ``track``)."""
    rr = rerun()
    half = 0.5 * width_m
    # Filled areas as broad line strips (rerun's 2-D boxes are outlines): one strip along the
    # middle of each half, as wide as the half. Screen y is -y: the left half is drawn above.
    strips = [[[0.0, -0.5 * half], [length_m, -0.5 * half]], [[0.0, 0.5 * half], [length_m, 0.5 * half]]]
    colours = [surface_colour(mu_left), surface_colour(mu_right)]
    for p in patches:
        strips += [[[p.x_start_m, -0.5 * half], [p.x_end_m, -0.5 * half]], [[p.x_start_m, 0.5 * half], [p.x_end_m, 0.5 * half]]]
        colours += [surface_colour(p.mu_left), surface_colour(p.mu_right)]
    rec.static("world/runway/surface", rr.LineStrips2D(strips, colors=colours, radii=0.5 * half, draw_order=0.0))
    labels = [f"mu {mu_left:g} (left)", f"mu {mu_right:g} (right)"]
    rec.static("world/runway/surface_labels", rr.Points2D([[30.0, -0.5 * half], [30.0, 0.5 * half]], radii=0.01,
                                                          labels=labels, show_labels=True, draw_order=0.5))  # fmt: skip
    rec.static("world/runway/edges", rr.LineStrips2D([[[0.0, -half], [length_m, -half]], [[0.0, half], [length_m, half]]],
                                                     colors=[[255, 255, 255]], radii=0.25, draw_order=1.0))  # fmt: skip
    rec.static("world/runway/centre_line", rr.LineStrips2D([[[0.0, 0.0], [length_m, 0.0]]], colors=[[250, 250, 210]],
                                                           radii=0.1, draw_order=1.0))  # fmt: skip


def aircraft_shape(rec: Recording, *, nose_to_cg_m: float, main_to_cg_m: float, half_track_m: float) -> None:
    """The aircraft's outline and its three wheels, static in the body frame (world/aircraft,
    posed per period by ``track``): a plan view scaled to the gear geometry."""
    rr = rerun()
    a, b, c = nose_to_cg_m, main_to_cg_m, half_track_m
    length = 1.6 * (a + b)  # fuselage beyond the gear at both ends
    span = 4.5 * c
    nose, tail = a + 0.25 * (a + b), -b - 0.45 * (a + b)
    fus = 0.09 * length
    outline = [[nose, 0], [nose - 2.5, fus], [tail + 3, fus], [tail, 0.4 * fus], [tail, -0.4 * fus], [tail + 3, -fus],
               [nose - 2.5, -fus], [nose, 0]]  # fmt: skip
    wing = [[0.6 * b + 1.0, fus], [-b - 1.5, 0.5 * span], [-b - 3.5, 0.5 * span], [-b - 1.0, fus]]
    mirror = [[x, -y] for x, y in wing]
    rec.static("world/aircraft/outline", rr.LineStrips2D([outline, wing, mirror], colors=[AIRCRAFT_RGB], radii=0.15, draw_order=3.0))
    wheels = np.array([[a, 0.0], [-b, c], [-b, -c]])
    rec.static("world/aircraft/wheels", rr.Boxes2D(centers=wheels, half_sizes=[[0.7, 0.35]] * 3, colors=[[10, 10, 10]],
                                                   radii=0.35, draw_order=4.0))  # fmt: skip


def track(rec: Recording, t_s, x_m, y_m, heading_rad) -> None:
    """The top view over time as a moving map: the aircraft stays at screen x = 0 (posed in
    y and heading), the runway moves under it, so a 24 m runway 3 km long reads at any time."""
    x_m, y_m = np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float)
    n = len(x_m)
    rec.poses("world/runway", t_s, -x_m, np.zeros(n), np.zeros(n))
    rec.poses("world/aircraft", t_s, np.zeros(n), -y_m, -np.asarray(heading_rad, dtype=float))


def path(rec: Recording, x_m, y_m) -> None:
    """Where the aircraft went, on the runway (static, faint): its trail, and where it goes."""
    rr = rerun()
    step = max(1, len(x_m) // 2000)
    xy = np.column_stack([np.asarray(x_m)[::step], -np.asarray(y_m)[::step]])
    rec.static("world/runway/path", rr.LineStrips2D([xy], colors=[[*AIRCRAFT_RGB, 140]], radii=0.12, draw_order=2.0))


def plant(rec: Recording, series: dict[str, np.ndarray], *, runway_width_m: float, period_s: float, wall_s=None) -> None:
    """The plant's columns (one row per control period), its gears' edge margins, and the
    top view's poses."""
    t = series["t_s"]
    times = {"wall_s": wall_s, "period": np.rint(t / period_s)}
    rec.table(PLANT_PATHS, series, t, **times)
    for gear, col in (("left_main", "left_main_y_m"), ("right_main", "right_main_y_m"), ("nose", "nose_y_m")):
        if col in series:
            rec.scalars(f"plant/gear/{gear}/edge_margin_m", t, 0.5 * runway_width_m - np.abs(series[col]), **times)
    track(rec, t, series["x_m"], series["y_m"], np.radians(series["heading_deg"]))


def phase(rec: Recording, t_s: float, name: str, value: int) -> None:
    """The plant's phase: ROLLING through the run, then how it ended."""
    rec.scalars("plant/phase", [t_s], [value])
    rec.texts("plant/phase_log", [t_s], [f"phase {name}"], "INFO" if name in ("STOPPED", "TIME_UP") else "WARN")


def controller(rec: Recording, t_s, series: dict[str, np.ndarray], *, period_s: float, wall_s=None) -> None:
    rec.table(CONTROLLER_PATHS, series, t_s, wall_s=wall_s, period=np.rint(np.asarray(t_s) / period_s))


def diagnostics(rec: Recording, t_s, diags: list, speed_mps=None, *, before: str = "") -> str:
    """The estimator's states and disturbances, the solver's status (when it changes; ``before``
    is the previous batch's last, and the last is returned), and, for a predicting controller,
    its plan at every step: the input plan over the horizon (controller/plan/*) and the
    predicted path as a line strip ahead of the aircraft. A None entry (a step in the safe
    state, which estimates nothing) is left out."""
    keep = [i for i, d in enumerate(diags) if d is not None]
    if not keep:
        return before
    t_s = np.asarray(t_s, dtype=float)[keep]
    speed_mps = None if speed_mps is None else np.asarray(speed_mps)[keep]
    diags = [diags[i] for i in keep]
    cols = {name: np.array([getattr(d, name) for d in diags]) for name in DIAGNOSTIC_PATHS}
    rec.table(DIAGNOSTIC_PATHS, cols, t_s)
    status = [d.solver_status for d in diags]
    changed = [i for i, st in enumerate(status) if st and st != (status[i - 1] if i else before)]
    rec.texts("controller/solve/status", t_s[changed], [f"solver: {status[i]}" for i in changed],
              ["INFO" if status[i] == "solved" else "WARN" for i in changed])  # fmt: skip
    last = status[-1]
    planned = [i for i, d in enumerate(diags) if len(d.plan_t_s)]
    if not planned or speed_mps is None:
        return last
    # every plan has the controller's horizon: stack them, (steps, horizon) each
    ahead = np.array([diags[i].plan_t_s for i in planned])
    y = np.array([diags[i].plan_y_m for i in planned])
    rudder = np.degrees(np.array([diags[i].plan_rudder_rad for i in planned]))
    moment = np.array([diags[i].plan_yaw_moment_Nm for i in planned]) / 1e3
    # in the moving map the aircraft is at screen x = 0: the plan lies ahead of it, at the
    # present speed along the runway (a preview of the plan, not another prediction)
    x = np.asarray(speed_mps)[planned][:, None] * ahead
    strips = list(np.stack([x, -y], axis=-1))
    rud = list(np.stack([ahead, rudder], axis=-1))
    mt = list(np.stack([ahead, moment], axis=-1))
    tp = t_s[planned]
    rec.strips("world/prediction", tp, strips, color=[*PREDICTION_RGB, 255], radius=0.2)
    rec.strips("controller/plan/rudder_deg", tp, rud, color=[*PREDICTION_RGB, 255], radius=0.05)
    rec.strips("controller/plan/yaw_moment_kNm", tp, mt, color=[60, 90, 200, 255], radius=0.05)
    return last


def events(rec: Recording, t_s, mode, faults, *, before: tuple[int, int] = (-1, 0)) -> tuple[int, int]:
    """Mode changes and new fault flags as a text log: fallbacks and safe-state entries with
    their reason (the flags' names) at the time they happened. ``before``: the (mode, faults)
    the previous batch ended with; returns this batch's last, for the next."""
    from controllers.types import Fault, Mode

    t_s = np.asarray(t_s, dtype=float)
    mode, faults = np.asarray(mode, dtype=int), np.asarray(faults, dtype=int)
    prev_m = np.concatenate([[before[0]], mode[:-1]])
    prev_f = np.concatenate([[before[1]], faults[:-1]])
    texts, times, levels = [], [], []
    for i in np.flatnonzero((mode != prev_m) | (faults & ~prev_f != 0)):  # only the rows where something changed
        m, f, new = int(mode[i]), int(faults[i]), int(faults[i] & ~prev_f[i])
        if m != prev_m[i]:
            why = f" ({Fault(f)!s})" if f else ""
            texts.append(f"mode {Mode(m).name}{why}")
            times.append(t_s[i])
            levels.append("WARN" if m == Mode.SAFE else "INFO")
        if new:
            texts.append(f"fault raised: {Fault(new)!s}")
            times.append(t_s[i])
            levels.append("WARN")
    if len(mode):
        before = (int(mode[-1]), int(faults[-1]))
    rec.texts("controller/events", np.array(times), texts, levels)
    return before


# a controller node's row per period: what it said, and the speed its plan preview needs
CONTROLLER_ROW = ("t_s", "rudder_cmd_deg", "yaw_moment_cmd_Nm", "brake_cmd_left_Nm", "brake_cmd_right_Nm",
                  "target_slip_left", "target_slip_right", "mode", "faults", "solve_time_us", "speed_mps")  # fmt: skip


def controller_row(t_s: float, cmd, solve_us: float, speed_mps: float) -> tuple:
    return (t_s, math.degrees(cmd.rudder_cmd_rad), cmd.yaw_moment_cmd_Nm, cmd.brake_left_Nm, cmd.brake_right_Nm,
            cmd.target_slip_left, cmd.target_slip_right, int(cmd.mode), int(cmd.faults), solve_us, speed_mps)  # fmt: skip


def controller_batches(period_s: float, realtime: bool):
    """A RowLog writer for a controller node's rows; extras are (Diagnostics, wall time)."""
    state = {"before": (-1, 0), "status": ""}

    def write(rec: Recording, table: np.ndarray, extras: list) -> None:
        series = {name: table[:, i] for i, name in enumerate(CONTROLLER_ROW)}
        t = series["t_s"]
        walls = np.array([e[1] for e in extras]) if realtime else None
        controller(rec, t, series, period_s=period_s, wall_s=walls)
        state["before"] = events(rec, t, series["mode"], series["faults"], before=state["before"])
        state["status"] = diagnostics(rec, t, [e[0] for e in extras], speed_mps=series["speed_mps"], before=state["status"])

    return write


ECU_ROW = ("t_s", "cmd_left_Nm", "cmd_right_Nm", "applied_left_Nm", "applied_right_Nm", "antiskid_left",
           "antiskid_right", "fault")  # fmt: skip


def ecu_batches(realtime: bool):
    """A RowLog writer for the brake ECU node's rows (extras: the wall time of each)."""

    def write(rec: Recording, table: np.ndarray, walls: list) -> None:
        series = {name: table[:, i] for i, name in enumerate(ECU_ROW)}
        rec.table(ECU_PATHS, series, series["t_s"], wall_s=np.array(walls) if realtime else None)

    return write
