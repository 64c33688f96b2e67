"""The scenario's ``[faults]``: what the nodes inject into their own sending, read and checked.

The injection itself, in the sending node's bus layer, is ``hil.inject.injector``; this module
is the schema, its one-line errors, and what lockstep can take.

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

    [[faults.restbus]]                # a restbus message's (hil.config.restbus), checked against the run's map
    message = "LGCIU_WOW"
    signal = "WOW_Left"               # with value: this signal sends it ...
    value = 0.0
    from_s = 3.0                      # ... from this time on
    stop_s = 3.0                      # and the frame faults of [[faults.message]], by the same keys

    [[faults.brake]]                  # a brake's hydraulics fail (the emulated ECU's, --brakes ecu)
    side = "left"                     # left or right main gear
    from_s = 3.0                      # from this simulated time on ...
    capacity = 0.0                    # ... it gives at most this share of its maximum torque

Times are the sending node's simulated time (``Node.sim_time_s``). A babbling node is a
process of its own: ``python -m hil.inject.babble --bus SPEC --duration 2 [--id 0x000]``.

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
real time. Value faults on them are fine, and so are brake failures: physics in the ECU's
model (plant.ecu_model), not frames, so SIL and lockstep run them alike.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hil.config.reader import Reader
from hil.errors import ConfigError, Said

SENSOR_MESSAGES = ("WHEEL_SPEEDS", "INERTIAL", "RUNWAY_POSITION")
NODES = ("PLANT", "CTRL", "BECU")
# the plant waits for these each lockstep period (hil.nodes.plant_node): withholding one stalls it
LOCKSTEP_AWAITED = ("RUDDER_CMD", "BRAKE_TORQUE_CMD", "BRAKE_STATUS")
LOG_NAMES = {"PLANT": "plant", "CTRL": "controller", "BECU": "brake-ecu"}  # the nodes' log prefixes
DEFAULT_CORRUPT_PROBABILITY = 0.1

_FAULTS_KEYS = ("seed", "sensor_loss_probability", "sensor_stop_s", "corrupt_frames", "corrupt_probability",
                "message", "signal", "node", "brake", "restbus")  # fmt: skip
_MESSAGE_KEYS = ("message", "loss_probability", "delay_s", "jitter_s", "duplicate_probability",
                 "freeze_counter_from_s", "corrupt_from_s", "stop_s")  # fmt: skip
_SIGNAL_KEYS = ("message", "signal", "bias", "noise_std", "from_s", "stuck_from_s")
_NODE_KEYS = ("node", "stop_s")
_BRAKE_KEYS = ("side", "from_s", "capacity")
_RESTBUS_KEYS = ("message", "signal", "value", "from_s", *_MESSAGE_KEYS[1:])
SIDES = ("left", "right")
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
    value: float | None = None  # sent instead of the signal's own value from ``from_s`` on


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
    brakes: tuple[tuple[str, float, float], ...] = ()  # (side, from_s, capacity)
    restbus: tuple[tuple[str, str, str | None], ...] = ()  # (key, message, signal) to check against the run's map

    @property
    def active(self) -> bool:
        """Frame or value faults for the nodes' injectors (brake failures are the ECU model's)."""
        return bool(self.sensor_loss_probability or self.sensor_stop_s is not None or self.corrupt_frames
                    or self.messages or self.signals or self.node_stops)  # fmt: skip

    def brake_capacity(self, t_s: float) -> tuple[float, float]:
        """Each brake's share of its maximum torque at simulated time ``t_s`` (plant.ecu_model)."""
        left = right = 1.0
        for side, from_s, capacity in self.brakes:
            if t_s >= from_s - 1e-9:
                left, right = (min(left, capacity), right) if side == "left" else (left, min(right, capacity))
        return left, right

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


def _dbc_names() -> dict[str, tuple[str, ...]]:
    """The rig's logical message names and each one's value signals (counter and CRC are the
    codec's): a signal map keeps these names, so they hold for every bus the rig runs on."""
    from hil.bus.codec import RigCodec

    codec = RigCodec()
    return {m: codec.signal_names(m) for m in codec.message_names()}


def parse_faults(raw: Any, source: str) -> Faults:
    """Validate a scenario's ``[faults]`` table; ConfigError(source, "faults.KEY", ...) on any flaw."""
    r = Reader(source)
    t = r.table(raw, "faults", _FAULTS_KEYS, "[faults]")
    seed = r.integer(t, "faults.seed", 0, 0)
    loss = r.number(t, "faults.sensor_loss_probability", "[0, 1]", 0.0)
    stop = r.number(t, "faults.sensor_stop_s", "[0, 600]", None)
    corrupt = r.integer(t, "faults.corrupt_frames", 0, 0)
    corrupt_p = r.number(t, "faults.corrupt_probability", "(0, 1]", DEFAULT_CORRUPT_PROBABILITY)
    names = _dbc_names() if any(k in t for k in ("message", "signal")) else {}
    messages: list[MessageFaults] = []
    for i, e in enumerate(r.entries(t.get("message", []), "faults.message")):
        key = f"faults.message[{i}]"
        r.table(e, key, _MESSAGE_KEYS, "[[faults.message]]")
        msg = r.name(e, f"{key}.message", tuple(names), "a message of the DBC")
        if any(m.message == msg for m in messages):
            r.fail(f"{key}.message", "one [[faults.message]] entry per message", msg)
        messages.append(_frame_faults(r, e, key, msg))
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
            bias=r.number(e, f"{key}.bias", None, 0.0),
            noise_std=r.number(e, f"{key}.noise_std", "[0, inf)", 0.0),
            from_s=r.number(e, f"{key}.from_s", "[0, 600]", 0.0),
            stuck_from_s=r.number(e, f"{key}.stuck_from_s", "[0, 600]", None),
        ))  # fmt: skip
    stops: list[tuple[str, float]] = []
    for i, e in enumerate(r.entries(t.get("node", []), "faults.node")):
        key = f"faults.node[{i}]"
        r.table(e, key, _NODE_KEYS, "[[faults.node]]")
        node = r.name(e, f"{key}.node", NODES, "a node of the rig")
        if any(n == node for n, _ in stops):
            r.fail(f"{key}.node", "one [[faults.node]] entry per node", node)
        at = r.number(e, f"{key}.stop_s", "[0, 600]", None)
        if at is None:
            r.fail(f"{key}.stop_s", f"a number in {_TIME} (the key is required)", Said("nothing"))
        stops.append((node, at))
    restbus = _restbus(r, t, messages, signals)
    return Faults(seed, loss, stop, corrupt, corrupt_p, tuple(messages), tuple(signals), tuple(stops), _brakes(r, t), restbus)


def _frame_faults(r: Reader, e: dict, key: str, msg: str) -> MessageFaults:
    """The frame-fault keys of one [[faults.message]] (or [[faults.restbus]]) entry."""
    return MessageFaults(
        msg,
        loss_probability=r.number(e, f"{key}.loss_probability", "[0, 1]", 0.0),
        delay_s=r.number(e, f"{key}.delay_s", "[0, 10]", 0.0),
        jitter_s=r.number(e, f"{key}.jitter_s", "[0, 10]", 0.0),
        duplicate_probability=r.number(e, f"{key}.duplicate_probability", "[0, 1]", 0.0),
        freeze_counter_from_s=r.number(e, f"{key}.freeze_counter_from_s", "[0, 600]", None),
        corrupt_from_s=r.number(e, f"{key}.corrupt_from_s", "[0, 600]", None),
        stop_s=r.number(e, f"{key}.stop_s", "[0, 600]", None),
    )


def _restbus(r: Reader, t: dict, messages: list, signals: list) -> tuple[tuple[str, str, str | None], ...]:
    """[[faults.restbus]] into the same frame and value faults as the rig's messages get; which
    messages and signals there are is the run's signal map's, checked by ``check_restbus``."""
    named: list[tuple[str, str, str | None]] = []
    for i, e in enumerate(r.entries(t.get("restbus", []), "faults.restbus")):
        key = f"faults.restbus[{i}]"
        r.table(e, key, _RESTBUS_KEYS, "[[faults.restbus]]")
        msg = e.get("message")
        if not isinstance(msg, str) or not msg:
            r.fail(f"{key}.message", "a restbus message's name (the key is required)", msg if "message" in e else Said("nothing"))
        if any(m.message == msg for m in messages):
            r.fail(f"{key}.message", "one entry per message", msg)
        signal = e.get("signal")
        if (signal is None) != ("value" not in e):
            r.fail(f"{key}.{'value' if signal is not None else 'signal'}", "signal and value together", Said("one without the other"))
        if signal is not None:
            signals.append(SignalFaults(msg, str(signal), value=r.number(e, f"{key}.value", None),
                                        from_s=r.number(e, f"{key}.from_s", "[0, 600]", 0.0)))  # fmt: skip
        frame = _frame_faults(r, e, key, msg)
        if frame != MessageFaults(msg):
            messages.append(frame)
        named.append((key, msg, None if signal is None else str(signal)))
    return tuple(named)


def check_restbus(faults: Faults, codec, source: str) -> None:
    """Every [[faults.restbus]] names a message the run's restbus sends, and a value signal of it."""
    sent = codec.restbus_names()
    for key, msg, signal in faults.restbus:
        if msg not in sent:
            raise ConfigError(source, f"{key}.message", f"a message the restbus sends ({', '.join(sent) or 'none: the map has no [restbus]'})", msg)
        if signal is not None and signal not in codec.signal_names(msg):
            raise ConfigError(source, f"{key}.signal", f"a value signal of {msg} ({', '.join(codec.signal_names(msg))})", signal)


def _brakes(r: Reader, t: dict) -> tuple[tuple[str, float, float], ...]:
    brakes: list[tuple[str, float, float]] = []
    for i, e in enumerate(r.entries(t.get("brake", []), "faults.brake")):
        key = f"faults.brake[{i}]"
        r.table(e, key, _BRAKE_KEYS, "[[faults.brake]]")
        side = r.name(e, f"{key}.side", SIDES, "a main gear")
        if any(b[0] == side for b in brakes):
            r.fail(f"{key}.side", "one [[faults.brake]] entry per side", side)
        at = r.number(e, f"{key}.from_s", "[0, 600]", None)
        if at is None:
            r.fail(f"{key}.from_s", f"a number in {_TIME} (the key is required)", Said("nothing"))
        brakes.append((side, at, r.number(e, f"{key}.capacity", "[0, 1)", 0.0)))
    return tuple(brakes)


def check_brakes(faults: Faults, brakes: str, source: str) -> None:
    """A brake failure is the emulated ECU's: refused (naming the scenario and key) where the rig
    runs none (``brakes`` internal: the plant's own hydraulics; external: an ECU the rig cannot reach into)."""
    if faults.brakes and brakes != "ecu":
        raise ConfigError(source, "faults.brake[0]", "--brakes ecu: a brake failure is the emulated brake ECU's", f"--brakes {brakes}")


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


