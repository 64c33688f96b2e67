"""The software-in-the-loop runner: plant and controller in one process, as fast as possible.

Each control period: sensors -> measurement -> controller.step -> plant.step over the period.
The controller's solve time is measured here, around ``step``: controllers never read a clock.
"""

from __future__ import annotations

import gc
import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from controllers.base import ControllerContext
from controllers.types import Command, Measurement
from hil.artefacts.metrics import compute_metrics, trade_metrics
from hil.artefacts.names import SERIES_COLUMNS
from hil.bus.codec import RigCodec
from hil.bus.signals import (WireQuantiser, brake_status_frame, command_frames, command_from, measurement_from, plant_inputs,
                             sensor_frames)  # fmt: skip
from hil.config.fault_plan import Faults, check_brakes
from hil.config.scenario import Scenario
from hil.plugins import build_controller
from hil.artefacts.names import RunStatus
from plant.aircraft import AircraftPlant
from plant.records import PlantInputs, PlantOutputs, Sensors
from plant.ecu_model import BrakeEcu

COLUMNS = SERIES_COLUMNS  # hil.artefacts.names: one list, which hil test's specs are checked against


def ideal_measurement(sensors: Sensors) -> Measurement:
    """Sensor readings as floats, no wire: the plant's record is the controller's (a new one each step)."""
    return sensors


def _float_inputs(cmd: Command) -> PlantInputs:
    return PlantInputs(rudder_cmd_rad=cmd.rudder_cmd_rad, brake_cmd_left_Nm=cmd.brake_left_Nm, brake_cmd_right_Nm=cmd.brake_right_Nm)


@dataclass
class RunResult:
    scenario: Scenario
    controller: str
    series: dict[str, np.ndarray]
    metrics: dict
    end_reason: str
    diagnostics: list | None = None  # the controller's Diagnostics per period, if asked for
    brakes: str = "internal"  # internal, or ecu: the emulated brake ECU between command and plant


def end_reason(out: PlantOutputs, scenario: Scenario) -> str | None:
    """Why a run stops here, or None: stopped, far off the runway, past its end, out of time."""
    rw = scenario.plant.runway
    if out.speed_mps < 1.0:
        return "stopped"
    if abs(out.state.y_m) > rw.width_m:
        return "off_runway"
    if out.state.x_m > rw.length_m:
        return "overran_end"
    if out.t_s >= scenario.max_time_s - 1e-9:
        return "max_time"
    return None


def row(out: PlantOutputs, cmd: Command, inputs: PlantInputs, solve_s: float) -> tuple:
    """One time-series row: the plant after a period, what the controller said, and what
    reached the plant (``inputs``, after the wire)."""
    s = out.state
    deg = math.degrees
    return (
        out.t_s, s.x_m, s.y_m, deg(s.heading_rad), deg(out.sideslip_rad), out.speed_mps, s.vx_mps,
        s.vy_mps, deg(s.yaw_rate_radps), s.ax_mps2, s.ay_mps2, deg(inputs.rudder_cmd_rad),
        deg(s.rudder_rad), cmd.yaw_moment_cmd_Nm, out.brake_yaw_moment_Nm, out.rudder_yaw_moment_Nm,
        inputs.brake_cmd_left_Nm, inputs.brake_cmd_right_Nm, s.brake_left_Nm, s.brake_right_Nm, out.slip_nose,
        out.slip_left, out.slip_right, cmd.target_slip_left, cmd.target_slip_right, out.fz_nose_N,
        out.fz_left_N, out.fz_right_N, out.left_main_y_m, out.right_main_y_m, out.left_main_vy_mps,
        out.right_main_vy_mps, s.distance_m, cmd.estimated_vy_mps, int(cmd.mode), solve_s * 1e6,
        s.nose_wheel_radps, s.left_wheel_radps, s.right_wheel_radps, out.fx_nose_N, out.fy_nose_N, out.fx_left_N,
        out.fy_left_N, out.fx_right_N, out.fy_right_N, deg(out.alpha_nose_rad), deg(out.alpha_main_rad), out.nose_y_m,
        out.mu_left_gear, out.mu_right_gear, deg(s.rudder_rate_radps), int(cmd.faults), cmd.delivered_yaw_moment_Nm,
        cmd.braking_given_up_N,
    )  # fmt: skip


def controller_context(scenario: Scenario) -> ControllerContext:
    p = scenario.plant
    return ControllerContext(
        aircraft=p.aircraft,
        mu_left=p.runway.mu_left,
        mu_right=p.runway.mu_right,
        target_decel_mps2=scenario.target_decel_mps2,
        control_period_s=scenario.control_period_s,
        min_decel_mps2=scenario.min_decel_mps2,
        runway_width_m=p.runway.width_m,
    )


def _ecu_loop(quantiser: WireQuantiser, ecu: BrakeEcu, period_s: float, faults: Faults):
    """measure/actuate with the brake ECU in between: period k's command and wheel speeds step
    the ECU from t = k * period (its brakes as the scenario's brake failures leave them), and
    the plant applies the torques it reports."""
    state = {"k": 0, "wheels": None}

    def measure(sensors: Sensors) -> Measurement:
        frames = quantiser.through(sensor_frames(sensors))
        w = frames["WHEEL_SPEEDS"]
        state["wheels"] = (w["NoseWheelSpeed"], w["LeftMainWheelSpeed"], w["RightMainWheelSpeed"])
        return measurement_from(frames)

    def actuate(cmd: Command) -> PlantInputs:
        frames = quantiser.through(command_frames(cmd))
        torque = frames["BRAKE_TORQUE_CMD"]
        t = state["k"] * period_s
        st = ecu.step(t, period_s, (torque["LeftBrakeTorqueCmd"], torque["RightBrakeTorqueCmd"]), state["wheels"], faults.brake_capacity(t))
        state["k"] += 1
        status = quantiser.through({"BRAKE_STATUS": brake_status_frame(st)})["BRAKE_STATUS"]
        return plant_inputs(command_from(frames), status)

    return measure, actuate


def _exchange(scenario: Scenario, wire: bool, brakes: str, codec: RigCodec | None):
    """(measure, actuate): the plant's sensors to the controller's measurement, its command to
    the plant's inputs; through the DBC's frames with ``wire``, through the brake ECU too with
    ``brakes="ecu"``, as floats otherwise."""
    if not wire:
        return ideal_measurement, _float_inputs
    quantiser = WireQuantiser(codec or RigCodec())
    if brakes == "ecu":
        return _ecu_loop(quantiser, BrakeEcu(scenario.plant.aircraft), scenario.control_period_s, scenario.faults)
    return quantiser.measure, quantiser.actuate


def _loop(scenario: Scenario, plant: AircraftPlant, ctrl, exchange, progress, diagnostics: bool):
    """The closed loop to its end: (rows, the controller's diagnostics or None, the end reason,
    the loop's wall time in s)."""
    measure, actuate = exchange
    clock = time.perf_counter
    rows: list[tuple] = []
    # for the recording (a few us a step); a controller without an estimator has nothing to say
    diagnose = ctrl.diagnostics
    diags: list | None = [] if diagnostics and getattr(ctrl.inner, "diagnostics", None) is not None else None
    # a full-state law (controllers.track, the oracle's check) reads the plant itself, beside the measurement
    observe = getattr(ctrl.inner, "observe_plant_state", None) if getattr(ctrl.inner, "full_state", False) else None
    out = plant.outputs(0.0)
    period = scenario.control_period_s
    k = 0
    next_progress = 1.0
    wall0 = clock()
    # Python's cyclic collector, off for the loop: it would re-scan the growing tables of rows
    # and diagnostics again and again (3 % of an mpc run). The loop's garbage goes by reference
    # counting; a cycle, if any, waits until the run ends.
    collecting = gc.isenabled()
    gc.disable()
    try:
        while True:
            meas = measure(out.sensors)
            if observe is not None:
                observe(plant.state_array())
            t0 = clock()
            cmd = ctrl.step(k * period, meas)  # as the controller node counts it
            solve = clock() - t0
            if diags is not None:
                diags.append(diagnose())
            inputs = actuate(cmd)
            rows.append(row(out, cmd, inputs, solve))
            reason = end_reason(out, scenario)
            if reason:
                break
            out = plant.step(k * period, inputs)  # time from the step count: no summed rounding
            k += 1
            if progress and out.t_s >= next_progress:
                progress(out.t_s)
                next_progress += 1.0
    finally:
        if collecting:
            gc.enable()
    return rows, diags, reason, clock() - wall0


def run_sil(
    scenario: Scenario,
    controller: str,
    *,
    wire: bool = True,
    progress: Callable[[float], None] | None = None,
    controller_options: dict | None = None,
    codec: RigCodec | None = None,
    brakes: str = "internal",
    diagnostics: bool = False,
) -> RunResult:
    """Run one closed loop to its end. With ``wire`` (the default) every value the plant and
    the controller exchange is saturated and quantised as the DBC's frames carry it (``codec``:
    the rig's DBC, or a mapped one from ``load_codec``), so a SIL run and a lockstep bus run of
    the same scenario give the same trajectory; without it they pass as floats
    (``ideal_measurement``). ``brakes="ecu"``: the emulated brake ECU between command and plant,
    stepped as the lockstep brake-ecu node steps it (the period's command and wheel speeds in,
    its BRAKE_STATUS through the wire to the plant), so it equals ``hil run --brakes ecu``."""
    if brakes not in ("internal", "ecu"):
        raise ValueError(f"brakes: expected internal or ecu, got {brakes!r}")
    if brakes == "ecu" and not wire:
        raise ValueError("brakes='ecu' needs the wire: the ECU is stepped on the frames' values")
    check_brakes(scenario.faults, brakes, scenario.source)  # a brake failure where no ECU runs is refused, not dropped
    cfg = scenario.plant
    plant = AircraftPlant(cfg, steps_per_call=round(scenario.control_period_s / cfg.physics_dt_s))
    ctrl = build_controller(controller, controller_context(scenario), **(controller_options or {}))
    exchange = _exchange(scenario, wire, brakes, codec)
    rows, diags, reason, wall = _loop(scenario, plant, ctrl, exchange, progress, diagnostics)
    table = np.array(rows, dtype=float)
    series = {name: table[:, i] for i, name in enumerate(COLUMNS)}
    metrics = compute_metrics(
        series, scenario=scenario.name, controller=ctrl.name, runway_width_m=cfg.runway.width_m, wall_time_s=wall
    )
    metrics.update(trade_metrics(metrics, series, target_decel_mps2=scenario.target_decel_mps2, mass_kg=cfg.aircraft.mass_kg))
    metrics["end_reason"] = reason
    failed = ctrl.report()
    metrics.update(status=RunStatus.CONTROLLER_ERROR if failed["controller_error"] else RunStatus.COMPLETED,
                   status_reason=failed["controller_error"], controller_failed_at_s=failed["controller_failed_at_s"],
                   commands_limited=failed["commands_limited"])  # fmt: skip
    return RunResult(scenario=scenario, controller=ctrl.name, series=series, metrics=metrics, end_reason=reason,
                     diagnostics=diags, brakes=brakes)  # fmt: skip
