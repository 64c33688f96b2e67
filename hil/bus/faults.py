"""Measured fault injection: the scenario's ``[faults]``, applied in the sending node's bus layer.

The injector sits between a node's values and its transmit call (``hil.nodes.base.Node.send``):
value faults change the named physical values before encoding, frame faults change, drop,
duplicate or hold back the encoded frame after it. Nothing below the node is touched, so the
same faults work on SocketCAN, udp_multicast and python-can's virtual bus, and the receivers
judge what reaches them with their ordinary E2E checks. Every injected fault is counted by
kind (``counts``, written as ``faults_injected`` into the node's stats JSON) and by message
(``by_message``), and the first of each kind is logged to stderr.

Schema (every key optional; unknown keys are errors naming file and key)::

    [faults]
    seed = 1                          # every random draw follows from it: runs repeat exactly
    sensor_loss_probability = 0.05    # each sensor frame (WHEEL_SPEEDS, INERTIAL, RUNWAY_POSITION) dropped
    sensor_stop_s = 10.0              # the plant sends no sensor frame from this simulated time on
    corrupt_frames = 1000             # this many sensor frames sent with a wrong CRC ...
    corrupt_probability = 0.1         # ... each sensor frame being one of them with this chance

    [[faults.message]]                # one entry per message; its keys override the global ones
    message = "RUDDER_CMD"
    loss_probability = 0.0            # each frame dropped
    delay_s = 0.0                     # each frame held back this long (simulated time) ...
    jitter_s = 0.0                    # ... plus uniform(0, jitter_s)
    duplicate_probability = 0.0       # each frame sent twice (the receiver sees a repeated counter)
    freeze_counter_from_s = 5.0       # the alive counter stops changing (CRC kept right)
    corrupt_from_s = 5.0              # every frame from then on has a wrong CRC
    stop_s = 5.0                      # no frame from then on

    [[faults.signal]]                 # value faults, before encoding (the frame stays sound)
    message = "RUNWAY_POSITION"
    signal = "LateralPosition"
    bias = 0.5                        # added, in the signal's unit
    noise_std = 0.0                   # gaussian noise added, in the signal's unit
    from_s = 0.0                      # bias and noise from this time on
    stuck_from_s = 8.0                # the value freezes at what it was then

    [[faults.node]]                   # a node that falls silent (its process goes on)
    node = "CTRL"                     # PLANT, CTRL or BECU
    stop_s = 12.0

Times are the sending node's simulated time (``Node.sim_time_s``). A babbling node is a
process of its own: ``python -m hil.bus.faults babble --bus SPEC --duration 2 [--id 0x000]``.

Determinism: each (node, message, kind) has its own random stream seeded from ``seed``, and a
stream is drawn once per frame whatever the other kinds decide, so adding a fault to one
message never changes what happens to another, and a lockstep run repeats exactly.

Lockstep: the plant waits, each period, for the commands answering its sensor frames. A
period whose sensor set the plant's own injector spoiled (a frame dropped, corrupted, held
back, or one the receivers' E2E check will reject because of an earlier fault) gets no answer;
the injector predicts that with the receivers' own rule (``hil.bus.e2e.MessageSupervisor``
fed with exactly the frames it put on the bus), so the plant does not wait for it and holds
the last command while it is fresh, as the plant's supervision decides. Frame faults on
a message the plant waits for (RUDDER_CMD, BRAKE_TORQUE_CMD, BRAKE_STATUS; a silent CTRL or
BECU) cannot be told from a slow peer in lockstep, so ``check_mode`` refuses them there: use
real time. Value faults on them are fine.
"""

from __future__ import annotations

import argparse
import math
import random
import sys
import time
from dataclasses import dataclass, field
from typing import Any, NoReturn

import can

from hil.errors import ConfigError

SENSOR_MESSAGES = ("WHEEL_SPEEDS", "INERTIAL", "RUNWAY_POSITION")
NODES = ("PLANT", "CTRL", "BECU")
# the plant waits for these each lockstep period (hil.nodes.plant): withholding one stalls it
LOCKSTEP_AWAITED = ("RUDDER_CMD", "BRAKE_TORQUE_CMD", "BRAKE_STATUS")
LOG_NAMES = {"PLANT": "plant", "CTRL": "controller", "BECU": "brake-ecu"}  # the nodes' log prefixes
DEFAULT_CORRUPT_PROBABILITY = 0.1

_FAULTS_KEYS = ("seed", "sensor_loss_probability", "sensor_stop_s", "corrupt_frames", "corrupt_probability",
                "message", "signal", "node")  # fmt: skip
_MESSAGE_KEYS = ("message", "loss_probability", "delay_s", "jitter_s", "duplicate_probability",
                 "freeze_counter_from_s", "corrupt_from_s", "stop_s")  # fmt: skip
_SIGNAL_KEYS = ("message", "signal", "bias", "noise_std", "from_s", "stuck_from_s")
_NODE_KEYS = ("node", "stop_s")
_TIME = "[0, 600]"  # a scenario's max_time_s is at most 600 s


@dataclass(frozen=True)
class MessageFaults:
    """Frame faults on one message (after encoding). Times in the sender's simulated seconds."""

    message: str
    loss_probability: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    duplicate_probability: float = 0.0
    freeze_counter_from_s: float | None = None
    corrupt_from_s: float | None = None
    stop_s: float | None = None

    @property
    def withholds(self) -> bool:
        """Whether some frames may not arrive sound and on time (what stalls a lockstep wait)."""
        return bool(self.loss_probability or self.delay_s or self.jitter_s) or any(
            t is not None for t in (self.freeze_counter_from_s, self.corrupt_from_s, self.stop_s))  # fmt: skip


@dataclass(frozen=True)
class SignalFaults:
    """Value faults on one signal (before encoding), in the signal's unit."""

    message: str
    signal: str
    bias: float = 0.0
    noise_std: float = 0.0
    from_s: float = 0.0
    stuck_from_s: float | None = None


@dataclass(frozen=True)
class Faults:
    """A scenario's ``[faults]``; the default injects nothing."""

    seed: int = 0
    sensor_loss_probability: float = 0.0
    sensor_stop_s: float | None = None
    corrupt_frames: int = 0
    corrupt_probability: float = DEFAULT_CORRUPT_PROBABILITY
    messages: tuple[MessageFaults, ...] = ()
    signals: tuple[SignalFaults, ...] = ()
    node_stops: tuple[tuple[str, float], ...] = ()  # (node, stop_s)

    @property
    def active(self) -> bool:
        return bool(self.sensor_loss_probability or self.sensor_stop_s is not None or self.corrupt_frames
                    or self.messages or self.signals or self.node_stops)  # fmt: skip

    def message_plan(self, message: str) -> MessageFaults | None:
        """The frame faults of ``message``: its own entry over the global sensor keys."""
        own = next((m for m in self.messages if m.message == message), None)
        if message in SENSOR_MESSAGES and (self.sensor_loss_probability or self.sensor_stop_s is not None):
            base = MessageFaults(message, loss_probability=self.sensor_loss_probability, stop_s=self.sensor_stop_s)
            if own is None:
                return base
            given = {k: getattr(own, k) for k in _MESSAGE_KEYS[1:] if getattr(own, k) != getattr(MessageFaults(message), k)}
            return MessageFaults(**{**base.__dict__, **given})
        return own


NO_FAULTS = Faults()


# ---------------------------------------------------------------------------------- parsing
class _Said(str):
    """A description in the "got" part of a message: shown without quotes."""

    def __repr__(self) -> str:
        return str(self)


def _shown(got: object) -> object:
    if isinstance(got, bool):
        return _Said("true" if got else "false")
    if isinstance(got, dict):
        return _Said("a table")
    if isinstance(got, list):
        return _Said("an array")
    return got


class _Reader:
    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, expected: str, got: object) -> NoReturn:
        raise ConfigError(self.source, key, expected, _shown(got))

    def table(self, raw: Any, key: str, allowed: tuple[str, ...], header: str) -> dict:
        if not isinstance(raw, dict):
            self.fail(key, f"a table, written {header}", raw)
        for k in raw:
            if k not in allowed:
                self.fail(f"{key}.{k}", f"a key of {header} (one of: {', '.join(allowed)})", _Said("an unknown key"))
        return raw

    def entries(self, raw: Any, key: str) -> list[dict]:
        if not isinstance(raw, list) or not all(isinstance(e, dict) for e in raw):
            self.fail(key, f"an array of tables, written [[{key}]]", raw)
        return raw

    def number(self, table: dict, key: str, lo: float, hi: float, default, *, lo_open: bool = False) -> float | None:
        name = key.rsplit(".", 1)[-1]
        if name not in table:
            return default
        v = table[name]
        inside = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi
        if not inside:
            low = "(" if lo_open else "["
            self.fail(key, f"a number in {low}{lo:g}, {hi:g}]" if math.isfinite(hi) else f"a number {'>' if lo_open else '>='} {lo:g}", v)
        return float(v)

    def integer(self, table: dict, key: str, lo: int, default: int) -> int:
        name = key.rsplit(".", 1)[-1]
        if name not in table:
            return default
        v = table[name]
        if not isinstance(v, int) or isinstance(v, bool) or v < lo:
            self.fail(key, f"an integer >= {lo}", v)
        return v

    def name(self, table: dict, key: str, choices: tuple[str, ...], what: str) -> str:
        name = key.rsplit(".", 1)[-1]
        if name not in table:
            self.fail(key, f"{what} (the key is required)", _Said("nothing"))
        v = table[name]
        if not isinstance(v, str) or v not in choices:
            self.fail(key, f"{what}: one of {', '.join(choices)}", v)
        return v


def _dbc_names() -> dict[str, tuple[str, ...]]:
    """The rig's logical message names and each one's value signals (counter and CRC are the
    codec's): a signal map keeps these names, so they hold for every bus the rig runs on."""
    from hil.bus.codec import RigCodec

    codec = RigCodec()
    return {m: codec.signal_names(m) for m in codec.message_names()}


def parse_faults(raw: Any, source: str) -> Faults:
    """Validate a scenario's ``[faults]`` table; ConfigError(source, "faults.KEY", ...) on any flaw."""
    r = _Reader(source)
    t = r.table(raw, "faults", _FAULTS_KEYS, "[faults]")
    seed = r.integer(t, "faults.seed", 0, 0)
    loss = r.number(t, "faults.sensor_loss_probability", 0.0, 1.0, 0.0)
    stop = r.number(t, "faults.sensor_stop_s", 0.0, 600.0, None)
    corrupt = r.integer(t, "faults.corrupt_frames", 0, 0)
    corrupt_p = r.number(t, "faults.corrupt_probability", 0.0, 1.0, DEFAULT_CORRUPT_PROBABILITY, lo_open=True)
    names = _dbc_names() if any(k in t for k in ("message", "signal")) else {}
    messages: list[MessageFaults] = []
    for i, e in enumerate(r.entries(t.get("message", []), "faults.message")):
        key = f"faults.message[{i}]"
        r.table(e, key, _MESSAGE_KEYS, "[[faults.message]]")
        msg = r.name(e, f"{key}.message", tuple(names), "a message of the DBC")
        if any(m.message == msg for m in messages):
            r.fail(f"{key}.message", "one [[faults.message]] entry per message", msg)
        messages.append(MessageFaults(
            msg,
            loss_probability=r.number(e, f"{key}.loss_probability", 0.0, 1.0, 0.0),
            delay_s=r.number(e, f"{key}.delay_s", 0.0, 10.0, 0.0),
            jitter_s=r.number(e, f"{key}.jitter_s", 0.0, 10.0, 0.0),
            duplicate_probability=r.number(e, f"{key}.duplicate_probability", 0.0, 1.0, 0.0),
            freeze_counter_from_s=r.number(e, f"{key}.freeze_counter_from_s", 0.0, 600.0, None),
            corrupt_from_s=r.number(e, f"{key}.corrupt_from_s", 0.0, 600.0, None),
            stop_s=r.number(e, f"{key}.stop_s", 0.0, 600.0, None),
        ))  # fmt: skip
    signals: list[SignalFaults] = []
    for i, e in enumerate(r.entries(t.get("signal", []), "faults.signal")):
        key = f"faults.signal[{i}]"
        r.table(e, key, _SIGNAL_KEYS, "[[faults.signal]]")
        msg = r.name(e, f"{key}.message", tuple(names), "a message of the DBC")
        sig = r.name(e, f"{key}.signal", names[msg], f"a value signal of {msg}")
        if any((s.message, s.signal) == (msg, sig) for s in signals):
            r.fail(f"{key}.signal", "one [[faults.signal]] entry per signal", sig)
        signals.append(SignalFaults(
            msg, sig,
            bias=r.number(e, f"{key}.bias", -math.inf, math.inf, 0.0),
            noise_std=r.number(e, f"{key}.noise_std", 0.0, math.inf, 0.0),
            from_s=r.number(e, f"{key}.from_s", 0.0, 600.0, 0.0),
            stuck_from_s=r.number(e, f"{key}.stuck_from_s", 0.0, 600.0, None),
        ))  # fmt: skip
    stops: list[tuple[str, float]] = []
    for i, e in enumerate(r.entries(t.get("node", []), "faults.node")):
        key = f"faults.node[{i}]"
        r.table(e, key, _NODE_KEYS, "[[faults.node]]")
        node = r.name(e, f"{key}.node", NODES, "a node of the rig")
        if any(n == node for n, _ in stops):
            r.fail(f"{key}.node", "one [[faults.node]] entry per node", node)
        at = r.number(e, f"{key}.stop_s", 0.0, 600.0, None)
        if at is None:
            r.fail(f"{key}.stop_s", f"a number in {_TIME} (the key is required)", _Said("nothing"))
        stops.append((node, at))
    return Faults(seed, loss, stop, corrupt, corrupt_p, tuple(messages), tuple(signals), tuple(stops))


def check_mode(faults: Faults, mode: str, source: str) -> None:
    """Refuse, in lockstep, frame faults that withhold a command the plant waits for (see the
    module docstring); a ConfigError naming the scenario and the key."""
    if mode != "lockstep":
        return
    for i, m in enumerate(faults.messages):
        if m.message in LOCKSTEP_AWAITED and (m.withholds or m.duplicate_probability):
            raise ConfigError(source, f"faults.message[{i}]", f"no frame faults on {m.message} in lockstep (the plant "
                              "waits for it each period, and cannot tell a withheld frame from a slow peer; use --mode "
                              "realtime)", m.message)  # fmt: skip
    for i, (node, _) in enumerate(faults.node_stops):
        if node != "PLANT":
            raise ConfigError(source, f"faults.node[{i}]", "no silent CTRL or BECU in lockstep (the plant waits for "
                              "their frames each period; use --mode realtime)", node)  # fmt: skip


# ---------------------------------------------------------------------------------- injecting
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
    """The ``Node.faults`` hook for one node (see ``hil.nodes.base``): ``values``, ``frames``,
    ``due``, ``counts``. Build it with ``injector_for``."""

    def __init__(self, faults: Faults, node: str, codec):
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
        sent_here = [m for m in codec.message_names() if node in codec.senders(m)]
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
        self._status_every = round(codec.cycle_time_s("CTRL_STATUS") / codec.cycle_time_s("RUDDER_CMD"))

    @property
    def active(self) -> bool:
        return bool(self._plans)

    # ---------------------------------------------------------------- counting
    def _count(self, kind: str, message: str, t_s: float, n: int = 1) -> None:
        if kind not in self.counts:
            from hil.nodes.base import log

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
            self._count("saturated", message, t_s, clipped)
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
        # the controller adds CTRL_STATUS to every tenth answer (hil.nodes.controller); the plant
        # reads its mode and Mt*, so it waits for that one too
        status = ("CTRL_STATUS",) if self._answers % self._status_every == 0 else ()
        self._answers += 1
        return tuple(m for m in needed if m != "BRAKE_STATUS" or ecu_answers) + status


def _copy(frame: can.Message, data: bytes | bytearray | None = None) -> can.Message:
    return can.Message(arbitration_id=frame.arbitration_id, is_extended_id=frame.is_extended_id, is_fd=frame.is_fd,
                       dlc=frame.dlc, data=bytes(frame.data if data is None else data))  # fmt: skip


def injector_for(faults: Faults | None, node: str, codec) -> FaultInjector | None:
    """The injector for ``node``'s sending, or None when the scenario gives it nothing to do
    (so a run without faults pays nothing)."""
    if faults is None or not faults.active:
        return None
    inj = FaultInjector(faults, node, codec)
    return inj if inj.active else None


# ---------------------------------------------------------------------------------- babbling node
def babble(bus: can.BusABC, duration_s: float, frame_id: int, data: bytes) -> tuple[int, int]:
    """Send ``frame_id`` as fast as the bus takes it for ``duration_s``: (frames sent, sends
    refused). A full transmit queue is what a babbling node causes, so a refusal is counted and
    the babbling goes on."""
    msg = can.Message(arbitration_id=frame_id, is_extended_id=False, data=data)
    sent = refused = 0
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        for _ in range(100):  # the clock read costs more than a send on loopback
            try:
                bus.send(msg)
                sent += 1
            except can.CanError:
                refused += 1
                time.sleep(0.0001)
    return sent, refused


def _main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="python -m hil.bus.faults", description="fault injection tools")
    sub = p.add_subparsers(dest="tool", required=True)
    b = sub.add_parser("babble", help="a babbling node: one id at full speed")
    b.add_argument("--bus", required=True, help="bus spec (udp_multicast only inside a private network namespace)")
    b.add_argument("--duration", type=float, default=2.0, help="seconds (default 2)")
    b.add_argument("--id", default="0x000", help="11-bit id (default 0x000: it wins every arbitration on a real bus)")
    b.add_argument("--data", default="00" * 8, help="payload, hex (default 8 zero bytes)")
    args = p.parse_args(argv)
    from hil.bus.transport import open_bus, parse_bus_spec
    from hil.errors import HilError

    try:
        frame_id = int(args.id, 0)
        data = bytes.fromhex(args.data)
        if not 0 <= frame_id <= 0x7FF or len(data) > 8 or not args.duration > 0:
            raise ValueError
    except ValueError:
        print(f"babble: error: --id an 11-bit id, --data up to 8 bytes hex, --duration > 0; got {args.id} {args.data} {args.duration}", file=sys.stderr)
        return 2
    try:
        with open_bus(parse_bus_spec(args.bus)) as bus:
            print("READY", flush=True)
            sent, refused = babble(bus, args.duration, frame_id, data)
    except HilError as exc:
        print(f"babble: error: {exc}", file=sys.stderr)
        return 2
    print(f"BABBLE sent {sent} frames of 0x{frame_id:03X} in {args.duration:g} s ({sent / args.duration:.0f}/s), {refused} refused", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
