"""Fault injection in a sending node's bus layer: the scenario's ``[faults]``
(``hil.config.fault_plan``, where the schema and its rules of determinism and lockstep are
written) applied between a node's values and its transmit call (``hil.nodes.node.Node.send``).

Value faults change the named physical values before encoding, frame faults change, drop,
duplicate or hold back the encoded frame after it. Nothing below the node is touched, so the
same faults work on SocketCAN, udp_multicast and python-can's virtual bus, and the receivers
judge what reaches them with their ordinary E2E checks. Every injected fault is counted by
kind (``counts``, written as ``faults_injected`` into the node's stats JSON) and by message
(``by_message``), and the first of each kind is logged to stderr.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

import can

from hil.config.fault_plan import LOG_NAMES, SENSOR_MESSAGES, Faults, MessageFaults, SignalFaults


@dataclass
class _Held:
    due_s: float
    seq: int
    message: str
    frame: can.Message


@dataclass
class _Plan:
    """What one message of this node gets, with its random streams."""

    frame: MessageFaults | None
    signals: tuple[SignalFaults, ...]
    streams: dict[str, random.Random] = field(default_factory=dict)
    frozen: int | None = None
    stuck: dict[str, float] = field(default_factory=dict)


class FaultInjector:
    """The ``Node.faults`` hook for one node (see ``hil.nodes.node``): ``values``, ``frames``,
    ``due``, ``counts``. Build it with ``injector_for``."""

    def __init__(self, faults: Faults, node: str, codec, messages: tuple[str, ...] | None = None):
        """``messages``: what ``node`` sends, where its DBC senders do not say (the restbus's)."""
        from hil.bus.e2e import MessageSupervisor, SupervisionConfig
        from hil.bus.signals import SignalRanges

        self.node = node
        self.codec = codec
        self.counts: dict[str, int] = {}
        self.by_message: dict[str, dict[str, int]] = {}
        self._ranges = SignalRanges(codec.db)
        self._held: list[_Held] = []
        self._seq = 0
        self._corrupt_left = faults.corrupt_frames if node == "PLANT" else 0
        self._corrupt_p = faults.corrupt_probability
        self._stop_all = dict(faults.node_stops).get(node)
        self._plans: dict[str, _Plan] = {}
        sent_here = list(messages) if messages is not None else [m for m in codec.message_names() if node in codec.senders(m)]
        for m in sent_here:
            plan = _Plan(faults.message_plan(m), tuple(s for s in faults.signals if s.message == m))
            if plan.frame is None and not plan.signals and not (self._corrupt_left and m in SENSOR_MESSAGES) and self._stop_all is None:
                continue
            for kind in ("loss", "jitter", "duplicate", "corrupt", "noise"):
                # one stream per (node, message, kind): str seeds are hashed with SHA-512, stable across runs
                plan.streams[kind] = random.Random(f"{faults.seed}/{node}/{m}/{kind}")
            self._plans[m] = plan
        # lockstep: the receivers' E2E verdict on each sensor frame put on the bus, predicted
        # with their own supervisor (the plant's sensor frames have no other sender)
        self._mirror = {m: MessageSupervisor(codec.cycle_time_s(m), SupervisionConfig()) for m in SENSOR_MESSAGES
                        if node == "PLANT" and m in sent_here}  # fmt: skip
        self._accepted_at: dict[str, tuple[int, float]] = {}
        self._ecu_mirror = MessageSupervisor(codec.cycle_time_s("BRAKE_TORQUE_CMD"), SupervisionConfig())
        self._answers = 0  # the controller's answers so far, predicted
        self._status_every = status_every(codec)

    @property
    def active(self) -> bool:
        return bool(self._plans)

    # ---------------------------------------------------------------- counting
    def _count(self, kind: str, message: str, t_s: float, n: int = 1) -> None:
        if kind not in self.counts:
            from hil.nodes.node import log

            log(LOG_NAMES.get(self.node, self.node.lower()), f"fault injected: {kind} on {message} at t = {t_s:.3f} s "
                f"(logged once per kind; every one is counted in faults_injected of nodes/{self.node.lower()}.json)")  # fmt: skip
        self.counts[kind] = self.counts.get(kind, 0) + n
        per = self.by_message.setdefault(message, {})
        per[kind] = per.get(kind, 0) + n

    # ---------------------------------------------------------------- value faults
    def values(self, message: str, values: dict, t_s: float) -> dict:
        plan = self._plans.get(message)
        if plan is None or not plan.signals:
            return values
        out = dict(values)
        for s in plan.signals:
            v = out[s.signal]
            if s.stuck_from_s is not None and t_s >= s.stuck_from_s:
                v = plan.stuck.setdefault(s.signal, v)  # the value it had when it stuck
                self._count("stuck", message, t_s)
            noise = plan.streams["noise"].gauss(0.0, s.noise_std) if s.noise_std else 0.0  # drawn every frame
            if s.value is not None and t_s >= s.from_s:
                v = s.value
                self._count("set", message, t_s)
            if t_s >= s.from_s:
                if s.bias:
                    v += s.bias
                    self._count("bias", message, t_s)
                if s.noise_std:
                    v += noise
                    self._count("noise", message, t_s)
            out[s.signal] = v
        # the encoder is strict; a biased value past the DBC's range saturates as a sensor would
        out, clipped = self._ranges.clamp(message, out)
        if clipped:
            self._count("saturated", message, t_s, len(clipped))
        return out

    # ---------------------------------------------------------------- frame faults
    def frames(self, message: str, frame: can.Message, t_s: float) -> list[can.Message]:
        plan = self._plans.get(message)
        if plan is None:
            self._judge(message, frame, t_s)
            return [frame]
        out = [h.frame for h in self._release(t_s, message)]
        f = plan.frame or MessageFaults(message)
        s = plan.streams
        # every configured stream is drawn once per frame, whatever the others decide
        lost = s["loss"].random() < f.loss_probability if f.loss_probability else False
        extra = s["jitter"].uniform(0.0, f.jitter_s) if f.jitter_s else 0.0
        dup = s["duplicate"].random() < f.duplicate_probability if f.duplicate_probability else False
        spread = s["corrupt"].random() < self._corrupt_p if self._corrupt_left and message in SENSOR_MESSAGES else False
        stop = min((x for x in (f.stop_s, self._stop_all) if x is not None), default=None)
        if stop is not None and t_s >= stop:
            self._count("stop", message, t_s)
            return self._judged(message, out, t_s)
        if lost:
            self._count("loss", message, t_s)
            return self._judged(message, out, t_s)
        if f.freeze_counter_from_s is not None and t_s >= f.freeze_counter_from_s:
            counter = self.codec.counter(frame)
            if plan.frozen is None:
                plan.frozen = counter
            if counter is not None and counter != plan.frozen:
                frame = self._with_counter(message, frame, plan.frozen)
                self._count("freeze_counter", message, t_s)
        if (f.corrupt_from_s is not None and t_s >= f.corrupt_from_s) or spread:
            if spread:
                self._corrupt_left -= 1
            frame = self._corrupted(message, frame)
            self._count("corrupt", message, t_s)
        copies = [frame]
        if dup:
            copies.append(_copy(frame))
            self._count("duplicate", message, t_s)
        if f.delay_s or f.jitter_s:
            for c in copies:
                self._seq += 1
                self._held.append(_Held(t_s + f.delay_s + extra, self._seq, message, c))
            self._count("delay", message, t_s, len(copies))
            return self._judged(message, out, t_s)
        return self._judged(message, out + copies, t_s)

    def due(self, t_s: float) -> list[tuple[str, can.Message]]:
        out = [(h.message, h.frame) for h in self._release(t_s)]
        for message, frame in out:
            self._judge(message, frame, t_s)
        return out

    @property
    def held(self) -> int:
        """Frames held back (a delay) and not yet sent."""
        return len(self._held)

    def _release(self, t_s: float, message: str | None = None) -> list[_Held]:
        ready = sorted((h for h in self._held if h.due_s <= t_s + 1e-9 and (message is None or h.message == message)),
                       key=lambda h: (h.due_s, h.seq))  # fmt: skip
        if ready:
            ids = {id(h) for h in ready}
            self._held = [h for h in self._held if id(h) not in ids]
        return ready

    def _with_counter(self, message: str, frame: can.Message, counter: int) -> can.Message:
        """The frame with another alive counter and its CRC made right again: a pure counter fault."""
        from hil.bus.e2e import crc8

        e = self.codec.e2e(message)
        data = bytearray(frame.data)
        data[e.counter_byte] = (data[e.counter_byte] & ~(e.counter_mask << e.counter_shift) & 0xFF) | ((counter & e.counter_mask) << e.counter_shift)
        if e.crc_signal is not None:
            b = e.crc_byte
            data[b] = crc8(e.data_id, bytes(data[:b] + data[b + 1 :]))
        return _copy(frame, data)

    def _corrupted(self, message: str, frame: can.Message) -> can.Message:
        """A copy with the CRC byte inverted (always a wrong CRC); a message without a CRC gets
        a flipped payload bit instead, which no receiver can detect."""
        e = self.codec.e2e(message)
        data = bytearray(frame.data)
        if e.crc_signal is not None:
            data[e.crc_byte] ^= 0xFF
        else:
            data[0] ^= 0x01
        return _copy(frame, data)

    # ---------------------------------------------------------------- lockstep prediction
    def _judged(self, message: str, frames: list[can.Message], t_s: float) -> list[can.Message]:
        for frame in frames:
            self._judge(message, frame, t_s)
        return frames

    def _judge(self, message: str, frame: can.Message, t_s: float) -> None:
        sup = self._mirror.get(message)
        if sup is None:
            return
        from hil.bus.e2e import ACCEPTED

        dec = self.codec.decode(frame)
        if sup.receive(dec.counter, dec.crc_ok, dec.dlc_ok, t_s) in ACCEPTED:
            self._accepted_at[message] = (dec.counter, t_s)

    def sensor_set_delivered(self, counter: int, t_s: float) -> bool:
        """Whether every sensor frame the plant sent at ``t_s`` with ``counter`` will be taken
        by its receivers' E2E check (so the controller can answer the period)."""
        # the plant's own clock and k * period differ in the last bits: same period within 1 us
        return all((got := self._accepted_at.get(m)) is not None and got[0] == counter and abs(got[1] - t_s) < 1e-6
                   for m in self._mirror)  # fmt: skip

    def awaited(self, needed: tuple[str, ...], counter: int, t_s: float) -> tuple[str, ...]:
        """Of the answers a lockstep plant waits for (``needed``), those that will be sent this
        period; call once per period, after the sensor frames went out. The controller answers
        a whole sensor set; the brake ECU answers each BRAKE_TORQUE_CMD its E2E check takes,
        predicted here with the ECU's own rule on the same sequence of frames. Whether the plant
        then takes an answer is its own supervision's business."""
        if not self.sensor_set_delivered(counter, t_s):
            return ()
        from hil.bus.e2e import ACCEPTED

        ecu_answers = self._ecu_mirror.receive(counter, True, True, t_s) in ACCEPTED
        # the controller adds CTRL_STATUS to every tenth answer (hil.nodes.controller_node); the plant
        # reads its mode and Mt*, so it waits for that one too
        status = ("CTRL_STATUS",) if self._answers % self._status_every == 0 else ()
        self._answers += 1
        return tuple(m for m in needed if m != "BRAKE_STATUS" or ecu_answers) + status


def status_every(codec) -> int:
    """The controller adds CTRL_STATUS to every this-many-th answer (hil.nodes.controller_node):
    its cycle over the commands'."""
    return round(codec.cycle_time_s("CTRL_STATUS") / codec.cycle_time_s("RUDDER_CMD"))


def _copy(frame: can.Message, data: bytes | bytearray | None = None) -> can.Message:
    return can.Message(arbitration_id=frame.arbitration_id, is_extended_id=frame.is_extended_id, is_fd=frame.is_fd,
                       dlc=frame.dlc, data=bytes(frame.data if data is None else data))  # fmt: skip


def injector_for(faults: Faults | None, node: str, codec, messages: tuple[str, ...] | None = None) -> FaultInjector | None:
    """The injector for ``node``'s sending (``messages``: what it sends, where its DBC senders
    do not say), or None when the scenario gives it nothing to do (so a run without faults pays nothing)."""
    if faults is None or not faults.active:
        return None
    inj = FaultInjector(faults, node, codec, messages)
    return inj if inj.active else None


