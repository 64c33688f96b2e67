"""A node's first step, taken once before it says it is there, and thrown away.

Ready means ready: a node announces itself at the start barrier (and prints READY) only when it
can answer within one period. The first call of a numba kernel loads it from the cache (tens of
milliseconds) or compiles it (seconds, more on a loaded machine); an OSQP workspace is set up on
the first solve; rerun loads on the first logged row. All of that happens here, on a throwaway
copy of what the node runs, fed a measurement made the way the node makes one (the scenario's
first sensor frames through the codec), so none of it falls into the run's first period. Start-up
is the start-up limit's business (``--startup-timeout``); run-time time-outs never see it.

``python -m hil.kernels.warm`` calls the same functions for every controller, so that what a node
compiles here is what the warm-up compiled.
"""

from __future__ import annotations

import dataclasses

from controllers.types import Measurement
from hil.bus.codec import RigCodec
from hil.bus.signals import command_frames, measurement_from, sensor_frames
from hil.config.scenario import Scenario
from hil.plugins import build_controller
from plant.aircraft import AircraftPlant
from plant.records import PlantInputs
from plant.ecu_model import BrakeEcu


def _wire_measurement(scenario: Scenario, codec: RigCodec) -> Measurement:
    """The scenario's first sensor frames, encoded and decoded as the controller node gets them."""
    out = AircraftPlant(scenario.plant).outputs(0.0)
    frames = {}
    for name, values in sensor_frames(out.sensors).items():
        frames[name] = codec.decode(codec.encode(name, values, 0)).values
    return measurement_from(frames)


def controller_first_step(scenario: Scenario, name: str, ctx, codec: RigCodec, *, diagnostics: bool) -> None:
    """Step a throwaway ``name`` controller as the node would: a valid period, its diagnostics
    when the run records them, then an invalid one (the safe-state path a stale sensor takes)."""
    ctrl = build_controller(name, ctx)
    meas = _wire_measurement(scenario, codec)
    period = scenario.control_period_s
    for k, m in enumerate((meas, meas, dataclasses.replace(meas, valid=False))):
        cmd = ctrl.step(k * period, m)
        if diagnostics:
            ctrl.diagnostics()
        for msg, values in command_frames(cmd).items():
            codec.encode(msg, values, k)


def plant_first_step(scenario: Scenario, *, realtime: bool, brakes: str) -> None:
    """A throwaway plant stepped as the node steps it (a control period in lockstep, one
    physics step in real time; the ECU's reported torques or the plant's own hydraulics)."""
    steps = 1 if realtime else round(scenario.control_period_s / scenario.plant.physics_dt_s)
    plant = AircraftPlant(scenario.plant, steps_per_call=steps)
    applied = 0.0 if brakes == "ecu" else None
    inputs = PlantInputs(brake_applied_left_Nm=applied, brake_applied_right_Nm=applied)
    plant.step(0.0, inputs)
    plant.step(steps * scenario.plant.physics_dt_s, PlantInputs())


def ecu_first_step(scenario: Scenario) -> None:
    ecu = BrakeEcu(scenario.plant.aircraft)
    period = scenario.control_period_s
    ecu.step(0.0, period, (0.0, 0.0), (0.0, 0.0, 0.0))
    ecu.step(period, period, None, None)


def before_fork(scenario: Scenario, controller: str | None, codec: RigCodec, *, realtime: bool, brakes: str,
                recording: bool) -> None:  # fmt: skip
    """What each node of a run would load for itself, loaded once in ``hil run`` before it forks
    them (``hil.nodes.forked``): rerun where the nodes record, and the kernels and the solver's
    modules through the same first steps the nodes take (then a node's own first step finds
    them in memory). ``controller`` None: no controller node (one outside the rig). A failure
    here is left for the node to meet and report, as it would without this."""
    import dataclasses

    from hil.sil.loop import controller_context

    if recording:
        from hil.recording import stream

        stream.rerun()
    try:
        plant_first_step(scenario, realtime=realtime, brakes="ecu" if brakes != "internal" else "internal")
        if brakes == "ecu":
            ecu_first_step(scenario)
        if controller is not None:
            ctx = dataclasses.replace(controller_context(scenario), realtime=realtime)
            controller_first_step(scenario, controller, ctx, codec, diagnostics=recording)
    except Exception:  # noqa: BLE001 - a plugin that fails to build fails in its node, where the guard and the report are
        pass
