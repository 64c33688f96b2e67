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
class _Spec:
    name: str
    message: Message
    frame_id: int
    data_id: int
    cycle_s: float
    counter_signal: str
    crc_signal: str
    value_names: tuple[str, ...]
    # per value signal: (name, scale, offset, lo, hi, raw_lo, raw_hi, identity, choices)
    table: tuple[tuple, ...]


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


def _build_spec(msg: Message) -> _Spec:
    if msg.is_extended_frame or msg.is_fd or msg.length != FRAME_BYTES or msg.is_multiplexed():
        raise ConfigError(msg.name, "frame", "a classical, 11-bit, 8-byte, non-multiplexed frame",
                          f"extended={msg.is_extended_frame} fd={msg.is_fd} length={msg.length}")  # fmt: skip
    prefix = camel_case(msg.name)
    counter, crc = prefix + "Counter", prefix + "Crc"
    _check_e2e_signal(msg, counter, COUNTER_START, COUNTER_LENGTH)
    _check_e2e_signal(msg, crc, CRC_START, CRC_LENGTH)
    values = [s for s in msg.signals if s.name not in (counter, crc)]
    return _Spec(
        name=msg.name,
        message=msg,
        frame_id=msg.frame_id,
        data_id=dbcmod.data_id(msg),
        cycle_s=dbcmod.cycle_time_s(msg),
        counter_signal=counter,
        crc_signal=crc,
        value_names=tuple(s.name for s in values),
        table=tuple(_signal_row(msg, s) for s in values),
    )


class RigCodec:
    """Encode, decode and quantise the rig's messages by name. ``db``: a cantools Database, a
    DBC path, or None for ``hil.bus.dbc.DEFAULT_DBC``. Raises ConfigError if a message breaks the
    ICD's rules (8-byte classical frames, Counter and Crc in place, cycle time and data id set)."""

    def __init__(self, db: Database | str | Path | None = None):
        if not isinstance(db, Database):
            db = dbcmod.load_database(dbcmod.DEFAULT_DBC if db is None else db)
        self.db = db
        self._specs: dict[str, _Spec] = {m.name: _build_spec(m) for m in self.db.messages}
        self._by_id: dict[int, _Spec] = {s.frame_id: s for s in self._specs.values()}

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
        data[spec.counter_signal] = counter & 0xF
        data[spec.crc_signal] = 0
        try:
            payload = bytearray(spec.message.encode(data, scaling=True, padding=False, strict=True))
        except Exception as exc:  # defence in depth: quantise should have caught it
            raise CodecError(name, "values", "values cantools encodes strictly", str(exc)) from exc
        payload[7] = crc8(spec.data_id, payload[:7])
        return can.Message(
            arbitration_id=spec.frame_id, is_extended_id=False, is_fd=False, dlc=FRAME_BYTES, data=payload
        )

    def decode(self, msg: can.Message) -> Decoded:
        """Classify and decode one received frame; never raises for a bad frame."""
        fid = msg.arbitration_id
        data = bytes(msg.data or b"")
        spec = None if (msg.is_extended_id or msg.is_error_frame) else self._by_id.get(fid)
        if spec is None:
            return Decoded(None, {}, None, False, len(data) == FRAME_BYTES, "unknown_id", fid)
        if msg.is_remote_frame or msg.is_fd or msg.dlc != FRAME_BYTES or len(data) != FRAME_BYTES:
            return Decoded(spec.name, {}, None, False, False, "dlc", fid)
        counter = data[6] & 0x0F
        if data[7] != crc8(spec.data_id, data[:7]):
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
