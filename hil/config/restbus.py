"""The restbus: the rest of the aircraft's bus around the ECU under test, from the supplier's DBC.

A real brake ECU hears more than the rig's commands and wheel speeds: weight on wheels from the
landing-gear computer, air data from the ADIRU, the crew's autobrake selection... A signal map's
``[restbus]`` table has the rig send every message of the supplier's DBC that the ECU under test
receives (the DBC's receivers name it) and that no rig message is mapped onto, each at its
``GenMsgCycleTime`` with its ``GenSigStartValue``s, its counter and CRC where the table says how.
The emulated brake ECU behind the map needs every message it sends: one invalid (missing, CRC,
counter) or off its ``expect`` for longer than the DTC's debounce puts it in its degraded mode
(``hil.diag.ecu``, ``plant.ecu_model``)::

    [restbus]
    ecu = "BSCU"                        # the ECU under test (default: nodes.BECU of the map)
    [restbus.messages.LGCIU_WOW]        # optional per message: its E2E and values
    counter = { signal = "LG_Alive", modulo = 16 }                          # default "none"
    crc = { signal = "LG_Crc", algorithm = "crc8_sae_j1850", data_id = 0x12C0 }  # default "none"
    values = { WOW_Nose = 1 }           # physical values over the DBC's start values
    expect = { WOW_Left = 1 }           # what the emulated ECU needs of it besides its validity

Send types (``GenMsgSendType``, Cyclic where the DBC gives none): Cyclic messages go at their
cycle time. OnChange messages go once when the restbus starts (the sender's state at power-up)
and again whenever their values change, which on the rig is a ``[[faults.restbus]]`` value or
bias taking effect (``hil.nodes.restbus_node``); receivers supervise their counter and CRC, not
their age. The others (OnRequest, OnWrite...) are listed, with their send type, and not sent:
nobody on the rig asks for them. An entry for a message that is not the ECU's, or that a rig
message is mapped onto, is an error naming the key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cantools.database.can import Message, Signal

from hil.bus.icd_rules import E2EScheme

CYCLIC = "Cyclic"
ON_CHANGE = "OnChange"
RESTBUS_KEYS = ("ecu", "messages")
ENTRY_KEYS = ("counter", "crc", "values", "expect")


@dataclass(frozen=True)
class RestbusMessage:
    """One message the restbus sends: the supplier's, by its own name (also its logical name)."""

    name: str
    sender: str  # the supplier DBC's node that would send it on the aircraft
    send_type: str  # Cyclic or OnChange are sent; any other is listed and never sent
    cycle_s: float  # Cyclic: the period; otherwise inf
    scheme: E2EScheme
    values: tuple[tuple[str, float], ...]  # every value signal (not counter, not CRC) and what it sends
    expect: tuple[tuple[str, float], ...] = ()  # values the emulated ECU needs it to carry (else degraded)

    @property
    def sent(self) -> bool:
        return self.send_type in (CYCLIC, ON_CHANGE)

    @property
    def cyclic(self) -> bool:
        return self.send_type == CYCLIC


def _start_value(sig: Signal) -> float:
    """A signal's GenSigStartValue (raw, as the DBC keeps it) in physical units; raw 0 without one."""
    raw = sig.raw_initial if isinstance(sig.raw_initial, (int, float)) else 0
    return raw * sig.conversion.scale + sig.conversion.offset


def _span(sig: Signal) -> tuple[float, float]:
    lo = -math.inf if sig.minimum is None else sig.minimum
    hi = math.inf if sig.maximum is None else sig.maximum
    return lo, hi


def read_restbus(reader, raw, sup_db, nodes: dict[str, str], taken: dict[str, str]) -> tuple[RestbusMessage, ...]:
    """The ``[restbus]`` table of a signal map (``reader``: the map's reader, for its one-line
    errors and its counter and CRC rules); ``taken``: the DBC's messages rig messages are mapped onto."""
    t = reader.table("restbus", raw, "a table [restbus]")
    reader.only("restbus", t, RESTBUS_KEYS)
    ecu = reader.string("restbus.ecu", t.get("ecu", nodes.get("BECU", "")))
    if ecu not in [n.name for n in sup_db.nodes]:
        raise reader.fail("restbus.ecu", f"a node of the DBC ({', '.join(n.name for n in sup_db.nodes)})", ecu)
    entries = reader.table("restbus.messages", t.get("messages", {}), "a table [restbus.messages.<DBC message>]")
    chosen = [m for m in sup_db.messages if ecu in m.receivers and m.name not in taken and ecu not in m.senders]
    names = [m.name for m in chosen]
    for name in entries:
        if name not in names:
            why = f"mapped from {taken[name]}" if name in taken else "not one the ECU receives"
            raise reader.fail(f"restbus.messages.{name}", f"a message the restbus sends ({', '.join(names) or 'none'})", f"{name}: {why}")
    return tuple(_message(reader, m, entries.get(m.name, {})) for m in chosen)


def _message(reader, pm: Message, entry) -> RestbusMessage:
    key = f"restbus.messages.{pm.name}"
    entry = reader.table(key, entry, "a table with counter, crc and values")
    reader.only(key, entry, ENTRY_KEYS)
    send_type = pm.send_type or CYCLIC
    cycle_s = math.inf
    if send_type == CYCLIC:
        if not isinstance(pm.cycle_time, (int, float)) or pm.cycle_time <= 0:
            raise reader.fail(key, f"a GenMsgCycleTime for {pm.name} in the DBC (a cyclic message the ECU receives)", pm.cycle_time)
        cycle_s = pm.cycle_time / 1000.0
    scheme = reader._scheme(key, pm.name, pm, entry.get("counter", "none"), entry.get("crc", "none"))
    own = {scheme.counter_signal, scheme.crc_signal}
    values = {s.name: _start_value(s) for s in pm.signals if s.name not in own}
    given = reader.table(f"{key}.values", entry.get("values", {}), "a table of DBC signal = value")
    for name, value in given.items():
        if name not in values:
            raise reader.fail(f"{key}.values.{name}", f"a value signal of {pm.name} ({', '.join(values) or 'none'})", name)
        values[name] = value
    for name, value in values.items():
        lo, hi = _span(pm.get_signal_by_name(name))
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not (math.isfinite(value) and lo <= value <= hi):
            where = f"{key}.values.{name}" if name in given else f"{key}.values.{name} (its GenSigStartValue)"
            raise reader.fail(where, f"a number in [{lo:g}, {hi:g}]", value)
    expect = reader.table(f"{key}.expect", entry.get("expect", {}), "a table of DBC signal = value")
    for name, value in expect.items():
        if name not in values or not isinstance(value, (int, float)) or isinstance(value, bool):
            raise reader.fail(f"{key}.expect.{name}", f"a number for a value signal of {pm.name} ({', '.join(values)})",
                              value if name in values else name)  # fmt: skip
    return RestbusMessage(pm.name, pm.senders[0] if pm.senders else "", send_type, cycle_s, scheme, tuple(values.items()),
                          tuple(expect.items()))  # fmt: skip


def rig_receivers(pm: Message, rig_node: dict[str, str]) -> Message:
    """A restbus message as the supplier's DBC has it, its receivers under the rig's node names
    where the map names them (the BSCU is the rig's BECU), so the rig's nodes take it."""
    signals = [
        Signal(name=s.name, start=s.start, length=s.length, byte_order=s.byte_order, is_signed=s.is_signed,
               raw_initial=s.raw_initial, raw_invalid=s.raw_invalid, conversion=s.conversion, minimum=s.minimum,
               maximum=s.maximum, unit=s.unit, comment=s.comment, receivers=[rig_node.get(r, r) for r in s.receivers])  # fmt: skip
        for s in pm.signals
    ]
    return Message(frame_id=pm.frame_id, name=pm.name, length=pm.length, signals=signals, senders=list(pm.senders),
                   cycle_time=pm.cycle_time, comment=pm.comment, is_extended_frame=pm.is_extended_frame, is_fd=pm.is_fd,
                   dbc_specifics=pm.dbc, strict=True)  # fmt: skip
