"""The emulated brake ECU as a bus node: ``hil brake-ecu``.

Lockstep: each BRAKE_TORQUE_CMD advances the ECU one control period and is answered by a
BRAKE_STATUS with the same counter (the plant holds that torque for the period). Real time: its
own loop at the DBC rate of BRAKE_STATUS with the latest command whose supervision is VALID.
The anti-skid reads wheel slip from WHEEL_SPEEDS. It ends when PLANT_STATUS announces the end;
with ``serve`` (``hil brake-ecu --serve``) it goes on to the next run, the stand-in for a bench
ECU that ``hil run --brakes external`` meets on the bus.

Start-up: in real time its cyclic BRAKE_STATUS is its announcement, as a real ECU's would be; in
lockstep it announces itself with BRAKE_STATUS every 100 ms until the plant says "go"
(PLANT_STATUS Phase ROLLING) or the first command comes. Until the plant's first frame only the
start-up limit applies.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

from hil.bus.codec import RigCodec
from hil.bus.signals import Phase, brake_status_frame
from hil.config.scenario import Scenario
from hil.diag.ecu import EcuDiagnostics
from hil.inject.injector import injector_for
from hil.nodes.node import ANNOUNCE_PERIOD_S, PEER_LOST_EXIT, STARTUP_TIMEOUT_S, Node, log, peer_timeout_s
from hil.nodes.warmup import ecu_first_step
from plant.ecu_model import BrakeEcu, BrakeStatus, EcuFault

_IDLE = BrakeStatus(0.0, 0.0, False, False, EcuFault.NONE)  # before the first command


class BrakeEcuNode:
    def __init__(self, scenario: Scenario, bus, codec: RigCodec, *, realtime: bool, out_dir: Path,
                 startup_timeout_s: float = STARTUP_TIMEOUT_S, recording: tuple[Path | None, str, str | None] | None = None,
                 linger_s: float = 0.0):  # fmt: skip
        self.aircraft = scenario.plant.aircraft
        self.brake_capacity = scenario.faults.brake_capacity  # the scenario's brake failures, on the ECU's simulated time
        self.ecu = BrakeEcu(self.aircraft)
        # the rest of the aircraft's bus it needs, under a signal map with a [restbus] (hil.config.restbus)
        # (the cyclic ones: an on-change message has no age to judge it by)
        self.restbus = [r for r in codec.restbus if r.cyclic]
        self.node = Node("BECU", bus, codec, sends=("BRAKE_STATUS",),
                         receives=("BRAKE_TORQUE_CMD", "WHEEL_SPEEDS", "PLANT_STATUS", *(r.name for r in self.restbus)))  # fmt: skip
        self.degraded_periods = 0
        self.lacking: dict[str, int] = {}  # restbus message -> periods the ECU lacked it
        self.node.faults = injector_for(scenario.faults, "BECU", codec)  # the scenario's [faults] in its sending
        self.realtime = realtime
        self.out_dir = Path(out_dir)
        # the plant holds each BRAKE_STATUS for a control period (lockstep), which the bus
        # checks equals BRAKE_STATUS's cycle; real time runs at that cycle
        self.period = scenario.control_period_s
        self.steps = 0
        self.runs_served = 0  # serve: runs that ended
        self.antiskid_periods = 0
        self.timeouts = 0
        self.startup_timeout_s = startup_timeout_s
        self.linger_s = linger_s  # after the run's end: answer the diagnostic tester this long (or until SIGTERM)
        self._commanded = False  # a command came since the last run's end (serve)
        self.lockstep_timeout_s = peer_timeout_s(codec, "WHEEL_SPEEDS", realtime=False)
        self.abort_cause = ""
        self._log = None
        self._t0: float | None = None  # real time: the plant's first frame is sim time 0
        if recording is not None:
            from hil.recording import log as entities
            from hil.recording.rows import RowLog
            from hil.recording.stream import Recording

            self._log = RowLog(Recording(*recording), entities.ecu_batches(realtime))
        # its DTCs, its UDS server and the ISO-TP link on this bus (docs/ecu.md, "Diagnostics")
        self.diag = EcuDiagnostics(self.node, self.aircraft.nose_gear.rolling_radius_m,
                                   lambda: (self.steps, self.antiskid_periods, self.timeouts, self.runs_served))
        ecu_first_step(scenario)  # before it says it is there

    def _wheels(self, t_s: float) -> tuple[float, float, float] | None:
        if "WHEEL_SPEEDS" not in self.node.latest or not self.node.valid("WHEEL_SPEEDS", t_s):
            return None
        v = self.node.latest["WHEEL_SPEEDS"].values
        return v["NoseWheelSpeed"], v["LeftMainWheelSpeed"], v["RightMainWheelSpeed"]

    def _step(self, t_s: float, cmd, counter: int | None) -> None:
        sim_t = t_s if not self.realtime else (t_s - self._t0 if self._t0 is not None else 0.0)
        self.node.sim_time_s = sim_t  # for the faults' schedule
        wheels = self._wheels(t_s)
        self._commanded = self._commanded or cmd is not None
        st = self.ecu.step(t_s, self.period, cmd, wheels, self.brake_capacity(sim_t), degraded=self.diag.degraded)
        # the aircraft data is judged once the run rolls (in real time the ECU steps from its own
        # start, while the other nodes still start up and the restbus may come late): an enable
        # condition, as a real ECU's monitors have
        rolling = not self.realtime or self._t0 is not None
        lacking = self._lacking(t_s) if self.restbus and rolling else None
        self.degraded_periods += int(st.fault == EcuFault.DEGRADED)
        if self._log is not None:
            left, right = cmd if cmd is not None else (math.nan, math.nan)
            self._log.add((sim_t, left, right, st.left_applied_Nm, st.right_applied_Nm, float(st.antiskid_left),
                           float(st.antiskid_right), float(st.fault)), time.time())  # fmt: skip
        self.steps += 1
        self.antiskid_periods += int(st.antiskid_left or st.antiskid_right)
        self.timeouts += int(st.command_lost)
        self.node.send("BRAKE_STATUS", brake_status_frame(st), counter=counter)
        self.diag.monitor(sim_t, st, cmd, wheels, lacking)  # after the frame: diagnostics never delay BRAKE_STATUS

    def _lacking(self, t_s: float) -> list[str]:
        """The restbus messages not valid now, or off what the ECU expects of them."""
        out = []
        for r in self.restbus:
            dec = self.node.latest.get(r.name)
            if dec is None or not self.node.valid(r.name, t_s) or any(dec.values.get(s) != v for s, v in r.expect):
                out.append(r.name)
                self.lacking[r.name] = self.lacking.get(r.name, 0) + 1
        return out

    def _fresh(self) -> None:
        """The state of a new run (``serve``): a fresh ECU and fresh supervision, as at power-on."""
        self.ecu = BrakeEcu(self.aircraft)
        self.steps = 0
        self._t0 = None
        self.node.reset_supervision()

    def _command(self, dec, now: float, next_tick: float) -> float:
        """Step the ECU on this period's command: in lockstep on each BRAKE_TORQUE_CMD frame, in
        real time on its own period's tick (the latest command, if still valid); the next tick."""
        node = self.node
        if not self.realtime:
            if dec is not None and dec.name == "BRAKE_TORQUE_CMD":
                t = self.steps * self.period
                v = dec.values
                cmd = (v["LeftBrakeTorqueCmd"], v["RightBrakeTorqueCmd"]) if node.valid("BRAKE_TORQUE_CMD", t) else None
                self._step(t, cmd, dec.counter)
            return next_tick
        if now < next_tick:
            return next_tick
        cmd = None
        if "BRAKE_TORQUE_CMD" in node.latest and node.valid("BRAKE_TORQUE_CMD", now):
            v = node.latest["BRAKE_TORQUE_CMD"].values
            cmd = (v["LeftBrakeTorqueCmd"], v["RightBrakeTorqueCmd"])
        self._step(now, cmd, None)
        return next_tick + self.period

    def _next_run(self, ended: bool) -> None:
        """Serving: this run is over (ended, or gone quiet); a fresh state for the next."""
        if self._commanded:  # the plant repeats its end, and a real-time ECU steps between: a run is served once
            self._commanded = False
            self.diag.new_cycle()  # the DTC memory outlives the run, as a real ECU's
            self.runs_served += 1
            log("brake-ecu", f"run {self.runs_served} {'ended' if ended else 'gone quiet'} after {self.steps} periods; "
                             "waiting for the next")  # fmt: skip
        self._fresh()

    def _linger(self) -> None:
        """The run is over: no more BRAKE_STATUS, but the tester is still answered (hil run --diag)."""
        deadline = time.monotonic() + self.linger_s
        while not self.node.stopping and time.monotonic() < deadline:
            self.node.poll(0.002)
            self.diag.service(time.monotonic())

    def _finish(self, ended: bool) -> None:
        if self._log is not None:
            self._log.close()
        self.node.write_stats(self.out_dir, {"periods": self.steps, "antiskid_periods": self.antiskid_periods,
                                             "command_timeout_periods": self.timeouts, "ended_by_plant": ended,
                                             "degraded_periods": self.degraded_periods, "aircraft_data_lacking": self.lacking,
                                             "abort_cause": self.abort_cause, "runs_served": self.runs_served,
                                             **self.diag.report()})  # fmt: skip
        log("brake-ecu", f"{self.steps} periods, anti-skid active in {self.antiskid_periods}")
        if self.degraded_periods:
            log("brake-ecu", f"degraded (symmetric braking, C1016) in {self.degraded_periods} periods: lacking "
                             + ", ".join(f"{m} {n} periods" for m, n in self.lacking.items()))  # fmt: skip

    def run(self, serve: bool = False) -> int:
        """One run; with ``serve``, one run after another until SIGTERM or Ctrl-C, as a bench
        ECU stays on between the rig's runs: each run from a fresh state, no start-up limit."""
        node = self.node
        ended = False
        start = time.monotonic()
        next_tick = start + self.period
        next_announce = start
        last_frame = start
        plant_seen = False  # run-time time-outs start with the plant's first frame
        going = self.realtime  # lockstep: announce until the plant says go
        while not node.stopping and not ended:
            quick = self.realtime or self.diag.link.busy  # a diagnostic transfer under way: come back soon
            dec = node.poll(0.002 if quick else 0.05, None if self.realtime else self.steps * self.period)
            now = time.monotonic()
            if dec is not None:
                last_frame = now
                if self._t0 is None and dec.name == "WHEEL_SPEEDS":
                    self._t0 = now
                plant_seen = plant_seen or dec.name in ("PLANT_STATUS", "WHEEL_SPEEDS")
                going = going or dec.name == "BRAKE_TORQUE_CMD" or (dec.name == "PLANT_STATUS" and dec.values["Phase"] >= Phase.ROLLING)
            if not plant_seen and now - start > self.startup_timeout_s and not serve:
                self.abort_cause = f"start-up: no frame from the plant within {self.startup_timeout_s:.0f} s"
                log("brake-ecu", self.abort_cause)
                break
            if not going and now >= next_announce:
                node.send("BRAKE_STATUS", brake_status_frame(_IDLE), announce=True)
                next_announce = now + ANNOUNCE_PERIOD_S
            gone = plant_seen and dec is None and not self.realtime and now - last_frame > self.lockstep_timeout_s
            end = dec is not None and dec.name == "PLANT_STATUS" and dec.values["Phase"] >= Phase.STOPPED
            if serve and (gone or end):
                self._next_run(end)
                plant_seen, going = False, self.realtime
                continue
            if gone:
                self.abort_cause = f"lockstep: no frames for {self.lockstep_timeout_s:g} s; the rig is gone"
                log("brake-ecu", self.abort_cause)
                break
            if end:
                ended = True
            else:
                next_tick = self._command(dec, now, next_tick)
                self.diag.service(now)  # after this period's BRAKE_STATUS, if one was due: diagnostics never delay it
        if ended and self.linger_s > 0:
            self._linger()
        self._finish(ended)
        return PEER_LOST_EXIT if self.abort_cause else 0
