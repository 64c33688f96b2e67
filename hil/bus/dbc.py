"""The interface control document: loading ``dbc/aog.dbc`` and reading its per-message attributes.

The DBC is the single source of truth for ids, layout, scaling, senders, receivers, cycle times
(``GenMsgCycleTime``, ms) and the E2E data id each message's CRC covers (``E2EDataId``).
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

import cantools
from cantools.database.can import Database, Message

from hil.errors import ConfigError


def shipped(name: str) -> Path:
    """The path of a file the package ``dbc`` ships (``"aog.dbc"``, ``"examples/supplier_ecu.toml"``).

    Found through the import system, not this file's place: a checkout (editable install) and a
    wheel's site-packages lay the files out differently. ``os.fspath`` insists on a real file:
    cantools and the signal maps' relative ``dbc`` key need one (a zipped install would fail here).
    """
    return Path(os.fspath(resources.files("dbc").joinpath(*name.split("/"))))


DEFAULT_DBC = shipped("aog.dbc")


def load_database(path: str | Path = DEFAULT_DBC) -> Database:
    """Load a DBC strictly (overlapping or out-of-frame signals are errors, not warnings).

    Raises ConfigError naming the file if it cannot be read or parsed; a signal that does not
    fit its message (a DLC too short for the layout) names the message, the signal and both.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(str(path), "file", "an existing DBC file", "no such file")
    try:
        # The format is forced: guessing from the suffix would let a .txt or .arxml slip through
        # another parser and fail later with a less useful message.
        db = cantools.database.load_file(path, database_format="dbc", strict=True)
    except Exception as exc:  # cantools raises ParseError, UnicodeDecodeError, plain Errors...
        first_line = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise _does_not_fit(path) or ConfigError(str(path), "dbc", "a DBC file cantools can parse", first_line) from exc
    if not db.messages:
        raise ConfigError(str(path), "dbc", "at least one message (BO_)", "none")
    return db


def _does_not_fit(path: Path) -> ConfigError | None:
    """After a strict load failed: the first signal outside its message's DLC, from a lax load
    (cantools' strict text names both but not the length, which is what is usually wrong)."""
    try:
        lax = cantools.database.load_file(path, database_format="dbc", strict=False)
    except Exception:  # noqa: BLE001 - not a layout problem; the caller reports cantools' text
        return None
    for msg in lax.messages:
        for sig in msg.signals:
            bits = _bit_span(sig)
            if bits[0] < 0 or bits[1] >= 8 * msg.length:
                return ConfigError(str(path), f"{msg.name}: {sig.name}",
                                   f"a signal within the message's {msg.length} bytes (DLC {msg.length}; the rig's frames are 8)",
                                   f"bits {bits[0]}..{bits[1]}")  # fmt: skip
    return None


def _bit_span(sig) -> tuple[int, int]:
    """Lowest and highest bit (Intel numbering, bit 0 = byte 0's LSB) a signal occupies."""
    if sig.byte_order == "little_endian":
        return sig.start, sig.start + sig.length - 1
    # Motorola: start is the MSB; walk down through the bytes
    bits, pos = [], sig.start
    for _ in range(sig.length):
        bits.append(pos)
        pos = pos - 1 if pos % 8 else pos + 15
    return min(bits), max(bits)


def cycle_time_s(message: Message, source: str = "DBC") -> float:
    """The message's ``GenMsgCycleTime`` in seconds; ConfigError naming ``source`` (the DBC
    file) and the message if it has none (not cyclic) or a non-positive one."""
    ms = message.cycle_time
    if not isinstance(ms, (int, float)) or isinstance(ms, bool) or not 0 < ms < float("inf"):
        raise ConfigError(source, f"{message.name}: GenMsgCycleTime", "a positive cycle time in ms", ms)
    return ms / 1000.0


def data_id(message: Message, source: str = "DBC") -> int:
    """The message's ``E2EDataId`` (0..65535), the first two bytes its CRC-8 covers;
    ConfigError naming ``source`` and the message if it is missing or out of range."""
    attr = (message.dbc.attributes if message.dbc else {}).get("E2EDataId")
    value = getattr(attr, "value", None)
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= 0xFFFF:
        raise ConfigError(source, f"{message.name}: E2EDataId", "an integer in 0..65535", value)
    return value


def bit_rate_switch(message: Message) -> bool:
    """A CAN FD message's ``CANFD_BRS`` (Vector's attribute; its definition's default where the
    message sets none; 1 where the DBC defines neither, as Vector's templates do)."""
    dbc = message.dbc
    attr = (dbc.attributes if dbc else {}).get("CANFD_BRS")
    value = getattr(attr, "value", None)
    if value is None:
        definition = getattr(attr, "definition", None)
        value = getattr(definition, "default_value", 1)
    return str(value).strip('"') not in ("0", "False", "false")
