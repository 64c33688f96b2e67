"""The interface control document: loading ``dbc/aog.dbc`` and reading its per-message attributes.

The DBC is the single source of truth for ids, layout, scaling, senders, receivers, cycle times
(``GenMsgCycleTime``, ms) and the E2E data id each message's CRC covers (``E2EDataId``).
"""

from __future__ import annotations

from pathlib import Path

import cantools
from cantools.database.can import Database, Message

from hil.errors import ConfigError

DEFAULT_DBC = Path(__file__).resolve().parents[2] / "dbc" / "aog.dbc"


def load_database(path: str | Path = DEFAULT_DBC) -> Database:
    """Load a DBC strictly (overlapping or out-of-frame signals are errors, not warnings).

    Raises ConfigError naming the file if it cannot be read or parsed.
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
        raise ConfigError(str(path), "dbc", "a DBC file cantools can parse", first_line) from exc
    if not db.messages:
        raise ConfigError(str(path), "dbc", "at least one message (BO_)", "none")
    return db


def cycle_time_s(message: Message) -> float:
    """The message's ``GenMsgCycleTime`` in seconds; ConfigError if it has none (not cyclic)."""
    ms = message.cycle_time
    if not ms or ms <= 0:
        raise ConfigError(message.name, "GenMsgCycleTime", "a positive cycle time in ms", ms)
    return ms / 1000.0


def data_id(message: Message) -> int:
    """The message's ``E2EDataId`` (0..65535), the first two bytes its CRC-8 covers."""
    attr = (message.dbc.attributes if message.dbc else {}).get("E2EDataId")
    value = getattr(attr, "value", None)
    if not isinstance(value, int) or not 0 <= value <= 0xFFFF:
        raise ConfigError(message.name, "E2EDataId", "an integer in 0..65535", value)
    return value
