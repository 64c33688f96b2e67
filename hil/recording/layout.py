"""The default layout stored in every recording: what a reviewer sees at first open.

Left, the top view (moving map of the runway around the aircraft, its trail and the MPC's
prediction) over the study's panels (a)-(g) of Fig. 11 as time series; right, the controller
(estimate, solve time, events), and for bus runs the CAN text log and the timing plots. With
several controllers (``hil compare``) every panel overlays them, one prefix each.
"""

from __future__ import annotations

import functools

from hil.recording.stream import rerun

# (title, entity paths under a run's prefix): the study's Fig. 11, in its order
PANELS = (
    ("(a) lateral position y [m] (+y left)", ("plant/state/y_m", "plant/gear/left_main/y_m", "plant/gear/right_main/y_m",
                                               "controller/plan/line_y_m")),
    ("(b) longitudinal velocity [m/s]", ("plant/state/speed_mps",)),
    ("(c) direction angle [deg]", ("plant/state/heading_deg",)),
    ("(d) sideslip angle of the C.G. [deg]", ("plant/state/sideslip_deg",)),
    ("(e) rudder angle [deg]", ("plant/actuators/rudder_deg", "controller/command/rudder_deg")),
    ("(f) additional yaw moment [N m]", ("controller/command/yaw_moment_Nm", "plant/moments/brake_yaw_moment_Nm")),
    ("(g) slip ratio of main wheels", ("plant/tyres/left/slip", "plant/tyres/right/slip")),
    ("brake torques [N m]: commanded, applied by the ECU, at the wheels",
     ("ecu/cmd_left_Nm", "ecu/cmd_right_Nm", "ecu/applied_left_Nm", "ecu/applied_right_Nm",
      "plant/actuators/brake_left_Nm", "plant/actuators/brake_right_Nm")),
)
# the top view's window around the aircraft (screen x along the runway, screen y = -y)
VIEW_X_M = (-40.0, 140.0)
VIEW_Y_M = (-18.0, 18.0)


def _contents(prefixes: list[str], paths) -> list[str]:
    return [f"+ /{p + '/' if p else ''}{path}" for p in prefixes for path in paths]


def build(prefixes: list[str] = ("",), *, bus: bool = False):
    """The blueprint for a run (``prefixes == [""]``) or a comparison (one prefix per
    controller); ``bus`` adds the CAN and timing panels."""
    return _build(tuple(prefixes), bus)


@functools.lru_cache(maxsize=8)
def _build(prefixes: tuple[str, ...], bus: bool):
    # built once per process: a layout is a few hundred small objects (3-5 ms)
    rr = rerun()
    rrb = rr.blueprint
    prefixes = list(prefixes)
    top = prefixes[0]
    world = f"/{top}/world" if top else "/world"
    top_view = rrb.Spatial2DView(
        name="runway (top view, moving with the aircraft)" + (f": {top}" if top else ""), origin=world,
        visual_bounds=rrb.VisualBounds2D(x_range=list(VIEW_X_M), y_range=list(VIEW_Y_M)),
        background=[120, 150, 110],
    )  # fmt: skip
    panels = [rrb.TimeSeriesView(name=title, origin="/", contents=_contents(prefixes, paths)) for title, paths in PANELS]
    study = rrb.Grid(*panels, grid_columns=2, name="the study's panels (a)-(g)")
    side = [
        rrb.TimeSeriesView(name="lateral-velocity estimate [m/s]", origin="/",
                           contents=_contents(prefixes, ("controller/estimate/vy_mps", "plant/state/vy_mps"))),
        rrb.TimeSeriesView(name="disturbance estimates", origin="/",
                           contents=_contents(prefixes, ("controller/estimate/yaw_moment_disturbance_Nm",
                                                         "controller/estimate/side_force_disturbance_N"))),
        rrb.TimeSeriesView(name="solve time [us]", origin="/", contents=_contents(prefixes, ("controller/solve/time_us",))),
        rrb.TextLogView(name="controller events", origin="/", contents=_contents(prefixes, ("controller/events", "controller/solve/status"))),
    ]  # fmt: skip
    if bus:
        side += [
            rrb.TextLogView(name="CAN frames and rejections", origin="/bus", contents=["+ /bus/frames", "+ /bus/rejected"]),
            rrb.TimeSeriesView(name="period per message [ms]", origin="/bus/timing/period_ms"),
            rrb.TimeSeriesView(name="sensor-to-command latency [ms]", origin="/bus/timing/latency_ms"),
        ]
    layout = rrb.Horizontal(
        rrb.Vertical(top_view, study, row_shares=[1, 3]),
        rrb.Vertical(*side),
        column_shares=[3, 1],
    )
    return rrb.Blueprint(
        layout,
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="sim_time"),
        auto_views=False,
    )
