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
- Construction (loading and validating the DBC, by the ICD's rules in ``hil.bus.icd_rules``)
  is once per process.

A signal map (``hil.config.signal_map``, ``load_codec``) puts the rig's logical names on another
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
from cantools.database.can import Database

from hil.bus import dbc as dbcmod
from hil.bus.e2e import crc8
from hil.bus.icd_rules import (CRC_ALGORITHMS, EFF_FLAG, FD_LENGTHS, FRAME_BYTES, RIG_COUNTER_MODULO, E2EScheme, Spec, Where,
                                build_spec, camel_case, id_text, rig_scheme)  # fmt: skip
from hil.errors import ConfigError, HilError, Said

__all__ = ["CRC_ALGORITHMS", "EFF_FLAG", "FD_LENGTHS", "FRAME_BYTES", "RIG_COUNTER_MODULO", "E2EScheme", "camel_case", "rig_scheme",
           "RIG_MESSAGES", "CodecError", "Decoded", "RigCodec", "frame_key", "id_text", "load_codec"]  # the ICD's rules re-exported

# The messages the nodes use (hil.nodes: each Node's sends= and receives=, hil.bus.signals):
# message -> (sender, receivers the nodes need, the value signals hil.bus.signals fills). A DBC
# without one of them, or with another set of value signals (quantise and encode want every
# value signal, no more), would fail in a node after start-up; the codec names it at load.
RIG_MESSAGES: dict[str, tuple[str, tuple[str, ...], tuple[str, ...]]] = {
    "WHEEL_SPEEDS": ("PLANT", ("CTRL", "BECU"), ("NoseWheelSpeed", "LeftMainWheelSpeed", "RightMainWheelSpeed")),
    "INERTIAL": ("PLANT", ("CTRL",), ("YawRate", "LongitudinalAccel", "LateralAccel")),
    "RUNWAY_POSITION": ("PLANT", ("CTRL",), ("LateralPosition", "Heading", "GroundSpeed")),
    "PLANT_STATUS": ("PLANT", ("CTRL", "BECU"), ("SimTime", "Phase", "OnRunway", "CommandTimeout", "OverrunCount")),
    "RUDDER_CMD": ("CTRL", ("PLANT",), ("RudderAngleCmd",)),
    "BRAKE_TORQUE_CMD": ("CTRL", ("BECU", "PLANT"), ("LeftBrakeTorqueCmd", "RightBrakeTorqueCmd")),
    "CTRL_STATUS": ("CTRL", ("PLANT",), ("Mode", "FaultFlags", "SolveTimeUs", "YawMomentCmd")),
    "BRAKE_STATUS": ("BECU", ("PLANT",), ("LeftBrakeTorqueApplied", "RightBrakeTorqueApplied", "AntiskidActiveLeft",
                                          "AntiskidActiveRight", "Fault")),
}  # fmt: skip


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


def frame_key(msg: can.Message) -> int:
    """The id a frame is known by: its arbitration id, with ``EFF_FLAG`` for a 29-bit one (an
    extended and a standard frame of the same number are different messages)."""
    return msg.arbitration_id | EFF_FLAG if msg.is_extended_id else msg.arbitration_id


def load_codec(dbc_path: str | Path | None = None, signal_map_path: str | Path | None = None) -> RigCodec:
    """The codec every command and node uses: the rig's DBC (default ``dbc/aog.dbc``), put onto
    another DBC by ``signal_map_path`` if given (``hil.config.signal_map``). ConfigError on any
    bad file, naming it, the key and the value."""
    path = dbcmod.DEFAULT_DBC if dbc_path is None else dbc_path
    rig_db = dbcmod.load_database(path)
    if signal_map_path is None:
        return RigCodec(rig_db, source=str(path))
    from hil.config.signal_map import load_signal_map  # only a mapped codec needs the TOML reader

    # the rig's DBC on its own first: a map read against a broken DBC would blame the map
    RigCodec(rig_db, source=str(path))
    m = load_signal_map(signal_map_path, rig_db)
    return RigCodec(m.database, schemes=m.schemes, fixed=m.fixed, physical_names=m.physical_names, signal_map=m,
                    source=str(path))  # fmt: skip


class RigCodec:
    """Encode, decode and quantise the rig's messages by name. ``db``: a cantools Database, a
    DBC path, or None for ``hil.bus.dbc.DEFAULT_DBC``; ``source`` names the DBC file in errors
    (taken from ``db`` when that is a path). Raises ConfigError, naming the file, the message and
    the signal, if the DBC breaks the ICD's rules: every message the rig uses (``RIG_MESSAGES``)
    present with its sender, receivers and value signals; 8-byte classical frames; Counter and
    Crc in place and raw; cycle time and data id set; every value signal with a finite non-zero
    scale, a finite offset and a range its raw bits hold; and the ranges the rig's own codes
    need (``hil.config.ranges.FIXED_NEEDS``: phases, modes, flags, counts)."""

    def __init__(self, db: Database | str | Path | None = None, *, schemes: dict[str, E2EScheme] | None = None,
                 fixed: dict[str, dict] | None = None, physical_names: dict[str, str] | None = None,
                 signal_map=None, source: str | None = None):  # fmt: skip
        if not isinstance(db, Database):
            path = dbcmod.DEFAULT_DBC if db is None else db
            source = source or str(path)
            db = dbcmod.load_database(path)
        self.db = db
        self.source = source or "DBC"  # a Database given without its file
        self.signal_map = signal_map  # the SignalMap this codec came from, or None
        schemes, fixed, names = schemes or {}, fixed or {}, physical_names or {}
        self._where: dict[str, Where] = {m.name: Where(self.source, m.name) for m in db.messages}
        if signal_map is not None:  # mapped messages live in the supplier's DBC, under its names
            for mm in signal_map.messages:
                renamed = tuple((lo, ph) for lo, ph in mm.signals if lo != ph)
                self._where[mm.logical] = Where(str(signal_map.dbc), mm.physical, renamed)
            for rb in signal_map.restbus_sent:
                self._where[rb.name] = Where(str(signal_map.dbc), rb.name)
        self._check_rig_messages()
        events = set() if signal_map is None else {rb.name for rb in signal_map.restbus_sent if not rb.cyclic}
        self._specs: dict[str, Spec] = {
            m.name: build_spec(m, self._where[m.name], schemes.get(m.name), fixed.get(m.name), names.get(m.name, ""), m.name in events)
            for m in self.db.messages
        }
        self._check_value_signals()
        self._by_id: dict[int, Spec] = {s.frame_id: s for s in self._specs.values()}
        # A supplier counter counting to 256 (say) advances by the rig's 4-bit steps: per
        # message, the last rig count sent and the counter value it became.
        self._tx_counter: dict[str, tuple[int, int]] = {}
        from hil.config.ranges import FIXED_NEEDS, check_needs  # ranges reads the enums of the nodes' codes

        check_needs(self, FIXED_NEEDS)

    def _check_rig_messages(self) -> None:
        names = {m.name: m for m in self.db.messages}
        for name, (sender, receivers, _) in RIG_MESSAGES.items():
            msg = names.get(name)
            if msg is None:
                raise ConfigError(self.source, name, "a message the rig uses (BO_ ... " + name + ")",
                                  Said(f"no such message (the DBC has {', '.join(names)})"))  # fmt: skip
            where = self._where[name]
            if sender not in msg.senders:
                raise ConfigError(where.source, where.key(name) + ": sender", f"{sender} (the rig's node that sends it)",
                                  Said(", ".join(msg.senders) or "none"))  # fmt: skip
            missing = [r for r in receivers if r not in msg.receivers]
            if missing:
                raise ConfigError(where.source, where.key(name) + ": receivers", f"{', '.join(receivers)} among them "
                                  "(the rig's nodes that read it)", Said(", ".join(sorted(msg.receivers)) or "none"))  # fmt: skip

    def _check_value_signals(self) -> None:
        for name, (_, _, signals) in RIG_MESSAGES.items():
            have = self._specs[name].value_names
            where = self._where[name]
            missing = [s for s in signals if s not in have]
            if missing:
                raise ConfigError(where.source, where.key(name, missing[0]), "a signal the rig sends in " + name,
                                  Said("no such signal"))  # fmt: skip
            extra = [s for s in have if s not in signals]
            if extra:
                raise ConfigError(where.source, where.key(name, extra[0]),
                                  f"only the rig's signals in {name} ({', '.join(signals)}, Counter, Crc): nothing sends it",
                                  Said("a signal the rig does not know"))  # fmt: skip

    def where(self, message: str, signal: str | None = None) -> tuple[str, str]:
        """(the DBC file, ``MESSAGE: Signal`` as that file names them) for error messages."""
        w = self._where[message]
        return w.source, w.key(message, signal)

    # -- lookup ---------------------------------------------------------------------------

    def _spec(self, name: str) -> Spec:
        try:
            return self._specs[name]
        except (KeyError, TypeError):
            raise CodecError("codec", "message", f"one of {', '.join(self._specs)}", name) from None

    def message_names(self) -> tuple[str, ...]:
        return tuple(self._specs)

    @property
    def restbus(self) -> tuple:
        """The restbus's messages (``hil.config.restbus.RestbusMessage``) this codec's map lists, sent or not."""
        return () if self.signal_map is None else self.signal_map.restbus

    def restbus_names(self) -> tuple[str, ...]:
        """The messages the restbus sends (each a message of this codec, under its DBC name)."""
        return tuple(r.name for r in self.restbus if r.sent)

    def is_event(self, name: str) -> bool:
        """An on-change restbus message: no cycle time (``cycle_time_s`` inf), none to judge."""
        return math.isinf(self._spec(name).cycle_s)

    def signal_names(self, name: str) -> tuple[str, ...]:
        """The signals a caller gives to ``encode``/``quantise`` (Counter and Crc excluded)."""
        return self._spec(name).value_names

    def frame_id(self, name: str) -> int:
        """The message's frame key (``frame_key``: its id, ``EFF_FLAG`` marking a 29-bit one)."""
        return self._spec(name).frame_id

    def frame_format(self, name: str) -> str:
        """How the message goes on the wire: "CAN", "CAN FD" or "CAN FD BRS", and its length."""
        spec = self._spec(name)
        kind = "CAN FD BRS" if spec.brs else "CAN FD" if spec.fd else "CAN"
        return f"{kind} {spec.length} B"

    @property
    def carries_fd(self) -> bool:
        """Some message is CAN FD: the bus must be opened for FD frames."""
        return any(s.fd for s in self._specs.values())

    def data_id(self, name: str) -> int:
        return self._spec(name).data_id

    def cycle_time_s(self, name: str) -> float:
        return self._spec(name).cycle_s

    def senders(self, name: str) -> tuple[str, ...]:
        return tuple(self._spec(name).message.senders)

    def value_choices(self, name: str, signal: str) -> dict[str, int]:
        """The DBC's names for a signal's values (its VAL_ table: SAFE -> 2), none for most."""
        sig = self._spec(name).message.get_signal_by_name(signal)
        return {str(text): int(raw) for raw, text in (sig.choices or {}).items()}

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
        spec = self._by_id.get(frame_key(msg))
        data = msg.data
        if spec is None or spec.counter_signal is None or len(data) != spec.length:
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

    def _range_text(self, spec: Spec, sname: str) -> str:
        sig = spec.message.get_signal_by_name(sname)
        unit = f" {sig.unit}" if sig.unit else ""
        return f"a value in [{sig.minimum}, {sig.maximum}]{unit}"

    def _missing_or_bad(self, spec: Spec, values) -> CodecError:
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
        counter (``counter & 0xF``) and the CRC-8 over the data id and the other bytes filled in;
        CAN FD, bit-rate switch and a 29-bit id where the message's DBC says so."""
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
        return can.Message(arbitration_id=spec.frame_id & ~EFF_FLAG, is_extended_id=bool(spec.frame_id & EFF_FLAG), is_fd=spec.fd,
                           bitrate_switch=spec.brs, dlc=spec.length, data=payload)  # fmt: skip

    def _wire_counter(self, spec: Spec, counter: int) -> int:
        modulo = spec.e2e.counter_modulo
        if modulo == RIG_COUNTER_MODULO:
            return counter & 0xF
        last = self._tx_counter.get(spec.name)
        wire = counter & 0xF if last is None else (last[1] + ((counter - last[0]) & 0xF)) % modulo
        self._tx_counter[spec.name] = (counter, wire)
        return wire

    def decode(self, msg: can.Message) -> Decoded:
        """Classify and decode one received frame; never raises for a bad frame."""
        fid = frame_key(msg)
        data = bytes(msg.data or b"")
        spec = None if msg.is_error_frame else self._by_id.get(fid)
        if spec is None:
            return Decoded(None, {}, None, False, len(data) == FRAME_BYTES, "unknown_id", fid)
        # "dlc": not the frame the DBC defines: its length, or classical where FD is defined (or the other way)
        if msg.is_remote_frame or msg.is_fd != spec.fd or msg.dlc != spec.length or len(data) != spec.length:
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
