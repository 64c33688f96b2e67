"""The restbus node (``hil restbus``): the rest of the aircraft's bus around the brake ECU, as the
signal map's ``[restbus]`` lists it (``hil.config.restbus``): weight on wheels, air data, the
autobrake selection... each message at its cycle time, with its counter and CRC through the
codec, and the scenario's faults through the same injector as every node's sending.

Real time: the restbus is the aircraft's, up before the ECU is: it sends from its start, each
message on its own grid of its cycle time (deadlines, not sleeps, so a late turn does not shift
the grid), and the faults' simulated time runs from the plant's first WHEEL_SPEEDS. Lockstep:
there is no wall clock to keep, so it announces on the wall clock until the plant says go, then
sends on the plant's periods, period k's messages on WHEEL_SPEEDS k (simulated time k x period),
those whose cycle divides it. It ends on the plant's end (PLANT_STATUS Phase >= STOPPED).

Why not python-can's cyclic tasks (``send_periodic``, with a ``modifier_callback`` for the
counter and CRC): the task sends whatever the callback leaves, so the injector could not drop
or hold a frame, and nothing it sent would pass through the node's counts; and on SocketCAN a
callback takes the task off the kernel's broadcast manager into a Python thread anyway, which
is what this loop is. ``hil bench``'s restbus figures measure the loop's send timing.
"""

from __future__ import annotations

import time
from pathlib import Path

from hil.bus.codec import RigCodec
from hil.config.scenario import Scenario
from hil.inject.injector import injector_for
from hil.nodes.node import ANNOUNCE_PERIOD_S, PEER_LOST_EXIT, STARTUP_TIMEOUT_S, Node, log, peer_timeout_s

REST = "REST"  # the node's name on the channel and in nodes/rest.json


class RestbusNode:
    def __init__(self, scenario: Scenario, bus, codec: RigCodec, *, realtime: bool, out_dir: Path,
                 startup_timeout_s: float = STARTUP_TIMEOUT_S):  # fmt: skip
        self.messages = [r for r in codec.restbus if r.sent]
        names = tuple(r.name for r in self.messages)
        plant = ("WHEEL_SPEEDS", "PLANT_STATUS")  # the plant's period and phase: the run's clock and its end
        self.node = Node(REST, bus, codec, sends=names, receives=plant, sends_for=tuple({r.sender for r in self.messages}), hears=plant)
        self.node.faults = injector_for(scenario.faults, REST, codec, messages=names)
        self.codec = codec
        self.realtime = realtime
        self.period = scenario.control_period_s
        self.out_dir = Path(out_dir)
        self.startup_timeout_s = startup_timeout_s
        self.values = {r.name: dict(r.values) for r in self.messages}
        # lockstep: every how many plant periods each message goes (its cycle over the period)
        self.every = {r.name: max(1, round(r.cycle_s / self.period)) for r in self.messages}
        self.periods = 0  # lockstep: the plant's periods seen
        self.t0: float | None = None  # real time: the plant's first WHEEL_SPEEDS is simulated time 0
        # lockstep: no plant frame for this long and the rig is gone (real time: the aircraft's bus
        # goes on whatever the plant does, until hil run stops it)
        self.lockstep_timeout_s = peer_timeout_s(codec, "WHEEL_SPEEDS", realtime=False)
        self.abort_cause = ""

    def _send(self, name: str, announce: bool = False) -> None:
        self.node.send(name, self.values[name], announce=announce)

    def run(self) -> int:
        node = self.node
        names = [r.name for r in self.messages]
        log("restbus", f"sending {', '.join(f'{n} every {self.every[n] * self.period * 1e3:g} ms' for n in names)}")
        ended = False
        start = time.monotonic()
        due = {r.name: start for r in self.messages}
        going = self.realtime  # lockstep: announce on the wall clock until the plant says go
        next_announce = last_plant = start
        while not node.stopping and not ended:
            now = time.monotonic()
            if self.realtime:
                for r in self.messages:
                    if now >= due[r.name]:
                        node.sim_time_s = 0.0 if self.t0 is None else now - self.t0
                        self._send(r.name)
                        due[r.name] += r.cycle_s
                        if due[r.name] < now:  # a turn missed by more than a cycle: back onto the grid, not a burst
                            due[r.name] += (now - due[r.name]) // r.cycle_s * r.cycle_s + r.cycle_s
                node.send_due()
                wait = max(0.0, min(due.values()) - time.monotonic())
            else:
                if not going and now >= next_announce:
                    for n in names:
                        self._send(n, announce=True)
                    next_announce = now + ANNOUNCE_PERIOD_S
                wait = 0.05
            dec = node.poll(min(wait, 0.05), None if self.realtime else self.periods * self.period)
            if dec is None:
                if not going and now - start > self.startup_timeout_s:
                    self.abort_cause = f"start-up: no frame from the plant within {self.startup_timeout_s:.0f} s"
                elif going and not self.realtime and now - last_plant > self.lockstep_timeout_s:
                    self.abort_cause = f"lockstep: no frames for {self.lockstep_timeout_s:g} s; the rig is gone"
                if self.abort_cause:
                    log("restbus", self.abort_cause)
                    break
                continue
            last_plant = now
            if dec.name == "PLANT_STATUS" and dec.values["Phase"] >= 2:  # STOPPED or later: the run is over
                ended = True
            elif dec.name == "PLANT_STATUS" and dec.values["Phase"] >= 1:
                going = True
            elif dec.name == "WHEEL_SPEEDS":
                if self.t0 is None:
                    self.t0 = time.monotonic()
                if not self.realtime:
                    going = True
                    self._lockstep_period()
        node.write_stats(self.out_dir, {"periods": self.periods, "ended_by_plant": ended, "abort_cause": self.abort_cause,
                                        "restbus": {n: {"cycle_ms": self.codec.cycle_time_s(n) * 1e3} for n in names},
                                        "not_sent": {r.name: r.send_type for r in self.codec.restbus if not r.sent}})  # fmt: skip
        log("restbus", f"{sum(node.sent.values())} frames sent{' until the run ended' if ended else ''}")
        return PEER_LOST_EXIT if self.abort_cause else 0

    def _lockstep_period(self) -> None:
        k = self.periods
        self.node.sim_time_s = k * self.period
        for name, every in self.every.items():
            if k % every == 0:
                self._send(name)
        self.node.send_due()
        self.periods += 1
