"""A controller as a bus node: ``hil controller``.

Event-driven in both modes: when WHEEL_SPEEDS, INERTIAL and RUNWAY_POSITION of one period (the
same alive counter) have arrived, it steps the controller and answers with RUDDER_CMD and
BRAKE_TORQUE_CMD carrying that counter, so the plant can match commands to sensors; every
tenth period also CTRL_STATUS. Simulated time is counted from the counters (a lost period
still advances it).

If the sensor frames stop or fail supervision for ``stale_after_s`` of wall time, it keeps
sending at the DBC rate, but in the safe state: the controller is stepped with an invalid
measurement (rudder neutral, symmetric braking, Mt* = 0) and CTRL_STATUS says SAFE with
SENSOR_STALE. It ends when PLANT_STATUS announces the end of the run.

Start-up: until the run starts (the first sensor frame, or the plant's "go", PLANT_STATUS Phase
ROLLING) it announces itself with CTRL_STATUS (Mode INIT) every 100 ms; only the start-up limit
applies then. In lockstep, sensor frames that stop for 100 cycle times (``peer_timeout_s``) once the run
has started mean the plant is gone.
"""

from __future__ import annotations

import dataclasses
import gc
import time
from pathlib import Path

import numpy as np

from controllers.types import Command, Fault, Measurement, Mode
from hil.artefacts.metrics import percentile
from hil.bus.codec import RigCodec
from hil.bus.signals import SENSOR_MESSAGES, Phase, command_frames, ctrl_status, measurement_from
from hil.config.scenario import Scenario
from hil.inject.injector import injector_for
from hil.nodes.node import (ANNOUNCE_PERIOD_S, PEER_LOST_EXIT, STARTUP_TIMEOUT_S, Node, log, peer_timeout_s,
                            try_realtime_priority)  # fmt: skip
from hil.nodes.warmup import controller_first_step
from hil.plugins import build_controller
from hil.sil.loop import controller_context

PLANT_SILENT_S = 10 * ANNOUNCE_PERIOD_S  # ten of the plant's start-barrier announcements missed: it is not there


@dataclasses.dataclass
class _LoopState:
    """The controller node's loop between frames (wall times from time.monotonic)."""

    started_wall: float
    last_set_wall: float = 0.0  # the last whole sensor set (or the start)
    last_safe_wall: float = 0.0  # the last safe command sent for stale sensors
    next_announce: float = 0.0
    last_meas: Measurement | None = None
    going: bool = False  # the run has started: the plant said go, or its sensor frames came
    plant_heard_wall: float = float("-inf")  # the plant's last start-barrier announcement
    sets: dict[int, dict[str, dict]] = dataclasses.field(default_factory=dict)  # sensor frames by counter, until whole


class ControllerNode:
    def __init__(self, scenario: Scenario, controller: str, bus, codec: RigCodec, *, realtime: bool,
                 out_dir: Path, stale_after_s: float | None = None, startup_timeout_s: float = STARTUP_TIMEOUT_S,
                 recording: tuple[Path | None, str, str | None] | None = None):  # fmt: skip
        self.scenario = scenario
        self.controller_name = controller
        ctx = dataclasses.replace(controller_context(scenario), realtime=realtime)
        self.ctrl = build_controller(controller, ctx)  # behind the guard: a failing plugin sends the safe state
        self.node = Node("CTRL", bus, codec, sends=("RUDDER_CMD", "BRAKE_TORQUE_CMD", "CTRL_STATUS"),
                         receives=(*SENSOR_MESSAGES, "PLANT_STATUS"))  # fmt: skip
        self.node.faults = injector_for(scenario.faults, "CTRL", codec)  # the scenario's [faults] in its sending
        self.realtime = realtime
        self.out_dir = Path(out_dir)
        self.stale_after_s = stale_after_s or peer_timeout_s(codec, "WHEEL_SPEEDS", realtime=True)
        self.lockstep_timeout_s = peer_timeout_s(codec, "WHEEL_SPEEDS", realtime=False)
        self.startup_timeout_s = startup_timeout_s
        self.abort_cause = ""
        self.period = scenario.control_period_s
        self.status_every = round(codec.cycle_time_s("CTRL_STATUS") / self.period)
        self.solve_us: list[float] = []
        self.safe_periods = 0
        self.steps_over_period = 0  # steps whose compute took longer than the control period
        self._failure_logged = False
        self.periods = 0
        self._k: int | None = None
        self._last_counter = 0
        self._last_cmd: Command | None = None
        self._brake_status_seen = False
        self._brake_status_was_lost = False
        self.brake_status_lost_periods = 0
        self._log = None
        if recording is not None:
            from hil.recording import log as entities
            from hil.recording.rows import RowLog
            from hil.recording.stream import Recording

            self._entities = entities
            self._log = RowLog(Recording(*recording), entities.controller_batches(self.period, realtime))
            self._diagnose = self.ctrl.diagnostics if getattr(self.ctrl.inner, "diagnostics", None) else None
        controller_first_step(scenario, controller, ctx, codec, diagnostics=recording is not None)  # before it says it is there

    def run(self) -> int:
        if self.realtime:
            try_realtime_priority("controller", 40)  # below the plant, above everything else
            gc.collect()
            gc.freeze()
        node = self.node
        st = _LoopState(started_wall=time.monotonic())
        st.last_set_wall = st.next_announce = st.started_wall
        ended = False
        while not node.stopping:
            dec = node.poll(0.005, None if self.realtime else self._t())
            now = time.monotonic()
            if dec is not None and dec.name == "PLANT_STATUS":
                st.plant_heard_wall = now
            if not st.going and not self._before_start(st, now):
                break
            if st.going and not self.realtime and dec is None and now - st.last_set_wall > self.lockstep_timeout_s:
                self.abort_cause = f"lockstep: no sensor frames for {self.lockstep_timeout_s:g} s; the plant is gone"
                log("controller", self.abort_cause)
                break
            if dec is not None and self._on_frame(st, dec, now):
                ended = True
                break
            if (self.realtime and st.last_meas is not None and now - st.last_set_wall > self.stale_after_s
                    and now - st.last_safe_wall >= self.period):  # fmt: skip
                # sensors gone stale: keep the actuators in the safe state at the DBC rate
                st.last_safe_wall = now
                self._advance((self._last_counter + 1) & 0xF)
                self._answer(dataclasses.replace(st.last_meas, valid=False), self._last_counter, stale=True)
        self._finish(ended)
        return PEER_LOST_EXIT if self.abort_cause else 0

    def _before_start(self, st: _LoopState, now: float) -> bool:
        """Before the run starts: announce at the start barrier's rate; False once the start-up
        limit has passed without a plant. A plant still announcing decides the start (it waits
        for every peer on a start-up limit of its own, and says why the run does not start);
        the controller's limit is for a plant it does not hear."""
        if now - st.started_wall > self.startup_timeout_s and now - st.plant_heard_wall > PLANT_SILENT_S:
            self.abort_cause = f"start-up: no frame from the plant within {self.startup_timeout_s:.0f} s"
            log("controller", self.abort_cause)
            return False
        if now >= st.next_announce:
            self.node.send("CTRL_STATUS", ctrl_status(Command(0.0, 0.0, 0.0, 0.0, mode=Mode.INIT), 0.0), announce=True)
            st.next_announce = now + ANNOUNCE_PERIOD_S
        return True

    def _on_frame(self, st: _LoopState, dec, now: float) -> bool:
        """One frame taken: a whole sensor set is answered; True once the plant says the run ended."""
        node = self.node
        if dec.name == "PLANT_STATUS" and dec.values["Phase"] >= Phase.STOPPED:
            return True
        if not st.going and (dec.name in SENSOR_MESSAGES or dec.name == "PLANT_STATUS" and dec.values["Phase"] == Phase.ROLLING):
            st.going, st.last_set_wall = True, now
        if dec.name not in SENSOR_MESSAGES:
            return False
        if self._k is None and not self.realtime:
            # period 0: the plant has waited out every announcement, so from here the
            # brake ECU's counters are the run's (lockstep restarts them at period 0)
            node.reset_supervision(tuple(m for m in node.supervisors if m not in SENSOR_MESSAGES))
        got = st.sets.setdefault(dec.counter, {})
        got[dec.name] = dec.values
        if len(got) == len(SENSOR_MESSAGES):
            del st.sets[dec.counter]
            st.sets = {c: v for c, v in st.sets.items() if (dec.counter - c) % 16 < 8}  # drop stale partial sets
            valid = all(node.supervisors[m].valid for m in SENSOR_MESSAGES)
            st.last_meas = measurement_from(got, valid=valid)
            self._advance(dec.counter)
            self._answer(st.last_meas, dec.counter)
            st.last_set_wall = now
        return False

    def _t(self) -> float:
        return 0.0 if self._k is None else self._k * self.period

    def _advance(self, counter: int) -> None:
        if self._k is None:
            self._k = 0
        else:
            self._k += (counter - self._last_counter) % 16 or 16
        self._last_counter = counter

    def _answer(self, meas, counter: int, stale: bool = False) -> None:
        t0 = time.perf_counter()
        self.node.sim_time_s = self._t()  # the faults' schedule runs on simulated time
        cmd = self.ctrl.step(self._t(), meas)
        solve_us = (time.perf_counter() - t0) * 1e6
        if solve_us > self.period * 1e6:
            self.steps_over_period += 1  # in real time the command came after the next sensors
        if self.ctrl.failure is not None and not self._failure_logged:
            log("controller", f"{self.ctrl.name} failed at t = {self.ctrl.failure.t_s:.2f} s: {self.ctrl.failure.reason}; "
                              "the safe state from now on (CONTROLLER_ERROR)")  # fmt: skip
            self._failure_logged = True
        if stale:
            cmd = dataclasses.replace(cmd, mode=Mode.SAFE, faults=cmd.faults | Fault.SENSOR_STALE)
            self.safe_periods += 1
        if self._brake_status_lost():
            # without the ECU's report the controller cannot know what the gears get, so it
            # stops asking for a yaw moment from them: both brakes at the mean, the rudder on
            mean = 0.5 * (cmd.brake_left_Nm + cmd.brake_right_Nm)
            cmd = dataclasses.replace(cmd, brake_left_Nm=mean, brake_right_Nm=mean, yaw_moment_cmd_Nm=0.0,
                                      faults=cmd.faults | Fault.BRAKE_STATUS_LOST)  # fmt: skip
            self.brake_status_lost_periods += 1
        self.solve_us.append(solve_us)
        self._last_cmd = cmd
        if self._log is not None:
            diag = self._diagnose() if self._diagnose is not None and not stale else None
            self._log.add(self._entities.controller_row(self._t(), cmd, solve_us, meas.ground_speed_mps), (diag, time.time()))
        for msg, values in command_frames(cmd).items():
            self.node.send(msg, values, counter=counter)
        if self.periods % self.status_every == 0:
            self.node.send("CTRL_STATUS", ctrl_status(cmd, solve_us))
        self.periods += 1

    def _brake_status_lost(self) -> bool:
        """BRAKE_STATUS came and stopped (or turned INVALID): the brake ECU, or its report, is
        gone. A rig without an ECU (the plant's own brakes) sends none, and that is not a loss."""
        now = time.monotonic() if self.realtime else self._t()
        if self.node.valid("BRAKE_STATUS", now):
            self._brake_status_seen = True
            return False
        if self._brake_status_seen and not self._brake_status_was_lost:
            log("controller", f"BRAKE_STATUS lost at t = {self._t():.2f} s: no differential braking (BRAKE_STATUS_LOST)")
        self._brake_status_was_lost = self._brake_status_seen
        return self._brake_status_seen

    def _finish(self, ended: bool) -> None:
        if not ended and self._last_cmd is not None:
            # stopped (a signal, a lost plant): leave the actuators safe, rudder neutral and
            # symmetric braking, in case anything still applies commands from the bus
            mean = 0.5 * (self._last_cmd.brake_left_Nm + self._last_cmd.brake_right_Nm)
            safe = Command(0.0, mean, mean, 0.0, mode=Mode.SAFE, faults=self._last_cmd.faults)
            counter = (self._last_counter + 1) & 0xF
            for msg, values in command_frames(safe).items():
                self.node.send(msg, values, counter=counter)
            self.node.send("CTRL_STATUS", ctrl_status(safe, 0.0))
        finished = Command(0.0, 0.0, 0.0, 0.0, mode=Mode.FINISHED)
        self.node.send("CTRL_STATUS", ctrl_status(finished, 0.0))
        if self._log is not None:
            self._log.close()
        solve = np.array(self.solve_us) if self.solve_us else np.zeros(1)
        self.node.write_stats(
            self.out_dir,
            {
                "controller": self.controller_name,
                "periods": self.periods,
                "safe_periods": self.safe_periods,
                "solver_fallbacks": getattr(self.ctrl.inner, "fallbacks", 0),
                "steps_over_period": self.steps_over_period,
                **self.ctrl.report(),
                "solve_time_p50_us": percentile(solve, 50),
                "solve_time_p99_us": percentile(solve, 99),
                "solve_time_max_us": float(solve.max()),
                "ended_by_plant": ended,
                "brake_status_lost_periods": self.brake_status_lost_periods,
                "abort_cause": self.abort_cause,
            },
        )
        log("controller", f"{self.controller_name}: {self.periods} periods, {self.safe_periods} in the safe state")
