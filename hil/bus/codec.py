"""The rig's DBC codec: named physical values <-> protected 8-byte CAN frames.

Controllers never see bytes; nodes call ``encode`` to send and ``decode`` on every frame they
receive. The codec owns the E2E fields: it fills ``<Name>Counter`` and ``<Name>Crc`` on encode and
checks DLC and CRC on decode, so callers never name those signals.

Hot paths (why the code is shaped as it is):

- ``quantise`` runs in the ``sil`` runner for every message of every control step, so the
  controller sees values exactly as a bus run would deliver them. cantools' encode plus decode
  cost 5-10 us a frame (about 20 us with crccheck's CRC both ways); ``quantise`` replays the
  same arithmetic (cantools' rounding, its range tolerance, its value-table exception) from
  per-signal tuples built once at construction, at 0.3-0.4 us a signal (medians, 2-core
  machine). A hypothesis test pins it to cantools.
- The CRC (crccheck, pure Python) is about 5 us of each encode and of each decode.
- ``decode`` runs for every received frame (about 600 frames/s on the full bus); it never raises
  for a bad frame, because a corrupt frame is counted, not fatal. It calls cantools.
- ``encode`` runs per sent frame (100 Hz per message); it validates through the same checks as
  ``quantise`` (one error text for both), then packs with cantools ``strict=True``.
- Construction (loading and validating the DBC) is once per process.

A signal map (``hil.bus.signal_map``, ``load_codec``) puts the rig's logical names on another
DBC: the codec then holds a *logical* cantools Database, the supplier's messages with the rig's
message and signal names (ids, scaling and byte order the supplier's), plus each message's own
E2E scheme (``E2EScheme``). The rig's own scheme keeps its fixed-position fast path, so a codec
without a map costs what it did; a mapped scheme pays a few attribute reads per frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import can
from cantools.database.can import Database, Message

from hil.bus import dbc as dbcmod
from hil.bus.e2e import crc8
from hil.errors import ConfigError, HilError

FRAME_BYTES = 8
COUNTER_START, COUNTER_LENGTH = 48, 4  # byte 6, low nibble
CRC_START, CRC_LENGTH = 56, 8  # byte 7
RIG_COUNTER_MODULO = 16  # the nodes count periods 0..15 and pair frames by that count
CRC_ALGORITHMS = ("crc8_sae_j1850", "none")


class CodecError(HilError, ValueError):
    """Values that cannot be encoded: names the message, the signal and the value."""

    def __init__(self, message: str, signal: str, expected: str, got: object):
        self.message, self.signal, self.expected, self.got = message, signal, expected, got
        super().__init__(f"{message}: {signal}: expected {expected}, got {got!r}")


@dataclass(frozen=True, slots=True)
class Decoded:
    """One received frame. ``values`` (physical, enums as ints) is empty unless ``reason`` is
    None; ``counter`` is read whenever the frame has 8 bytes, but is only trustworthy if
    ``crc_ok``. ``reason``: None, "unknown_id", "dlc", "crc" or "decode"."""

    name: str | None
    values: dict = field(default_factory=dict)
    counter: int | None = None
    crc_ok: bool = False
    dlc_ok: bool = False
    reason: str | None = None
    frame_id: int = 0

    @property
    def ok(self) -> bool:
        return self.reason is None


def camel_case(message_name: str) -> str:
    """WHEEL_SPEEDS -> WheelSpeeds: the prefix of a message's Counter and Crc signals."""
    return "".join(part.capitalize() for part in message_name.split("_"))


@dataclass(frozen=True, slots=True)
class E2EScheme:
    """Where one message's alive counter and CRC sit, and how the CRC is made.

    ``counter_signal`` None: no counter (the supervision then judges age only, see
    ``hil.bus.e2e``). Otherwise an unsigned field within one byte: ``(data[counter_byte] >>
    counter_shift) & counter_mask``, counting modulo ``counter_modulo`` (a multiple of 16, so
    its low 4 bits are the rig's period count). ``crc_algorithm`` "crc8_sae_j1850": CRC-8 SAE
    J1850 over ``data_id`` (low byte first) and the 7 payload bytes other than ``crc_byte``, in
    order; "none": no CRC (``crc_signal`` None).
    """

    counter_signal: str | None
    counter_modulo: int
    counter_byte: int
    counter_shift: int
    counter_mask: int
    crc_signal: str | None
    crc_algorithm: str
    crc_byte: int
    data_id: int | None


def rig_scheme(message: Message) -> E2EScheme:
    """The rig's ICD scheme: ``<Name>Counter`` at 48|4, ``<Name>Crc`` at 56|8, ``E2EDataId``."""
    prefix = camel_case(message.name)
    return E2EScheme(prefix + "Counter", RIG_COUNTER_MODULO, 6, 0, 0x0F, prefix + "Crc", "crc8_sae_j1850", 7,
                     dbcmod.data_id(message))  # fmt: skip


@dataclass(frozen=True, slots=True)
class _Spec:
    name: str
    message: Message
    frame_id: int
    data_id: int | None
    cycle_s: float
    counter_signal: str | None
    crc_signal: str | None
    value_names: tuple[str, ...]
    # per value signal: (name, scale, offset, lo, hi, raw_lo, raw_hi, identity, choices)
    table: tuple[tuple, ...]
    e2e: E2EScheme
    rig_e2e: bool  # the ICD's fixed positions: decode and encode take the fast path
    fixed: tuple[tuple[str, float], ...] = ()  # supplier signals the rig does not drive, and their values
    physical_name: str = ""  # the message's name in the DBC on the wire


def _signal_row(msg: Message, sig) -> tuple:
    conv = sig.conversion
    if conv.is_float:  # quantise replays integer rounding; IEEE float signals have none
        raise ConfigError(msg.name, sig.name, "an integer signal", "a float signal")
    # The same tolerance cantools applies in its strict range check (message.py), so a value
    # quantise accepts is exactly one encode accepts.
    tol = abs(conv.scale) * 1e-6
    lo = -math.inf if sig.minimum is None else sig.minimum - tol
    hi = math.inf if sig.maximum is None else sig.maximum + tol
    if sig.is_signed:
        raw_lo, raw_hi = -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    else:
        raw_lo, raw_hi = 0, (1 << sig.length) - 1
    identity = conv.scale == 1 and conv.offset == 0  # cantools then returns the raw int itself
    choices = frozenset(conv.choices) if conv.choices else None
    return (sig.name, conv.scale, conv.offset, lo, hi, raw_lo, raw_hi, identity, choices)


def _check_e2e_signal(msg: Message, name: str, start: int, length: int) -> None:
    sig = next((s for s in msg.signals if s.name == name), None)
    got = None
    if sig is not None:
        got = f"{sig.start}|{sig.length}@{1 if sig.byte_order == 'little_endian' else 0}{'-' if sig.is_signed else '+'}"
    if got != f"{start}|{length}@1+":
        raise ConfigError(msg.name, name, f"an unsigned Intel signal at {start}|{length}", got or "no such signal")


def _build_spec(msg: Message, scheme: E2EScheme | None = None, fixed: dict | None = None, physical_name: str = "") -> _Spec:
    """``scheme`` None: the rig's own ICD rules, checked here; a scheme from a signal map was
    checked against its DBC where the map was read (``hil.bus.signal_map``)."""
    if msg.is_extended_frame or msg.is_fd or msg.length != FRAME_BYTES or msg.is_multiplexed():
        raise ConfigError(msg.name, "frame", "a classical, 11-bit, 8-byte, non-multiplexed frame",
                          f"extended={msg.is_extended_frame} fd={msg.is_fd} length={msg.length}")  # fmt: skip
    rig = scheme is None
    if rig:
        prefix = camel_case(msg.name)
        _check_e2e_signal(msg, prefix + "Counter", COUNTER_START, COUNTER_LENGTH)
        _check_e2e_signal(msg, prefix + "Crc", CRC_START, CRC_LENGTH)
        scheme = rig_scheme(msg)
    fixed = dict(fixed or {})
    own = {scheme.counter_signal, scheme.crc_signal, *fixed}
    values = [s for s in msg.signals if s.name not in own]
    return _Spec(
        name=msg.name,
        message=msg,
        frame_id=msg.frame_id,
        data_id=scheme.data_id,
        cycle_s=dbcmod.cycle_time_s(msg),
        counter_signal=scheme.counter_signal,
        crc_signal=scheme.crc_signal,
        value_names=tuple(s.name for s in values),
        table=tuple(_signal_row(msg, s) for s in values),
        e2e=scheme,
        rig_e2e=rig,
        fixed=tuple(fixed.items()),
        physical_name=physical_name or msg.name,
    )


def load_codec(dbc_path: str | Path | None = None, signal_map_path: str | Path | None = None) -> RigCodec:
    """The codec every command and node uses: the rig's DBC (default ``dbc/aog.dbc``), put onto
    another DBC by ``signal_map_path`` if given (``hil.bus.signal_map``). ConfigError on any
    bad file, naming it, the key and the value."""
    rig_db = dbcmod.load_database(dbcmod.DEFAULT_DBC if dbc_path is None else dbc_path)
    if signal_map_path is None:
        return RigCodec(rig_db)
    from hil.bus.signal_map import load_signal_map  # only a mapped codec needs the TOML reader

    m = load_signal_map(signal_map_path, rig_db)
    return RigCodec(m.database, schemes=m.schemes, fixed=m.fixed, physical_names=m.physical_names, signal_map=m)


class RigCodec:
    """Encode, decode and quantise the rig's messages by name. ``db``: a cantools Database, a
    DBC path, or None for ``hil.bus.dbc.DEFAULT_DBC``. Raises ConfigError if a message breaks the
    ICD's rules (8-byte classical frames, Counter and Crc in place, cycle time and data id set)."""

    def __init__(self, db: Database | str | Path | None = None, *, schemes: dict[str, E2EScheme] | None = None,
                 fixed: dict[str, dict] | None = None, physical_names: dict[str, str] | None = None,
                 signal_map=None):  # fmt: skip
        if not isinstance(db, Database):
            db = dbcmod.load_database(dbcmod.DEFAULT_DBC if db is None else db)
        self.db = db
        self.signal_map = signal_map  # the SignalMap this codec came from, or None
        schemes, fixed, names = schemes or {}, fixed or {}, physical_names or {}
        self._specs: dict[str, _Spec] = {
            m.name: _build_spec(m, schemes.get(m.name), fixed.get(m.name), names.get(m.name, "")) for m in self.db.messages
        }
        self._by_id: dict[int, _Spec] = {s.frame_id: s for s in self._specs.values()}
        # A supplier counter counting to 256 (say) advances by the rig's 4-bit steps: per
        # message, the last rig count sent and the counter value it became.
        self._tx_counter: dict[str, tuple[int, int]] = {}

    # -- lookup ---------------------------------------------------------------------------

    def _spec(self, name: str) -> _Spec:
        try:
            return self._specs[name]
        except (KeyError, TypeError):
            raise CodecError("codec", "message", f"one of {', '.join(self._specs)}", name) from None

    def message_names(self) -> tuple[str, ...]:
        return tuple(self._specs)

    def signal_names(self, name: str) -> tuple[str, ...]:
        """The signals a caller gives to ``encode``/``quantise`` (Counter and Crc excluded)."""
        return self._spec(name).value_names

    def frame_id(self, name: str) -> int:
        return self._spec(name).frame_id

    def data_id(self, name: str) -> int:
        return self._spec(name).data_id

    def cycle_time_s(self, name: str) -> float:
        return self._spec(name).cycle_s

    def senders(self, name: str) -> tuple[str, ...]:
        return tuple(self._spec(name).message.senders)

    def receivers(self, name: str) -> tuple[str, ...]:
        return tuple(sorted(self._spec(name).message.receivers))

    def physical_name(self, name: str) -> str:
        """The message's name in the DBC on the wire (the supplier's, under a signal map)."""
        return self._spec(name).physical_name

    def e2e(self, name: str) -> E2EScheme:
        return self._spec(name).e2e

    def counter(self, msg: can.Message) -> int | None:
        """The rig's 4-bit count in a frame of a known id, CRC unchecked (for timing figures
        from a log); None for an unknown id, a short frame or a message without a counter."""
        spec = self._by_id.get(msg.arbitration_id)
        data = msg.data
        if spec is None or spec.counter_signal is None or len(data) != FRAME_BYTES:
            return None
        e = spec.e2e
        return (data[e.counter_byte] >> e.counter_shift) & e.counter_mask & 0xF

    # -- hot path -------------------------------------------------------------------------

    def quantise(self, name: str, values: dict) -> dict:
        """The physical values ``decode(encode(name, values, c)).values`` would hold, without
        packing bytes. Raises CodecError exactly where ``encode`` would."""
        spec = self._spec(name)
        out = {}
        try:
            for sname, scale, offset, lo, hi, raw_lo, raw_hi, identity, choices in spec.table:
                v = values[sname]
                if not isinstance(v, (int, float)):
                    raise CodecError(name, sname, "an int or float", v)
                if lo <= v <= hi:  # False for NaN too
                    raw = round((v - offset) / scale)  # cantools' rounding (half to even)
                elif choices is not None and self._raw_or_none(v, scale, offset) in choices:
                    raw = round((v - offset) / scale)  # cantools skips the range check for a table entry
                else:
                    raise CodecError(name, sname, self._range_text(spec, sname), v)
                if raw < raw_lo or raw > raw_hi:
                    raise CodecError(name, sname, self._range_text(spec, sname), v)
                out[sname] = raw if identity else raw * scale + offset
        except CodecError:
            raise
        except KeyError:
            raise self._missing_or_bad(spec, values) from None
        except TypeError:  # values is not a mapping
            raise self._missing_or_bad(spec, values) from None
        except (ValueError, OverflowError):  # inf or NaN reached round(): only if a limit is unset
            raise CodecError(name, sname, self._range_text(spec, sname), v) from None
        if len(values) != len(out):
            raise self._missing_or_bad(spec, values)
        return out

    @staticmethod
    def _raw_or_none(v: float, scale, offset) -> int | None:
        try:
            return round((v - offset) / scale)
        except (ValueError, OverflowError):  # NaN, inf
            return None

    def _range_text(self, spec: _Spec, sname: str) -> str:
        sig = spec.message.get_signal_by_name(sname)
        unit = f" {sig.unit}" if sig.unit else ""
        return f"a value in [{sig.minimum}, {sig.maximum}]{unit}"

    def _missing_or_bad(self, spec: _Spec, values) -> CodecError:
        if not isinstance(values, dict):
            return CodecError(spec.name, "values", "a dict of signal name -> value", type(values).__name__)
        for sname in values:
            if sname in (spec.counter_signal, spec.crc_signal):
                return CodecError(spec.name, sname, "no value: the codec sets the E2E counter and CRC", values[sname])
            if sname not in spec.value_names:
                known = ", ".join(spec.value_names)
                return CodecError(spec.name, str(sname), f"one of the signals {known}", values[sname])
        missing = [s for s in spec.value_names if s not in values]
        return CodecError(spec.name, ", ".join(missing), "a value for every signal", "none given")

    # -- frames ---------------------------------------------------------------------------

    def encode(self, name: str, values: dict, counter: int) -> can.Message:
        """A protected frame: cantools ``encode(strict=True)`` of ``values`` with the alive
        counter (``counter & 0xF``) and the CRC-8 over the data id and bytes 0-6 filled in."""
        spec = self._spec(name)
        self.quantise(name, values)  # the rig's one error text for missing, unknown, bad values
        if not isinstance(counter, int) or isinstance(counter, bool):
            raise CodecError(name, spec.counter_signal, "an int alive counter", counter)
        data = dict(values)
        if spec.rig_e2e:
            data[spec.counter_signal] = counter & 0xF
            data[spec.crc_signal] = 0
        else:
            data.update(spec.fixed)
            if spec.counter_signal is not None:
                data[spec.counter_signal] = self._wire_counter(spec, counter)
            if spec.crc_signal is not None:
                data[spec.crc_signal] = 0
        try:
            payload = bytearray(spec.message.encode(data, scaling=True, padding=False, strict=True))
        except Exception as exc:  # defence in depth: quantise should have caught it
            raise CodecError(name, "values", "values cantools encodes strictly", str(exc)) from exc
        if spec.rig_e2e:
            payload[7] = crc8(spec.data_id, payload[:7])
        elif spec.crc_signal is not None:
            b = spec.e2e.crc_byte
            payload[b] = crc8(spec.data_id, payload[:b] + payload[b + 1 :])
        return can.Message(
            arbitration_id=spec.frame_id, is_extended_id=False, is_fd=False, dlc=FRAME_BYTES, data=payload
        )

    def _wire_counter(self, spec: _Spec, counter: int) -> int:
        modulo = spec.e2e.counter_modulo
        if modulo == RIG_COUNTER_MODULO:
            return counter & 0xF
        last = self._tx_counter.get(spec.name)
        wire = counter & 0xF if last is None else (last[1] + ((counter - last[0]) & 0xF)) % modulo
        self._tx_counter[spec.name] = (counter, wire)
        return wire

    def decode(self, msg: can.Message) -> Decoded:
        """Classify and decode one received frame; never raises for a bad frame."""
        fid = msg.arbitration_id
        data = bytes(msg.data or b"")
        spec = None if (msg.is_extended_id or msg.is_error_frame) else self._by_id.get(fid)
        if spec is None:
            return Decoded(None, {}, None, False, len(data) == FRAME_BYTES, "unknown_id", fid)
        if msg.is_remote_frame or msg.is_fd or msg.dlc != FRAME_BYTES or len(data) != FRAME_BYTES:
            return Decoded(spec.name, {}, None, False, False, "dlc", fid)
        if spec.rig_e2e:
            counter = data[6] & 0x0F
            if data[7] != crc8(spec.data_id, data[:7]):
                return Decoded(spec.name, {}, counter, False, True, "crc", fid)
        else:
            e = spec.e2e
            # the rig sees the low 4 bits: a modulo that is a multiple of 16 keeps every step
            counter = None if e.counter_signal is None else (data[e.counter_byte] >> e.counter_shift) & e.counter_mask & 0xF
            if e.crc_signal is not None:
                b = e.crc_byte
                if data[b] != crc8(e.data_id, data[:b] + data[b + 1 :]):
                    return Decoded(spec.name, {}, counter, False, True, "crc", fid)
        try:
            raw = spec.message.decode(data, decode_choices=False, scaling=True)
            values = {k: raw[k] for k in spec.value_names}
        except Exception:  # noqa: BLE001 - a frame must never take a node down
            return Decoded(spec.name, {}, counter, True, True, "decode", fid)
        # A sender with a good CRC can still put a value outside the DBC's range (an enum
        # nobody defined, say): reject it here, as encode would, rather than in a node.
        for name, _scale, _offset, lo, hi, *_ in spec.table:
            if not lo <= values[name] <= hi:
                return Decoded(spec.name, {}, counter, True, True, "range", fid)
        return Decoded(spec.name, values, counter, True, True, None, fid)
