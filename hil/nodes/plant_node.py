"""The plant as a bus node: ``hil plant``.

Start barrier (both modes): before period 0 the plant announces itself (PLANT_STATUS, Phase
INIT, every 100 ms) and waits until every peer the run needs has announced itself: the
controller with CTRL_STATUS, the brake ECU (``brakes="ecu"``) with BRAKE_STATUS. Nodes may take
a minute to start on a slow machine, so this wait has its own generous limit
(``startup_timeout_s``) and, when it expires, names who is missing. In lockstep the plant then
says "go" (Phase ROLLING) until no announcement has come for ``QUIET_S``, and starts every
supervision afresh: lockstep counters restart at period 0, and no start-up frame may fall into
that sequence. Run-time time-outs start only after the barrier.

Lockstep: publish the sensor frames of period k (alive counter k mod 16), wait until that
period's RUDDER_CMD and BRAKE_TORQUE_CMD (and BRAKE_STATUS with ``brakes="ecu"``) arrive with
the same counter, then advance one control period. Deterministic whatever the machine's load,
and the same trajectory as ``hil sil``.

Real time: 1 kHz physics on wall-clock deadlines, the sensor frames every 10 ms, the latest
valid command applied at once. A step that ends after its deadline is an overrun: counted and
reported in PLANT_STATUS.OverrunCount, never absorbed. The rudder path (RUDDER_CMD) and the brake
path (BRAKE_STATUS from the ECU, or BRAKE_TORQUE_CMD with internal brakes) time out apart: a path
without a VALID frame for ``command_timeout_s`` (5 cycle times) goes to its safe default (rudder
neutral; both brakes at the mean of the last torques: no yaw moment) and PLANT_STATUS.CommandTimeout
flags it (bit 0 rudder, bit 1 brakes).
"""

from __future__ import annotations

import gc
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from controllers.types import Command, Fault, Mode
from hil.artefacts.folder import write_json, write_timeseries
from hil.artefacts.metrics import compute_metrics, percentile, trade_metrics
from hil.bus.codec import RigCodec
from hil.bus.signals import END_PHASE, Phase, sensor_frames
from hil.config.scenario import Scenario
from hil.inject.injector import injector_for
from hil.nodes.channel import say
from hil.nodes.node import ANNOUNCE_PERIOD_S, STARTUP_TIMEOUT_S, Node, log, peer_timeout_s, try_realtime_priority
from hil.nodes.restbus_node import RestbusSender
from hil.nodes.warmup import plant_first_step
from hil.sil.loop import COLUMNS, end_reason, row
from plant.aircraft import AircraftPlant
from plant.records import PlantInputs, PlantOutputs

SWITCH_INTERVAL_S = 2e-4  # real time with a recording thread: it never holds the interpreter past this
QUIET_S = 3 * ANNOUNCE_PERIOD_S  # no announcement for three of their periods: every peer heard "go"
ANNOUNCERS = {"CTRL_STATUS": "controller (CTRL_STATUS)", "BRAKE_STATUS": "brake ECU (BRAKE_STATUS)"}


class PlantNode:
    def __init__(
        self, scenario: Scenario, bus, codec: RigCodec, *, brakes: str = "internal", out_dir: Path,
        duration_s: float | None = None, command_timeout_s: float | None = None, startup_timeout_s: float = STARTUP_TIMEOUT_S,
        recording: tuple[Path | None, str, str | None] | None = None, restbus: bool = False,
    ):  # fmt: skip
        self.scenario = scenario
        # restbus: the run has one (hil.nodes.restbus_node): in real time a node of its own, waited
        # for at the barrier by its first message; in lockstep the plant sends it (run_lockstep)
        cyclic = [r.name for r in codec.restbus if r.cyclic]
        self.restbus_sign = cyclic[0] if restbus and cyclic else None
        self.rest: RestbusSender | None = None
        heard = () if self.restbus_sign is None else (self.restbus_sign,)
        self.node = Node("PLANT", bus, codec, sends=("WHEEL_SPEEDS", "INERTIAL", "RUNWAY_POSITION", "PLANT_STATUS"),
                         receives=("RUDDER_CMD", "BRAKE_TORQUE_CMD", "CTRL_STATUS", "BRAKE_STATUS", *heard), hears=heard)  # fmt: skip
        self.node.faults = injector_for(scenario.faults, "PLANT", codec)  # the scenario's [faults] in its sending
        self.brakes = brakes
        self.out_dir = Path(out_dir)
        self.duration_s = duration_s
        # real time: a path without a VALID frame for this long goes to its safe default
        self.command_timeout_s = command_timeout_s or peer_timeout_s(codec, "RUDDER_CMD", realtime=True)
        self.lockstep_timeout_s = peer_timeout_s(codec, "RUDDER_CMD", realtime=False)
        self.startup_timeout_s = startup_timeout_s
        self.abort_cause = ""  # why an aborted run ended: a peer that never came or went silent
        self.startup_s: float | None = None  # wall time the start barrier took
        self.period = scenario.control_period_s
        self.steps = round(self.period / scenario.plant.physics_dt_s)
        self.rows: list[tuple] = []
        self.recording = recording  # (file, recording id, live URL): this node's share of the run's recording
        self._log = None
        self._next_progress = 1.0
        self.overruns = 0
        self.realtime_priority: bool | None = None  # SCHED_FIFO granted (real time only; it needs CAP_SYS_NICE)
        self.step_timing: dict = {}
        self.misses: list[tuple[int, int]] = []  # (physics step, microseconds late), the first 200
        self.command_timeouts = {"rudder": 0, "brakes": 0}  # entries into each path's safe default
        self.timed_out = (False, False)  # (rudder path, brake path) on their safe default now
        self.phase = Phase.INIT
        self._needed = ["RUDDER_CMD", "BRAKE_TORQUE_CMD"] + (["BRAKE_STATUS"] if brakes == "ecu" else [])
        # the two command paths, timed out apart: the rudder comes from the controller, the
        # brake torques from the brake ECU (BRAKE_STATUS) or, with internal brakes, the controller
        self._brake_msgs = ("BRAKE_TORQUE_CMD", "BRAKE_STATUS") if brakes == "ecu" else ("BRAKE_TORQUE_CMD",)
        self._held = {"rudder_rad": 0.0, "cmd_l": 0.0, "cmd_r": 0.0, "app_l": 0.0, "app_r": 0.0}
        self._ctrl_status: dict | None = None

    # ------------------------------------------------------------------ frames
    def _publish(self, out: PlantOutputs, k: int) -> None:
        self.node.sim_time_s = out.t_s
        self.node.send_due()
        for msg, values in sensor_frames(out.sensors).items():
            self.node.send(msg, values, counter=k & 0xF)  # saturated at the DBC's range there, as a sensor would
        if k % round(self.node.codec.cycle_time_s("PLANT_STATUS") / self.period) == 0:
            self._status(out)

    def _status(self, out: PlantOutputs, announce: bool = False) -> None:
        half = 0.5 * self.scenario.plant.runway.width_m
        on = abs(out.left_main_y_m) <= half and abs(out.right_main_y_m) <= half
        self.node.send(
            "PLANT_STATUS",
            {"SimTime": min(out.t_s, 16777.0), "Phase": int(self.phase), "OnRunway": int(on),
             "CommandTimeout": self.timeout_flags, "OverrunCount": min(self.overruns, 65535)},  # fmt: skip
            announce=announce,
        )

    @property
    def timeout_flags(self) -> int:
        """PLANT_STATUS.CommandTimeout: bit 0 the rudder path, bit 1 the brake path."""
        return int(self.timed_out[0]) | int(self.timed_out[1]) << 1

    def _take(self, t: float) -> tuple[bool, bool]:
        """Hold each path's latest values where its frames are VALID at ``t``; (rudder ok,
        brakes ok)."""
        latest, valid, held = self.node.latest, self.node.valid, self._held
        ok_r = "RUDDER_CMD" in latest and valid("RUDDER_CMD", t)
        ok_b = all(m in latest and valid(m, t) for m in self._brake_msgs)
        if ok_r:
            held["rudder_rad"] = math.radians(latest["RUDDER_CMD"].values["RudderAngleCmd"])
        if ok_b:
            v = latest["BRAKE_TORQUE_CMD"].values
            held["cmd_l"], held["cmd_r"] = float(v["LeftBrakeTorqueCmd"]), float(v["RightBrakeTorqueCmd"])
            if self.brakes == "ecu":
                a = latest["BRAKE_STATUS"].values
                held["app_l"], held["app_r"] = float(a["LeftBrakeTorqueApplied"]), float(a["RightBrakeTorqueApplied"])
        if "CTRL_STATUS" in latest:
            self._ctrl_status = latest["CTRL_STATUS"].values
        return ok_r, ok_b

    def _inputs(self, rudder_timed_out: bool, brakes_timed_out: bool) -> tuple[Command, PlantInputs, float]:
        """What the plant applies: each path's held values, or its safe default where it timed
        out (rudder neutral; both brakes at the mean of the last torques, so no yaw moment and
        no loss of deceleration). The command as the plant knows it, and the solve time."""
        h = self._held
        rudder = 0.0 if rudder_timed_out else h["rudder_rad"]
        cmd_l, cmd_r, app_l, app_r = h["cmd_l"], h["cmd_r"], h["app_l"], h["app_r"]
        if brakes_timed_out:
            cmd_l = cmd_r = 0.5 * (cmd_l + cmd_r)
            app_l = app_r = 0.5 * (app_l + app_r)
        st = self._ctrl_status or {}
        cmd = Command(rudder_cmd_rad=h["rudder_rad"], brake_left_Nm=h["cmd_l"], brake_right_Nm=h["cmd_r"],
                      yaw_moment_cmd_Nm=float(st.get("YawMomentCmd", 0.0)), mode=Mode(int(st.get("Mode", Mode.ACTIVE))),
                      faults=Fault(int(st.get("FaultFlags", 0))))  # fmt: skip
        external = self.brakes == "ecu"
        inputs = PlantInputs(rudder_cmd_rad=rudder, brake_cmd_left_Nm=cmd_l, brake_cmd_right_Nm=cmd_r,
                             brake_applied_left_Nm=app_l if external else None, brake_applied_right_Nm=app_r if external else None)  # fmt: skip
        return cmd, inputs, st.get("SolveTimeUs", 0.0) * 1e-6

    def _set_timeouts(self, rudder: bool, brakes: bool) -> None:
        for path, now, before in (("rudder", rudder, self.timed_out[0]), ("brakes", brakes, self.timed_out[1])):
            if now and not before:
                self.command_timeouts[path] += 1
                log("plant", f"{path} commands timed out at t = {self.node.sim_time_s:.2f} s: applying its safe default")
        self.timed_out = (rudder, brakes)

    def _end(self, reason: str, out: PlantOutputs) -> None:
        self.phase = END_PHASE[reason]
        for _ in range(3):  # UDP has no retransmission; the end must not be missed
            self._status(out)
            time.sleep(0.02)

    # ------------------------------------------------------------------ recording
    def _open_recording(self, realtime: bool) -> None:
        if self.recording is None:
            return
        from hil.recording import log as entities
        from hil.recording.rows import RowLog
        from hil.recording.runs import scene
        from hil.recording.stream import Recording

        if realtime and (n := os.cpu_count() or 1) >= 2:
            # the threads made from here on (the recording's, rerun's writers and gRPC client)
            # inherit this: none of them on the CPU the loop then takes for itself
            try:
                os.sched_setaffinity(0, set(range(n - 1)))
            except OSError:
                pass
        rec = Recording(*self.recording)
        scene(rec, self.scenario)
        width, period = self.scenario.plant.runway.width_m, self.period
        columns = COLUMNS + ("command_timeout",)

        def write(rec, table, walls):
            series = {name: table[:, i] for i, name in enumerate(columns)}
            entities.plant(rec, series, runway_width_m=width, period_s=period, wall_s=walls if realtime else None)

        self._log = RowLog(rec, write)
        if realtime:
            sys.setswitchinterval(SWITCH_INTERVAL_S)

    def _row(self, values: tuple, wall_s: float | None = None) -> None:
        self.rows.append(values)
        if values[0] >= self._next_progress:  # for hil run's progress bar: a line a simulated second
            say(f"PROGRESS {values[0]:.2f}")
            self._next_progress += 1.0
        if self._log is not None:
            self._log.add(values, wall_s)

    def _close_recording(self, reason: str) -> None:
        if self._log is None:
            return
        from hil.recording import log as entities

        rec = self._log.rec
        if self.rows:
            table = np.array(self.rows, dtype=float)
            x, y = table[:, COLUMNS.index("x_m")], table[:, COLUMNS.index("y_m")]
            entities.path(rec, x, y)
            entities.phase(rec, float(table[-1, 0]), END_PHASE[reason].name, int(END_PHASE[reason]))
        self._log.close()
        self._log = None

    # ------------------------------------------------------------------ start barrier
    def _start_barrier(self, out: PlantOutputs, lockstep: bool) -> bool:
        """True once every peer is there (and, in lockstep, has heard "go"); False on a stop
        or the start-up limit, with ``abort_cause`` saying who is missing."""
        wanted = {m: ANNOUNCERS[m] for m in ("CTRL_STATUS", "BRAKE_STATUS") if m != "BRAKE_STATUS" or self.brakes == "ecu"}
        if self.restbus_sign is not None and not lockstep:
            wanted[self.restbus_sign] = f"restbus ({self.restbus_sign})"
        heard: set[str] = set()
        start = time.monotonic()
        deadline = start + self.startup_timeout_s
        next_announce = start
        quiet_since: float | None = None  # set once all are there (lockstep): the "go" phase
        while True:
            now = time.monotonic()
            if self.node.stopping:
                self.abort_cause = "stopped during start-up"
                return False
            if now > deadline:
                missing = [who for m, who in wanted.items() if m not in heard]
                self.abort_cause = (f"start-up: nothing heard from the {' nor the '.join(missing)} within {self.startup_timeout_s:.0f} s"
                                    if missing else f"start-up: peers still announcing {self.startup_timeout_s:.0f} s after go")  # fmt: skip
                log("plant", self.abort_cause + "; the run does not start")
                return False
            if heard == set(wanted) and quiet_since is None:
                log("plant", f"start barrier: {', '.join(wanted.values())} there after {now - start:.1f} s")
                if not lockstep:
                    break
                quiet_since = now
                self.phase = Phase.ROLLING
            if quiet_since is not None and now - quiet_since >= QUIET_S:
                self.node.reset_supervision()
                break
            if now >= next_announce:
                self._status(out, announce=True)
                next_announce = now + ANNOUNCE_PERIOD_S
            dec = self.node.poll(0.01)  # wall-clock supervision: reset before a lockstep run
            if dec is not None and dec.name in wanted:
                heard.add(dec.name)
                if quiet_since is not None:
                    quiet_since = time.monotonic()
        self.startup_s = time.monotonic() - start
        return True

    # ------------------------------------------------------------------ lockstep
    def run_lockstep(self) -> str:
        self._open_recording(realtime=False)
        plant_first_step(self.scenario, realtime=False, brakes=self.brakes)  # before the barrier: ready means ready
        plant = AircraftPlant(self.scenario.plant, steps_per_call=self.steps)
        out = plant.outputs(0.0)
        if not self._start_barrier(out, lockstep=True):
            self._finish("aborted", out, 0.0)
            return "aborted"
        self.phase = Phase.ROLLING
        if self.restbus_sign is not None:  # hil.nodes.restbus_node says why the plant sends it in lockstep
            self.rest = RestbusSender(self.scenario, self.node.bus, self.node.codec, shared=True)
            self.rest.node.run_id = self.node.run_id
            self.node.echoes_of(self.rest.node)
        cmd, inputs, solve_s = Command(0.0, 0.0, 0.0, 0.0, mode=Mode.INIT), PlantInputs(), 0.0
        k = 0
        wall0 = time.perf_counter()
        while True:
            if self.rest is not None:
                self.rest.lockstep_period(k)  # before the sensor frames: in every queue ahead of their answers
            self._publish(out, k)
            if not self._await_commands(k, k * self.period):
                reason = "aborted"
                break
            # the frames came; a path whose supervision does not hold them VALID goes safe
            ok_r, ok_b = self._take(k * self.period)
            self._set_timeouts(not ok_r, not ok_b)
            cmd, inputs, solve_s = self._inputs(*self.timed_out)
            self._row(row(out, cmd, inputs, solve_s) + (float(self.timeout_flags),))
            reason = self._reason(out)
            if reason:
                break
            out = plant.step(k * self.period, inputs)
            k += 1
        self._finish(reason, out, time.perf_counter() - wall0)
        return reason

    def _await_commands(self, k: int, t_s: float) -> bool:
        counter = k & 0xF
        needed, faults = self._needed, self.node.faults
        if faults is not None:
            # injected faults: wait for exactly the answers that will be sent, and for their
            # arrival even where E2E rejects them, so a lockstep run repeats (hil.inject.injector)
            needed = faults.awaited(self._needed, counter, t_s)
            before = {m: self._arrived(m) for m in needed}
        got: set[str] = set()

        def take(dec) -> None:
            if dec is not None and dec.name in needed and dec.counter == counter:
                got.add(dec.name)
            if faults is not None:
                got.update(m for m in needed if self._arrived(m) > before[m])

        deadline = time.monotonic() + self.lockstep_timeout_s
        while len(got) < len(needed):
            if self.node.stopping:
                self.abort_cause = "stopped"
                return False
            if time.monotonic() > deadline:
                # what waited in the socket first: a plant the host did not run for longer than
                # the time-out (a loaded machine, a starved VM) finds its deadline passed before
                # it has read the answers that came meanwhile
                for dec in self.node.poll_all(t_s) or [None]:
                    take(dec)
                if len(got) < len(needed):
                    # a dead peer: end the run as ABORTED, so the other nodes stop too
                    self.abort_cause = f"lockstep period {k}: {self._silent_senders(set(needed) - got)} within {self.lockstep_timeout_s:g} s"
                    log("plant", self.abort_cause + ": aborting")
                    return False
                break
            take(self.node.poll(0.2, t_s))
        return True

    def _silent_senders(self, missing: set[str]) -> str:
        """'nothing from CTRL (RUDDER_CMD, BRAKE_TORQUE_CMD), nor from BECU (BRAKE_STATUS)': by
        the node that went silent, as the DBC names its senders."""
        by: dict[str, list[str]] = {}
        for m in sorted(missing):
            by.setdefault("/".join(sorted(self.node.codec.senders(m))) or "?", []).append(m)
        return "nothing from " + ", nor from ".join(f"{who} ({', '.join(ms)})" for who, ms in by.items())

    def _arrived(self, message: str) -> int:
        """Frames of ``message`` received so far, taken or rejected."""
        return self.node.received.get(message, 0) + sum(self.node.rejected.get(message, {}).values())

    # ------------------------------------------------------------------ real time
    def run_realtime(self) -> str:
        self._open_recording(realtime=True)
        plant_first_step(self.scenario, realtime=True, brakes=self.brakes)
        plant = AircraftPlant(self.scenario.plant, steps_per_call=1)
        dt = self.scenario.plant.physics_dt_s
        out = plant.outputs(0.0)
        inputs = PlantInputs()
        cmd, solve_s = Command(0.0, 0.0, 0.0, 0.0, mode=Mode.INIT), 0.0
        if not self._start_barrier(out, lockstep=False):
            self._finish("aborted", out, 0.0)
            return "aborted"
        self.realtime_priority = try_realtime_priority("plant", 50, cpu=0)
        gc.collect()
        gc.freeze()  # keep the collector's pauses out of the deadlines
        gc.disable()
        self.phase = Phase.ROLLING
        clock = time.monotonic
        start = clock() + 0.05
        _sleep_until(start)
        last_r = last_b = start  # a peer that never answers times out like one that stops
        wake_us: list[float] = []  # how late each step began, and how long its work took
        work_us: list[float] = []
        i = 0
        reason = ""
        try:
            while not self.node.stopping:
                now = clock()
                wake_us.append((now - start - i * dt) * 1e6)
                last_r, last_b, changed = self._poll_commands(now, last_r, last_b)
                if changed:
                    cmd, inputs, solve_s = self._inputs(*self.timed_out)
                if i % self.steps == 0:
                    self._publish(out, i // self.steps)
                    self._row(row(out, cmd, inputs, solve_s) + (float(self.timeout_flags),), time.time())
                    reason = self._reason(out)
                    if reason:
                        break
                out = plant.step(i * dt, inputs)
                i += 1
                deadline = start + i * dt
                done = clock()
                work_us.append((done - now) * 1e6)
                if not self._missed(i, done - deadline):
                    _sleep_until(deadline)
        finally:
            gc.enable()
        if not reason:
            reason, self.abort_cause = "aborted", "stopped"
        self.step_timing = {"wake_late_us": _percentiles(wake_us), "work_us": _percentiles(work_us)}
        self._finish(reason, out, clock() - start)
        return reason

    def _poll_commands(self, now: float, last_r: float, last_b: float) -> tuple[float, float, bool]:
        """This step's frames: when the rudder and the brake path last got a good command, and
        whether the plant's inputs are to be made again (a new command, a path timed out or back)."""
        fresh_r = fresh_b = changed = False
        for dec in self.node.poll_all(now):
            fresh_r = fresh_r or dec.name == "RUDDER_CMD"
            fresh_b = fresh_b or dec.name in self._brake_msgs
        if fresh_r or fresh_b:
            ok_r, ok_b = self._take(now)
            last_r = now if fresh_r and ok_r else last_r
            last_b = now if fresh_b and ok_b else last_b
            changed = True
        timeouts = (now - last_r > self.command_timeout_s, now - last_b > self.command_timeout_s)
        if timeouts != self.timed_out:
            self._set_timeouts(*timeouts)
            changed = True
        return last_r, last_b, changed

    def _missed(self, step: int, late_s: float) -> bool:
        """A step whose work ended past its deadline: counted, the first 200 kept (step, us late)."""
        if late_s <= 0.0:
            return False
        self.overruns += 1
        if len(self.misses) < 200:
            self.misses.append((step, round(late_s * 1e6)))
        return True

    # ------------------------------------------------------------------ end of run
    def _reason(self, out: PlantOutputs) -> str | None:
        reason = end_reason(out, self.scenario)
        if reason is None and self.duration_s is not None and out.t_s >= self.duration_s - 1e-9:
            reason = "max_time"
        return reason

    def _finish(self, reason: str, out: PlantOutputs, wall_s: float) -> None:
        self._end(reason, out)
        say(f"END {reason}")  # hil run: the run is over, the files follow
        try:
            self._write_files(reason, wall_s)
        finally:
            self._close_recording(reason)  # also when a write failed: its thread must not outlive the node
        log("plant", f"{reason} after {out.t_s:.2f} s simulated, {wall_s:.2f} s wall, {self.overruns} overruns")

    def _write_files(self, reason: str, wall_s: float) -> None:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        if self.rows:
            self._write_run(reason, wall_s)
        self.node.write_stats(
            self.out_dir / "nodes",
            {"deadline_misses": self.overruns, "first_misses_step_us": self.misses, "step_timing": self.step_timing,
             "saturated_values": sum(self.node.saturated.values()), "command_timeouts": self.command_timeouts,
             "end_reason": reason, "abort_cause": self.abort_cause, "startup_s": self.startup_s,
             "periods": len(self.rows), "realtime_priority": self.realtime_priority},
        )  # fmt: skip
        if self.rest is not None:
            self.rest.write_stats(self.out_dir / "nodes", ended=reason != "aborted", abort_cause=self.abort_cause)

    def _write_run(self, reason: str, wall_s: float) -> None:
        table = np.array(self.rows, dtype=float)
        cols = COLUMNS + ("command_timeout",)
        series = {name: table[:, i] for i, name in enumerate(cols)}
        metrics = compute_metrics(
            series, scenario=self.scenario.name, controller="(bus)", runway_width_m=self.scenario.plant.runway.width_m, wall_time_s=wall_s
        )
        metrics.update(trade_metrics(metrics, series, target_decel_mps2=self.scenario.target_decel_mps2,
                                     mass_kg=self.scenario.plant.aircraft.mass_kg))  # fmt: skip
        metrics["end_reason"] = reason
        write_json(metrics, self.out_dir / "metrics.json", self.node.run_id)
        write_timeseries(series, self.out_dir / "timeseries.csv")


def _percentiles(values: list[float]) -> dict:
    if not values:
        return {}
    return {"p50": percentile(values, 50), "p99": percentile(values, 99), "p99.9": percentile(values, 99.9), "max": float(max(values))}


def _sleep_until(deadline: float) -> None:
    """Sleep, no spinning: time.sleep wakes 50-100 us late, which only shifts when a step starts
    inside its 1 ms slot; a spin would take a core from the controller on a 2-core machine."""
    remaining = deadline - time.monotonic()
    if remaining > 0.0:
        time.sleep(remaining)
