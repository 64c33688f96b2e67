"""The interface control document's rules, checked once per message when a codec is made:
what a DBC message must be for the codec (``hil.bus.codec``) to run it, turned into the
per-message tables its hot paths read (``Spec``, ``build_spec``), and where each message's E2E
fields sit (``E2EScheme``). Every error names the file, the message and the signal (``Where``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cantools.database.can import Message

from hil.bus import dbc as dbcmod
from hil.errors import ConfigError, Said

FRAME_BYTES = 8  # the rig's own messages: classical frames, DLC 8
FD_LENGTHS = (8, 12, 16, 20, 24, 32, 48, 64)  # the payload lengths a CAN FD frame can have (ISO 11898-1:2015)
EFF_FLAG = 0x80000000  # SocketCAN's CAN_EFF_FLAG: in a frame key, the mark of a 29-bit id
COUNTER_START, COUNTER_LENGTH = 48, 4  # byte 6, low nibble
CRC_START, CRC_LENGTH = 56, 8  # byte 7
RIG_COUNTER_MODULO = 16  # the nodes count periods 0..15 and pair frames by that count
CRC_ALGORITHMS = ("crc8_sae_j1850", "none")


def id_text(key: int) -> str:
    """0x101, or 0x18FF1210x for a 29-bit id (the x of candump and CANalyzer)."""
    return f"0x{key & ~EFF_FLAG:08X}x" if key & EFF_FLAG else f"0x{key:03X}"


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
    J1850 over ``data_id`` (low byte first) and every payload byte other than ``crc_byte``, in
    order (7 of a classical frame, up to 63 of an FD one); "none": no CRC (``crc_signal`` None).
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


def rig_scheme(message: Message, source: str = "DBC") -> E2EScheme:
    """The rig's ICD scheme: ``<Name>Counter`` at 48|4, ``<Name>Crc`` at 56|8, ``E2EDataId``."""
    prefix = camel_case(message.name)
    return E2EScheme(prefix + "Counter", RIG_COUNTER_MODULO, 6, 0, 0x0F, prefix + "Crc", "crc8_sae_j1850", 7,
                     dbcmod.data_id(message, source))  # fmt: skip


@dataclass(frozen=True, slots=True)
class Where:
    """Where a logical message lives, for error messages: its DBC file and its name there, and
    its signals' names there (a signal map renames them; the rig's DBC does not)."""

    source: str
    physical: str
    signals: tuple[tuple[str, str], ...] = ()  # (logical, physical) where they differ

    def key(self, message: str, signal: str | None = None) -> str:
        """``MESSAGE: Signal`` as the file spells them, the rig's names beside where they differ."""
        phys_sig = dict(self.signals).get(signal, signal)
        text = self.physical if signal is None else f"{self.physical}: {phys_sig}"
        if self.physical != message or phys_sig != signal:
            text += f" (the rig's {message}{'' if signal is None else '.' + signal})"
        return text


@dataclass(frozen=True, slots=True)
class Spec:
    """One message as the codec runs it: its checked tables, E2E scheme and frame format."""

    name: str
    message: Message
    frame_id: int  # the frame key (frame_key): EFF_FLAG marks a 29-bit id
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
    length: int = FRAME_BYTES  # payload bytes
    fd: bool = False  # a CAN FD frame
    brs: bool = False  # FD with the bit-rate switch: the data phase at the data bit rate


def _raw_bounds(sig) -> tuple[int, int]:
    if sig.is_signed:
        return -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    return 0, (1 << sig.length) - 1


def _check_scaling(where: Where, msg: Message, sig) -> None:
    """Scale, offset and [minimum, maximum] must mean something and fit the raw bits: a scale of
    0 would divide by zero in the first encode (in the plant, long after start-up), and a range
    the bits cannot hold fails only once a value near its end is sent, with a message about
    that value rather than the DBC."""
    key = where.key(msg.name, sig.name)
    src = where.source
    conv = sig.conversion
    scale, offset = conv.scale, conv.offset
    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale != 0):
        raise ConfigError(src, key, "a finite, non-zero scale (factor)", scale)
    if not (isinstance(offset, (int, float)) and math.isfinite(offset)):
        raise ConfigError(src, key, "a finite offset", offset)
    lo, hi = sig.minimum, sig.maximum
    for bound, value in (("minimum", lo), ("maximum", hi)):
        if value is not None and not math.isfinite(value):
            raise ConfigError(src, key, f"a finite {bound}", value)
    unit = f" {sig.unit}" if sig.unit else ""
    if lo is not None and hi is not None and lo > hi:
        raise ConfigError(src, key, "minimum <= maximum", Said(f"[{lo:g}|{hi:g}]{unit}"))
    raw_lo, raw_hi = _raw_bounds(sig)
    for value in (lo, hi):
        # the ends of the range must encode: round() as cantools does, then the bits must hold it
        if value is not None and not raw_lo <= round((value - offset) / scale) <= raw_hi:
            a, b = sorted((raw_lo * scale + offset, raw_hi * scale + offset))
            kind = "signed" if sig.is_signed else "unsigned"
            raise ConfigError(src, key, f"a range the raw bits can hold ({sig.length} bits {kind} at ({scale:g},{offset:g}) "
                              f"carry [{a:g}, {b:g}]{unit})", Said(f"[{lo:g}|{hi:g}]{unit}"))  # fmt: skip



def _signal_row(where: Where, msg: Message, sig) -> tuple:
    conv = sig.conversion
    if conv.is_float:  # quantise replays integer rounding; IEEE float signals have none
        raise ConfigError(where.source, where.key(msg.name, sig.name), "an integer signal", "a float signal")
    _check_scaling(where, msg, sig)
    # The same tolerance cantools applies in its strict range check (message.py), so a value
    # quantise accepts is exactly one encode accepts.
    tol = abs(conv.scale) * 1e-6
    lo = -math.inf if sig.minimum is None else sig.minimum - tol
    hi = math.inf if sig.maximum is None else sig.maximum + tol
    raw_lo, raw_hi = _raw_bounds(sig)
    identity = conv.scale == 1 and conv.offset == 0  # cantools then returns the raw int itself
    choices = frozenset(conv.choices) if conv.choices else None
    return (sig.name, conv.scale, conv.offset, lo, hi, raw_lo, raw_hi, identity, choices)


def _check_e2e_signal(where: Where, msg: Message, name: str, start: int, length: int) -> None:
    sig = next((s for s in msg.signals if s.name == name), None)
    got = None
    if sig is not None:
        got = f"{sig.start}|{sig.length}@{1 if sig.byte_order == 'little_endian' else 0}{'-' if sig.is_signed else '+'}"
    if got != f"{start}|{length}@1+":
        raise ConfigError(where.source, where.key(msg.name, name), f"an unsigned Intel signal at {start}|{length}", got or "no such signal")


def _check_e2e_range(where: Where, msg: Message, name: str | None, top: int) -> None:
    """The codec writes the counter (0..modulo-1) and the CRC (0..255) raw and strictly: their
    signals must be raw (factor 1, offset 0) and their ranges must let every such value through."""
    if name is None:
        return
    sig = msg.get_signal_by_name(name)
    key = where.key(msg.name, name)
    conv = sig.conversion
    if conv.scale != 1 or conv.offset != 0:
        raise ConfigError(where.source, key, "a raw field, factor 1 and offset 0 (the codec writes it raw)",
                          Said(f"({conv.scale:g},{conv.offset:g})"))  # fmt: skip
    lo = 0 if sig.minimum is None else sig.minimum
    hi = top if sig.maximum is None else sig.maximum
    if lo > 0 or hi < top:
        raise ConfigError(where.source, key, f"a range covering [0, {top}], every value the codec writes there",
                          Said(f"[{lo:g}|{hi:g}]"))  # fmt: skip


def build_spec(msg: Message, where: Where, scheme: E2EScheme | None = None, fixed: dict | None = None,
                physical_name: str = "", event: bool = False) -> Spec:  # fmt: skip
    """``scheme`` None: the rig's own ICD rules, checked here; a scheme from a signal map was
    checked against its DBC where the map was read (``hil.config.signal_map``), and only such a
    message may be CAN FD or have a 29-bit id. ``where`` names the file and the message in every
    error. ``event``: a restbus's on-change message, without a cycle (``cycle_s`` inf)."""
    rig = scheme is None
    mapped_ok = not rig and (msg.length in FD_LENGTHS if msg.is_fd else msg.length == FRAME_BYTES)
    if (rig and (msg.is_extended_frame or msg.is_fd or msg.length != FRAME_BYTES)) or msg.is_multiplexed() or not (rig or mapped_ok):
        raise ConfigError(where.source, where.key(msg.name), "a classical, 11-bit, 8-byte (DLC 8), non-multiplexed frame"
                          + ("" if rig else ", or CAN FD of 8-64 bytes"),
                          Said(f"extended={msg.is_extended_frame} fd={msg.is_fd} length={msg.length}"))  # fmt: skip
    if rig:
        prefix = camel_case(msg.name)
        _check_e2e_signal(where, msg, prefix + "Counter", COUNTER_START, COUNTER_LENGTH)
        _check_e2e_signal(where, msg, prefix + "Crc", CRC_START, CRC_LENGTH)
        scheme = rig_scheme(msg, where.source)
    _check_e2e_range(where, msg, scheme.counter_signal, scheme.counter_modulo - 1)
    _check_e2e_range(where, msg, scheme.crc_signal, 0xFF)
    fixed = dict(fixed or {})
    own = {scheme.counter_signal, scheme.crc_signal, *fixed}
    values = [s for s in msg.signals if s.name not in own]
    return Spec(
        name=msg.name,
        message=msg,
        frame_id=msg.frame_id | (EFF_FLAG if msg.is_extended_frame else 0),
        data_id=scheme.data_id,
        cycle_s=math.inf if event else dbcmod.cycle_time_s(msg, where.source),
        counter_signal=scheme.counter_signal,
        crc_signal=scheme.crc_signal,
        value_names=tuple(s.name for s in values),
        table=tuple(_signal_row(where, msg, s) for s in values),
        e2e=scheme,
        rig_e2e=rig,
        fixed=tuple(fixed.items()),
        physical_name=physical_name or msg.name,
        length=msg.length,
        fd=bool(msg.is_fd),
        brs=bool(msg.is_fd) and dbcmod.bit_rate_switch(msg),
    )
