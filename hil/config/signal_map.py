"""Signal maps: the rig's logical messages and signals on another DBC (``--signal-map FILE``).

A bench brings its brake ECU supplier's DBC unchanged; a small TOML file says which of its
messages and signals carry the rig's (the names of ``dbc/aog.dbc``), which of its nodes is
which rig node, and each message's own counter and CRC. The rest of the rig keeps speaking the
logical names: the map is read once into a *logical* cantools Database (the supplier's frames,
ids, scaling and byte order, under the rig's message and signal names) and one E2E scheme per
message, which the codec then uses (``hil.bus.codec.load_codec``). Nothing is renamed per frame.

The file (every key is checked; an error is one line naming the file, the key and the value)::

    dbc = "supplier_ecu.dbc"            # relative to this file
    [nodes]                             # rig node = the DBC's node (optional, for the sender check)
    BECU = "BSCU"
    [messages.BRAKE_STATUS]             # a rig message (dbc/aog.dbc) ...
    message = "BSCU_STATUS"             # ... is this message of the DBC
    counter = { signal = "BSCU_Alive", modulo = 256 }      # or "none"
    crc = { signal = "BSCU_Crc", algorithm = "crc8_sae_j1850", data_id = 0x1310 }  # or "none"
    [messages.BRAKE_STATUS.signals]     # every rig signal of the message = the DBC's signal
    LeftBrakeTorqueApplied = "BrkTrq_L"
    ...
    [messages.BRAKE_STATUS.fixed]       # the DBC's signals the rig does not drive: sent as these
    BSCU_Reserved = 0

Decisions, and why:

- Messages the map does not list stay as the rig's DBC defines them (id, layout, counter, CRC).
  A supplier DBC describes its ECU's interface; the rig's own traffic (PLANT_STATUS, INERTIAL
  ...) has to go on beside it, and a bench engineer expects it unchanged. Their ids must not
  collide with any message of the supplier's DBC, mapped or not (both would be on one bus).
- Who receives a message is the rig's DBC's business (the plant also listens to the brake
  command, which no supplier DBC would list); who sends it must agree: a supplier message whose
  sender maps to another rig node than the rig's sender is an error.
- Ranges: the supplier's signal must carry the rig's whole range (within one resolution step),
  since the rig's nodes and tests were built on it; narrow the rig's DBC (``--dbc``) if the
  supplier's is narrower. Counts, flags and enums (factor 1, offset 0 in the rig) must stay
  integers. Units, where both DBCs give one, must agree (no unit conversion here).
- Cycle times come from the supplier's DBC and must equal the rig's: the nodes send at fixed
  rates (sensors and commands every control period, statuses every 100 ms).
- Counter: an unsigned field within one byte, modulo a multiple of 16 (16, 256). The rig's
  nodes count periods modulo 16 and pair sensors and commands by that count; a modulo-256
  counter is advanced by those steps on send and its low 4 bits read on receive, which keeps
  every step. AUTOSAR Profile 1's 0..14 counter is not supported. The sensor, command and
  brake status messages need a counter (they are paired by it); the 100 ms statuses may have none.
- CRC: "crc8_sae_j1850" (the rig's: poly 0x1D, init and xorout 0xFF, over the 2-byte data id
  low byte first, then every other byte of the frame in order: 7 of a classical frame, up to 63
  of an FD one) at any whole byte, or "none". A message without counter and CRC is supervised
  for age alone.
- CAN FD and 29-bit ids: a supplier message may be CAN FD (8 to 64 bytes, the bit-rate switch
  as its ``CANFD_BRS`` says) and may have an extended id; the rig's own messages stay classical
  11-bit frames. Frames are known by id *and* id kind (``hil.bus.codec.frame_key``), so a
  29-bit 0x101 is not the rig's 0x101. A codec with an FD message opens its buses for FD
  (``hil.bus.adapters.fd_spec``).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from cantools.database.can import Database, Message, Signal

from hil.bus import dbc as dbcmod
from hil.bus.icd_rules import CRC_ALGORITHMS, EFF_FLAG, FD_LENGTHS, FRAME_BYTES, RIG_COUNTER_MODULO, E2EScheme, id_text
from hil.bus.signals import COMMAND_MESSAGES, SENSOR_MESSAGES
from hil.config.restbus import RestbusMessage, read_restbus, rig_receivers
from hil.errors import ConfigError

# paired by their alive counter: the controller groups one period's sensors by it, the plant
# matches commands and brake status to its period by it
COUNTER_REQUIRED = (*SENSOR_MESSAGES, *COMMAND_MESSAGES, "BRAKE_STATUS")
MESSAGE_KEYS = ("message", "signals", "counter", "crc", "fixed")


@dataclass(frozen=True)
class MessageMap:
    """One rig message on one message of the supplier's DBC."""

    logical: str
    physical: str
    frame_id: int
    signals: tuple[tuple[str, str], ...]  # (rig signal, DBC signal)
    scheme: E2EScheme
    fixed: tuple[tuple[str, float], ...]  # (DBC signal, physical value sent)


@dataclass(frozen=True)
class SignalMap:
    """A read and checked map; ``database`` is the logical one the codec runs on."""

    source: Path
    dbc: Path
    nodes: tuple[tuple[str, str], ...]  # (rig node, DBC node)
    messages: tuple[MessageMap, ...]
    kept: tuple[str, ...]  # rig messages taken unchanged from the rig's DBC
    database: Database
    restbus: tuple[RestbusMessage, ...] = ()  # the rest of the ECU's bus (hil.config.restbus), sent or listed

    @property
    def schemes(self) -> dict[str, E2EScheme]:
        return {**{m.logical: m.scheme for m in self.messages}, **{r.name: r.scheme for r in self.restbus if r.sent}}

    @property
    def restbus_sent(self) -> tuple[RestbusMessage, ...]:
        return tuple(r for r in self.restbus if r.sent)

    @property
    def fixed(self) -> dict[str, dict[str, float]]:
        return {m.logical: dict(m.fixed) for m in self.messages}

    @property
    def physical_names(self) -> dict[str, str]:
        return {m.logical: m.physical for m in self.messages}


def _raw_bounds(sig: Signal) -> tuple[int, int]:
    if sig.is_signed:
        return -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    return 0, (1 << sig.length) - 1


def _span(sig: Signal) -> tuple[float, float]:
    """The physical values the signal can carry: its DBC range within what its bits hold."""
    c = sig.conversion
    raw_lo, raw_hi = _raw_bounds(sig)
    a, b = raw_lo * c.scale + c.offset, raw_hi * c.scale + c.offset
    lo, hi = min(a, b), max(a, b)
    if sig.minimum is not None:
        lo = max(lo, sig.minimum)
    if sig.maximum is not None:
        hi = min(hi, sig.maximum)
    return lo, hi


def _unit(text: str | None) -> str:
    return "".join(ch for ch in (text or "").lower() if ch not in " *.\u00b7")


def _byte_field(sig: Signal) -> tuple[int, int] | None:
    """(byte, shift of the lowest bit) if the signal lies within one byte, else None. Within a
    byte Intel and Motorola order put the same bits in the same places."""
    byte, bit = divmod(sig.start, 8)
    if sig.byte_order == "little_endian":
        return (byte, bit) if bit + sig.length <= 8 else None
    lsb = bit - sig.length + 1  # Motorola: the start bit is the most significant
    return (byte, lsb) if lsb >= 0 else None


def _layout(sig: Signal) -> str:
    order = "Intel" if sig.byte_order == "little_endian" else "Motorola"
    return f"{sig.start}|{sig.length}@{order}{'-' if sig.is_signed else '+'} ({sig.conversion.scale:g},{sig.conversion.offset:g})"


class _Reader:
    def __init__(self, path: Path, rig_db: Database):
        self.path = path
        self.src = str(path)
        self.rig = rig_db
        self.rig_names = [m.name for m in rig_db.messages]
        self.taken: dict[str, str] = {}  # DBC message -> the rig message mapped onto it

    def fail(self, key: str, expected: str, got: object) -> ConfigError:
        return ConfigError(self.src, key, expected, got)

    def only(self, key: str, table: dict, allowed) -> None:
        for k in table:
            if k not in allowed:
                where = f"{key}.{k}" if key else k
                raise self.fail(where, f"one of the keys {', '.join(allowed)}", k)

    def table(self, key: str, value, what: str) -> dict:
        if not isinstance(value, dict):
            raise self.fail(key, what, value)
        return value

    def string(self, key: str, value) -> str:
        if not isinstance(value, str) or not value.strip():
            raise self.fail(key, "a name (a non-empty string)", value)
        return value

    # ------------------------------------------------------------------ the file
    def read(self) -> SignalMap:
        if not self.path.is_file():
            raise self.fail("file", "an existing signal map (TOML)", "no such file")
        try:
            with open(self.path, "rb") as fh:
                data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise self.fail("toml", "a TOML file", str(exc)) from None
        except OSError as exc:
            raise self.fail("file", "a readable file", str(exc)) from None
        self.only("", data, ("dbc", "nodes", "messages", "restbus"))
        if "dbc" not in data:
            raise self.fail("dbc", "the path of the DBC the map refers to", "no dbc key")
        dbc_path = (self.path.parent / self.string("dbc", data["dbc"])).resolve()
        self.sup = dbcmod.load_database(dbc_path)  # a bad DBC names that file
        self.nodes = self._nodes(self.table("nodes", data.get("nodes", {}), "a table of rig node = DBC node"))
        messages = self.table("messages", data.get("messages", {}), "a table [messages.<rig message>]")
        if not messages and "restbus" not in data:
            raise self.fail("messages", "at least one [messages.<rig message>] table (or a [restbus])", "none")
        maps = [self._message(name, entry) for name, entry in messages.items()]
        kept = tuple(n for n in self.rig_names if n not in messages)
        if messages:
            self._check_ids(kept)
        else:
            self._rig_ids_taken()
        restbus = read_restbus(self, data["restbus"], self.sup, self.nodes, self.taken) if "restbus" in data else ()
        return SignalMap(self.path, dbc_path, tuple(self.nodes.items()), tuple(maps), kept, self._database(maps, restbus), restbus)

    def _nodes(self, table: dict) -> dict[str, str]:
        rig_nodes = [n.name for n in self.rig.nodes]
        sup_nodes = [n.name for n in self.sup.nodes]
        out = {}
        for rig_node, sup_node in table.items():
            key = f"nodes.{rig_node}"
            if rig_node not in rig_nodes:
                raise self.fail(key, f"a rig node ({', '.join(rig_nodes)})", rig_node)
            sup_node = self.string(key, sup_node)
            if sup_node not in sup_nodes:
                raise self.fail(key, f"a node of the DBC ({', '.join(sup_nodes) or 'none'})", sup_node)
            out[rig_node] = sup_node
        return out

    # ------------------------------------------------------------------ one message
    def _message(self, logical: str, entry) -> MessageMap:
        key = f"messages.{logical}"
        if logical not in self.rig_names:
            raise self.fail(key, f"a message of the rig's DBC ({', '.join(self.rig_names)})", logical)
        entry = self.table(key, entry, "a table with message, signals, counter and crc")
        self.only(key, entry, MESSAGE_KEYS)
        for required in ("message", "signals", "counter", "crc"):
            if required not in entry:
                raise self.fail(f"{key}.{required}", "a value (counter and crc take \"none\" where the DBC has none)", "no such key")
        rig_msg = self.rig.get_message_by_name(logical)
        phys_name = self.string(f"{key}.message", entry["message"])
        try:
            pm = self.sup.get_message_by_name(phys_name)
        except KeyError:
            names = ", ".join(m.name for m in self.sup.messages)
            raise self.fail(f"{key}.message", f"a message of the DBC ({names})", phys_name) from None
        if (pm.length not in FD_LENGTHS if pm.is_fd else pm.length != FRAME_BYTES) or pm.is_multiplexed():
            raise self.fail(f"{key}.message", "a non-multiplexed frame of 8 bytes, or CAN FD of 8, 12, 16, 20, 24, 32, 48 or 64",
                            f"{phys_name}: fd={pm.is_fd} length={pm.length} multiplexed={pm.is_multiplexed()}")  # fmt: skip
        if pm.name in self.taken:
            raise self.fail(f"{key}.message", f"a message no other rig message maps to ({self.taken[pm.name]} has it)", pm.name)
        self.taken[pm.name] = logical
        self._check_sender(key, rig_msg, pm)
        self._check_cycle(key, rig_msg, pm)
        sig_map = self._signals(key, rig_msg, pm, self.table(f"{key}.signals", entry["signals"], "a table of rig signal = DBC signal"))
        scheme = self._scheme(key, logical, pm, entry["counter"], entry["crc"])
        used = {p for _, p in sig_map} | {scheme.counter_signal, scheme.crc_signal}
        for counter_or_crc in (scheme.counter_signal, scheme.crc_signal):
            if counter_or_crc is not None and counter_or_crc in {p for _, p in sig_map}:
                raise self.fail(f"{key}.signals", "signals other than the counter and the CRC", counter_or_crc)
        fixed = self._fixed(key, pm, self.table(f"{key}.fixed", entry.get("fixed", {}), "a table of DBC signal = value"), used)
        return MessageMap(logical, pm.name, _key(pm), sig_map, scheme, fixed)

    def _check_sender(self, key: str, rig_msg: Message, pm: Message) -> None:
        back = {sup: rig for rig, sup in self.nodes.items()}
        for sender in pm.senders:
            if sender == "Vector__XXX":  # the DBC editors' "no sender"
                continue
            if sender not in back:
                raise self.fail(f"{key}.message", f"a message whose sender is mapped in [nodes] ({pm.name} is sent by {sender})",
                                pm.name)  # fmt: skip
            if back[sender] not in rig_msg.senders:
                raise self.fail(f"{key}.message", f"a message sent by the rig's {', '.join(rig_msg.senders)}",
                                f"{pm.name}, sent by {sender} = {back[sender]}")  # fmt: skip

    def _check_cycle(self, key: str, rig_msg: Message, pm: Message) -> None:
        if pm.cycle_time != rig_msg.cycle_time:
            raise self.fail(f"{key}.message", f"GenMsgCycleTime {rig_msg.cycle_time} ms, the rate the rig sends {rig_msg.name} at",
                            f"{pm.name} at {pm.cycle_time} ms")  # fmt: skip

    def _signals(self, key: str, rig_msg: Message, pm: Message, table: dict) -> tuple[tuple[str, str], ...]:
        prefix = "".join(p.capitalize() for p in rig_msg.name.split("_"))
        rig_values = [s for s in rig_msg.signals if s.name not in (prefix + "Counter", prefix + "Crc")]
        rig_names = [s.name for s in rig_values]
        sup_names = [s.name for s in pm.signals]
        out, seen = [], {}
        for logical, phys in table.items():
            skey = f"{key}.signals.{logical}"
            if logical not in rig_names:
                raise self.fail(skey, f"a signal of the rig's {rig_msg.name} ({', '.join(rig_names)})", logical)
            phys = self.string(skey, phys)
            if phys not in sup_names:
                raise self.fail(skey, f"a signal of {pm.name} in the DBC ({', '.join(sup_names)})", phys)
            if phys in seen:
                raise self.fail(skey, f"a DBC signal no other rig signal takes ({seen[phys]} has it)", phys)
            seen[phys] = logical
            self._check_signal(skey, rig_msg.get_signal_by_name(logical), pm.get_signal_by_name(phys))
            out.append((logical, phys))
        missing = [n for n in rig_names if n not in table]
        if missing:
            raise self.fail(f"{key}.signals", f"every signal of the rig's {rig_msg.name}", f"no entry for {', '.join(missing)}")
        clash = {n for n in sup_names if n not in seen} & set(rig_names)
        if clash:  # an unmapped DBC signal would be renamed onto a rig name
            raise self.fail(f"{key}.signals", "DBC signals whose names are not rig signal names unless mapped", ", ".join(sorted(clash)))
        return tuple(out)

    def _check_signal(self, skey: str, rig: Signal, sup: Signal) -> None:
        if sup.conversion.is_float:
            raise self.fail(skey, "an integer signal (the codec quantises by factor and offset)", f"{sup.name}: a float signal")
        rig_identity = rig.conversion.scale == 1 and rig.conversion.offset == 0
        if rig_identity and not (sup.conversion.scale == 1 and sup.conversion.offset == 0):
            raise self.fail(skey, f"factor 1, offset 0: the rig sends {rig.name} as a count, flag or enum", f"{sup.name}: {_layout(sup)}")
        if _unit(rig.unit) and _unit(sup.unit) and _unit(rig.unit) != _unit(sup.unit):
            raise self.fail(skey, f"the unit {rig.unit!r} (no conversion is made)", f"{sup.name} in {sup.unit!r}")
        (rlo, rhi), (slo, shi) = _span(rig), _span(sup)
        eps = max(abs(rig.conversion.scale), abs(sup.conversion.scale))
        if slo > rlo + eps or shi < rhi - eps:
            raise self.fail(skey, f"a range covering the rig's [{rlo:g}, {rhi:g}] {rig.unit or ''}".rstrip(),
                            f"{sup.name}: [{slo:g}, {shi:g}] from {_layout(sup)}")  # fmt: skip

    def _scheme(self, key: str, logical: str, pm: Message, counter, crc) -> E2EScheme:
        c_sig, modulo, c_byte, c_shift, c_mask = None, RIG_COUNTER_MODULO, 0, 0, 0
        if counter == "none":
            if logical in COUNTER_REQUIRED:
                raise self.fail(f"{key}.counter", f"a counter: the rig pairs {logical} with its period by it", "none")
        else:
            ckey = f"{key}.counter"
            counter = self.table(ckey, counter, 'a table { signal = "...", modulo = 16 } or "none"')
            self.only(ckey, counter, ("signal", "modulo"))
            sig = self._e2e_signal(f"{ckey}.signal", pm, counter.get("signal"))
            field = _byte_field(sig)
            if field is None or sig.length < 4:
                raise self.fail(f"{ckey}.signal", "a counter of 4 to 8 bits within one byte", f"{sig.name}: {_layout(sig)}")
            modulo = counter.get("modulo", 1 << sig.length)
            if (not isinstance(modulo, int) or isinstance(modulo, bool) or modulo % RIG_COUNTER_MODULO
                    or not RIG_COUNTER_MODULO <= modulo <= 1 << sig.length):  # fmt: skip
                raise self.fail(f"{ckey}.modulo", f"a multiple of 16 up to {1 << sig.length} ({sig.length} bits): "
                                "the rig counts periods modulo 16", modulo)  # fmt: skip
            c_sig, (c_byte, c_shift), c_mask = sig.name, field, (1 << sig.length) - 1
        r_sig, algorithm, r_byte, data_id = None, "none", 0, None
        if crc != "none":
            rkey = f"{key}.crc"
            crc = self.table(rkey, crc, 'a table { signal = "...", algorithm = "crc8_sae_j1850", data_id = 0x... } or "none"')
            self.only(rkey, crc, ("signal", "algorithm", "data_id"))
            algorithm = crc.get("algorithm")
            if algorithm not in CRC_ALGORITHMS or algorithm == "none":
                raise self.fail(f"{rkey}.algorithm", "crc8_sae_j1850 (or crc = \"none\" for no CRC)", algorithm)
            sig = self._e2e_signal(f"{rkey}.signal", pm, crc.get("signal"))
            field = _byte_field(sig)
            if sig.length != 8 or field is None:
                raise self.fail(f"{rkey}.signal", "an 8-bit CRC filling one byte", f"{sig.name}: {_layout(sig)}")
            if sig.name == c_sig:
                raise self.fail(f"{rkey}.signal", "another signal than the counter", sig.name)
            r_sig, r_byte = sig.name, field[0]
            data_id = crc.get("data_id")
            if data_id is None:
                try:
                    data_id = dbcmod.data_id(pm)
                except ConfigError:
                    raise self.fail(f"{rkey}.data_id", f"a data id 0..65535 (or an E2EDataId attribute on {pm.name})", None) from None
            if not isinstance(data_id, int) or isinstance(data_id, bool) or not 0 <= data_id <= 0xFFFF:
                raise self.fail(f"{rkey}.data_id", "an integer 0..65535", data_id)
            if c_sig is not None and r_byte == c_byte:
                raise self.fail(f"{rkey}.signal", "a byte of its own (the CRC covers the counter's byte)", sig.name)
        return E2EScheme(c_sig, modulo, c_byte, c_shift, c_mask, r_sig, algorithm, r_byte, data_id)

    def _e2e_signal(self, key: str, pm: Message, name) -> Signal:
        name = self.string(key, name)
        try:
            sig = pm.get_signal_by_name(name)
        except KeyError:
            raise self.fail(key, f"a signal of {pm.name} ({', '.join(s.name for s in pm.signals)})", name) from None
        if sig.is_signed or sig.conversion.scale != 1 or sig.conversion.offset != 0:
            raise self.fail(key, "an unsigned raw field (factor 1, offset 0)", f"{name}: {_layout(sig)}")
        return sig

    def _fixed(self, key: str, pm: Message, table: dict, used: set) -> tuple[tuple[str, float], ...]:
        out = []
        for name, value in table.items():
            fkey = f"{key}.fixed.{name}"
            if name not in [s.name for s in pm.signals] or name in used:
                free = ", ".join(s.name for s in pm.signals if s.name not in used) or "none"
                raise self.fail(fkey, f"a signal of {pm.name} not mapped, counter or CRC ({free})", name)
            sig = pm.get_signal_by_name(name)
            lo, hi = _span(sig)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not (math.isfinite(value) and lo <= value <= hi):
                raise self.fail(fkey, f"a number in [{lo:g}, {hi:g}]", value)
            out.append((name, value))
        for sig in pm.signals:
            if sig.name not in used and sig.name not in table:
                raise self.fail(f"{key}.fixed.{sig.name}", f"a value to send in {pm.name}'s {sig.name} (no rig signal maps to it)", "none")
        return tuple(out)

    # ------------------------------------------------------------------ the whole
    def _rig_ids_taken(self) -> None:
        """A map with a [restbus] and no [messages] (``hil run --restbus DBC:NODE`` writes one): the
        rig keeps its own ICD, and a message of the aircraft's DBC on a rig message's id is that
        rig message on the aircraft's bus, which the rig sends, so not the restbus's."""
        rig_ids = {_key(m): m.name for m in self.rig.messages}
        for m in self.sup.messages:
            if _key(m) in rig_ids:
                self.taken[m.name] = rig_ids[_key(m)]

    def _check_ids(self, kept: tuple[str, ...]) -> None:
        # mapped messages are distinct DBC messages (checked as read), so their ids differ
        sup_ids = {_key(m): m.name for m in self.sup.messages}
        for name in kept:
            fid = _key(self.rig.get_message_by_name(name))
            if fid in sup_ids:
                raise self.fail(f"messages.{name}", f"a map for {name}: kept from the rig's DBC its id {id_text(fid)} collides with the DBC's",
                                sup_ids[fid])  # fmt: skip

    def _database(self, maps: list[MessageMap], restbus=()) -> Database:
        by_logical = {m.logical: m for m in maps}
        messages = []
        for rig_msg in self.rig.messages:
            m = by_logical.get(rig_msg.name)
            messages.append(rig_msg if m is None else _logical_message(rig_msg, self.sup.get_message_by_name(m.physical), m))
        # the restbus's messages under their own names; their senders are nodes of the bus too
        rig_node = {sup: rig for rig, sup in self.nodes.items()}
        sent = [rig_receivers(self.sup.get_message_by_name(r.name), rig_node) for r in restbus if r.sent]
        senders = {r.sender for r in restbus if r.sent}
        nodes = [*self.rig.nodes, *(n for n in self.sup.nodes if n.name in senders)]
        return Database(messages=messages + sent, nodes=nodes, buses=list(self.rig.buses), strict=True,
                        dbc_specifics=self._specifics())  # fmt: skip

    def _specifics(self):
        """The attribute definitions of both DBCs (the supplier's VFrameFormat, CANFD_BRS...), so
        the logical database writes back as a DBC of the bus as it runs (``wire_dbc``)."""
        from cantools.database.can.formats.dbc import DbcSpecifics

        rig, sup = self.rig.dbc, self.sup.dbc
        definitions = dict(rig.attribute_definitions if rig else {})
        for name, definition in (sup.attribute_definitions if sup else {}).items():
            definitions.setdefault(name, definition)
        attributes = dict(rig.attributes if rig else {})
        if sup and "BaudrateCANFD" in sup.attributes:
            attributes["BaudrateCANFD"] = sup.attributes["BaudrateCANFD"]
        return DbcSpecifics(attributes=attributes, attribute_definitions=definitions)


def _logical_message(rig_msg: Message, pm: Message, m: MessageMap) -> Message:
    """The supplier's frame layout under the rig's names; receivers as the rig's DBC has them."""
    rename = {phys: logical for logical, phys in m.signals}
    receivers = sorted(rig_msg.receivers)
    signals = [
        Signal(name=rename.get(s.name, s.name), start=s.start, length=s.length, byte_order=s.byte_order,
               is_signed=s.is_signed, raw_initial=s.raw_initial, raw_invalid=s.raw_invalid, conversion=s.conversion,
               minimum=s.minimum, maximum=s.maximum, unit=s.unit, comment=s.comment, receivers=list(receivers))  # fmt: skip
        for s in pm.signals
    ]
    # the supplier's frame format goes along: FD, its bit-rate switch (CANFD_BRS in dbc_specifics), a 29-bit id
    return Message(frame_id=pm.frame_id, name=rig_msg.name, length=pm.length, signals=signals, senders=list(rig_msg.senders),
                   cycle_time=pm.cycle_time, comment=pm.comment, is_extended_frame=pm.is_extended_frame, is_fd=pm.is_fd,
                   dbc_specifics=pm.dbc, strict=True)  # fmt: skip


def _key(msg: Message) -> int:
    """The frame key of a DBC message (``hil.bus.codec.frame_key``): 29-bit ids marked."""
    return msg.frame_id | (EFF_FLAG if msg.is_extended_frame else 0)


def load_signal_map(path: str | Path, rig_db: Database) -> SignalMap:
    """Read and check a signal map against the rig's DBC ``rig_db`` and the DBC it names.
    Raises ConfigError naming the file, the key and the value."""
    return _Reader(Path(path), rig_db).read()
