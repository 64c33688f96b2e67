"""The restbus (``hil restbus``): the rest of the aircraft's bus around the brake ECU, as the
signal map's ``[restbus]`` lists it (``hil.config.restbus``): weight on wheels, air data, the
autobrake selection... each message at its cycle time, with its counter and CRC through the
codec, and the scenario's faults through the same injector as every node's sending.

Real time: the restbus node is the aircraft's, up before the ECU is: it sends from its start,
each message on its own grid of its cycle time (deadlines, not sleeps, so a late turn does not
shift the grid), and the faults' simulated time runs from the plant's first WHEEL_SPEEDS.

On-change messages (``GenMsgSendType`` OnChange) go once at the start, the sender's state at
power-up, and again in the first period (or real-time turn) at or after each time a
``[[faults.restbus]]`` value or bias of theirs takes effect: the only changes the rig makes.

Lockstep: the plant sends the restbus itself (``RestbusSender`` on the plant's bus), period k's
messages (those whose cycle divides k x period) just before WHEEL_SPEEDS k. A node of its own
would answer WHEEL_SPEEDS k in a race with the controller's BRAKE_TORQUE_CMD k, on which the ECU
steps: on a loaded machine the ECU stepped before the restbus's frames came, judged them late,
and went degraded in some runs and not in others (CI, 2026-12-24). Sent before the plant's
sensor frames, they are in every receiver's queue before anything that answers those frames.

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
from hil.nodes.node import Node, log

REST = "REST"  # the node's name on the channel and in nodes/rest.json


class RestbusSender:
    """The restbus's sending, whoever runs it: a REST node with the map's messages, their
    values and the scenario's faults, and its figures for nodes/rest.json. ``shared``: it
    sends on another node's bus object (the plant's, in lockstep), which keeps its socket."""

    def __init__(self, scenario: Scenario, bus, codec: RigCodec, *, hears: tuple[str, ...] = (), shared: bool = False):
        self.messages = [r for r in codec.restbus if r.sent]
        self.names = tuple(r.name for r in self.messages)
        self.node = Node(REST, bus, codec, sends=self.names, receives=hears, sends_for=tuple({r.sender for r in self.messages}),
                         hears=hears, own_socket=not shared)  # fmt: skip
        self.node.faults = injector_for(scenario.faults, REST, codec, messages=self.names)
        self.codec = codec
        self.period = scenario.control_period_s
        self.values = {r.name: dict(r.values) for r in self.messages}
        self.cyclic = [r for r in self.messages if r.cyclic]
        # lockstep: every how many plant periods each cyclic message goes (its cycle over the period)
        self.every = {r.name: max(1, round(r.cycle_s / self.period)) for r in self.cyclic}
        # on change: the simulated times it is sent at, the start and each change the faults make
        signals = scenario.faults.signals if scenario.faults is not None else ()
        self.changes = {r.name: sorted({0.0, *(f.from_s for f in signals if f.message == r.name and (f.value is not None or f.bias))})
                        for r in self.messages if not r.cyclic}  # fmt: skip
        self.periods = 0  # lockstep: the plant's periods sent

    def send(self, name: str) -> None:
        self.node.send(name, self.values[name])

    def send_changed(self, sim_s: float) -> None:
        """The on-change messages with a change due by ``sim_s``, each once however many came."""
        for name, times in self.changes.items():
            due = sum(t <= sim_s + 1e-9 for t in times)  # sorted: the first ``due`` have come
            if due:
                del times[:due]
                self.send(name)

    def lockstep_period(self, k: int) -> None:
        """Period k's messages, at simulated time k x period."""
        self.node.sim_time_s = k * self.period
        for name, every in self.every.items():
            if k % every == 0:
                self.send(name)
        self.send_changed(k * self.period)
        self.node.send_due()
        self.periods = k + 1

    def write_stats(self, out_dir: Path, ended: bool, abort_cause: str = "") -> None:
        self.node.write_stats(out_dir, {"periods": self.periods, "ended_by_plant": ended, "abort_cause": abort_cause,
                                        "restbus": {r.name: {"cycle_ms": r.cycle_s * 1e3} if r.cyclic else {"send_type": r.send_type}
                                                    for r in self.messages},
                                        "not_sent": {r.name: r.send_type for r in self.codec.restbus if not r.sent}})  # fmt: skip
        log("restbus", f"{sum(self.node.sent.values())} frames sent{' until the run ended' if ended else ''}")


class RestbusNode:
    """The real-time restbus node (``hil restbus``); in lockstep the plant sends the restbus."""

    def __init__(self, scenario: Scenario, bus, codec: RigCodec, *, out_dir: Path):
        # the plant's period and phase: the faults' clock and the run's end
        self.sender = RestbusSender(scenario, bus, codec, hears=("WHEEL_SPEEDS", "PLANT_STATUS"))
        self.node = self.sender.node
        self.out_dir = Path(out_dir)
        self.t0: float | None = None  # the plant's first WHEEL_SPEEDS is simulated time 0

    def run(self) -> int:
        node, messages = self.node, self.sender.cyclic
        log("restbus", f"sending {', '.join(f'{r.name} every {r.cycle_s * 1e3:g} ms' for r in messages)}"
                       + "".join(f", {n} on change" for n in self.sender.changes))  # fmt: skip
        ended = False
        start = time.monotonic()
        due = {r.name: start for r in messages}
        while not node.stopping and not ended:
            now = time.monotonic()
            node.sim_time_s = 0.0 if self.t0 is None else now - self.t0
            self.sender.send_changed(node.sim_time_s)
            for r in messages:
                if now >= due[r.name]:
                    node.sim_time_s = 0.0 if self.t0 is None else now - self.t0
                    self.sender.send(r.name)
                    due[r.name] += r.cycle_s
                    if due[r.name] < now:  # a turn missed by more than a cycle: back onto the grid, not a burst
                        due[r.name] += (now - due[r.name]) // r.cycle_s * r.cycle_s + r.cycle_s
            node.send_due()
            # the aircraft's bus goes on whatever the plant does: no time-out, until the run's end,
            # hil run's SIGTERM or Ctrl-C
            dec = node.poll(min(max(0.0, min(due.values(), default=now + 0.05) - time.monotonic()), 0.05))
            if dec is None:
                continue
            if dec.name == "PLANT_STATUS" and dec.values["Phase"] >= 2:  # STOPPED or later: the run is over
                ended = True
            elif dec.name == "WHEEL_SPEEDS" and self.t0 is None:
                self.t0 = time.monotonic()
        self.sender.write_stats(self.out_dir, ended)
        return 0
