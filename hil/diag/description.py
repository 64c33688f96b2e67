"""The diagnostic description (``dbc/aog_diag.toml``): the UDS server's addressing, timing,
data identifiers and DTCs, read and checked once. Light (no bus, no numpy): ``hil diag``, the
brake-ECU node and the docs' tables read it.

A DTC's code is written as SAE J2012 prints it (``C1012``) and goes on the wire as UDS's three
bytes (ISO 14229-1 D.1): the letter in the two top bits (P 0, C 1, B 2, U 3), the four digits in
the next 14, and a failure-type byte, 0 here.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from hil.config.reader import Reader, parse_toml
from hil.errors import ConfigError

_LETTERS = "PCBU"
_CODE = re.compile(r"^([PCBU])([0-3])([0-9A-F]{3})$")
_TOP = ("transport", "timing", "ecu", "did", "dtc")
_TRANSPORT = ("request_id", "response_id", "functional_id", "padding", "stmin_ms", "blocksize")
_TIMING = ("p2_ms", "p2_star_ms", "s3_ms")
_ECU = ("part_number", "software_version", "clear_time_ms")
_DID = ("id", "name", "what")
_DTC = ("code", "name", "sets", "debounce_ms", "heals")


@dataclass(frozen=True)
class Did:
    id: int
    name: str
    what: str


@dataclass(frozen=True)
class DtcDef:
    code: str  # C1012
    name: str
    sets: str
    debounce_s: float
    heals: str

    @property
    def number(self) -> int:
        """The three bytes on the wire, as one number."""
        return dtc_number(self.code)


@dataclass(frozen=True)
class Description:
    source: str
    request_id: int
    response_id: int
    functional_id: int
    padding: int
    stmin_ms: int
    blocksize: int
    p2_s: float
    p2_star_s: float
    s3_s: float
    part_number: str
    software_version: str
    clear_time_s: float
    dids: tuple[Did, ...]
    dtcs: tuple[DtcDef, ...]

    def dtc(self, code: str) -> DtcDef:
        for d in self.dtcs:
            if d.code == code:
                return d
        raise KeyError(code)

    def did(self, name: str) -> Did:
        for d in self.dids:
            if d.name == name:
                return d
        raise KeyError(name)


def dtc_number(code: str) -> int:
    m = _CODE.match(code)
    if m is None:
        raise ValueError(f"a DTC code as J2012 writes it (P, C, B or U, then 0-3, then three hex digits), got {code!r}")
    letter, first, rest = m.groups()
    return ((_LETTERS.index(letter) << 14 | int(first) << 12 | int(rest, 16)) << 8) & 0xFFFFFF


def dtc_code(number: int) -> str:
    """``C1012`` from the three bytes (the failure-type byte is dropped: it is 0 here)."""
    two = number >> 8
    return f"{_LETTERS[two >> 14]}{(two >> 12) & 3}{two & 0xFFF:03X}"


def default_path() -> Path:
    from hil.bus.dbc import shipped

    return shipped("aog_diag.toml")


def load_description(path: str | Path | None = None) -> Description:
    """Read and check a description; ConfigError (one line: file, key, value) if it is not one."""
    path = Path(path) if path is not None else default_path()
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(str(path), "", "a readable diagnostic description (TOML)", exc.strerror or str(exc)) from None
    return parse_description(parse_toml(str(path), text), str(path))


def parse_description(data: dict, source: str) -> Description:
    r = Reader(source)
    top = r.table(data, "", _TOP)
    tr = r.table(top.get("transport", {}), "transport", _TRANSPORT)
    tm = r.table(top.get("timing", {}), "timing", _TIMING)
    ecu = r.table(top.get("ecu", {}), "ecu", _ECU)
    ids = {k: _can_id(r, tr, f"transport.{k}") for k in ("request_id", "response_id", "functional_id")}
    if len(set(ids.values())) != 3:
        r.fail("transport", "three different ids for request, response and functional", ids)
    dids = tuple(_did(r, e, f"did[{i}]") for i, e in enumerate(r.entries(top.get("did", []), "did")))
    dtcs = tuple(_dtc(r, e, f"dtc[{i}]") for i, e in enumerate(r.entries(top.get("dtc", []), "dtc")))
    for what, names in (("did", [d.name for d in dids] + [str(d.id) for d in dids]), ("dtc", [d.code for d in dtcs])):
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            r.fail(what, f"each {what} once", dup)
    padding = r.integer(tr, "transport.padding", 0, 0xCC)
    if padding > 0xFF:
        r.fail("transport.padding", "a byte, 0-255", padding)
    return Description(
        source=source, **ids, padding=padding,
        stmin_ms=min(r.integer(tr, "transport.stmin_ms", 0, 0), 127), blocksize=min(r.integer(tr, "transport.blocksize", 0, 0), 255),
        p2_s=r.number(tm, "timing.p2_ms", "(0, 5000]", 50.0) / 1e3, p2_star_s=r.number(tm, "timing.p2_star_ms", "(0, 60000]", 5000.0) / 1e3,
        s3_s=r.number(tm, "timing.s3_ms", "(0, 600000]", 5000.0) / 1e3,
        part_number=_text(r, ecu, "ecu.part_number"), software_version=_text(r, ecu, "ecu.software_version"),
        clear_time_s=r.number(ecu, "ecu.clear_time_ms", "[0, 60000]", 0.0) / 1e3, dids=dids, dtcs=dtcs,
    )  # fmt: skip


def _can_id(r: Reader, t: dict, key: str) -> int:
    name = key.rsplit(".", 1)[-1]
    v = t.get(name)
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 0x7FF:
        r.fail(key, "an 11-bit CAN id, 0x000-0x7FF", v)
    return v


def _text(r: Reader, t: dict, key: str) -> str:
    v = t.get(key.rsplit(".", 1)[-1])
    if not isinstance(v, str) or not v or not v.isascii():
        r.fail(key, "a non-empty ASCII string", v)
    return v


def _did(r: Reader, e: dict, key: str) -> Did:
    r.table(e, key, _DID, header=f"[[{key.split('[')[0]}]]")
    v = e.get("id")
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 0xFFFF:
        r.fail(f"{key}.id", "a 16-bit data identifier, 0x0000-0xFFFF", v)
    return Did(v, _text(r, e, f"{key}.name"), str(e.get("what", "")))


def _dtc(r: Reader, e: dict, key: str) -> DtcDef:
    r.table(e, key, _DTC, header=f"[[{key.split('[')[0]}]]")
    code = e.get("code")
    try:
        dtc_number(code if isinstance(code, str) else "")
    except ValueError as exc:
        r.fail(f"{key}.code", str(exc).split(", got")[0], code)
    return DtcDef(code, _text(r, e, f"{key}.name"), str(e.get("sets", "")), r.number(e, f"{key}.debounce_ms", "[0, 60000]") / 1e3,
                  str(e.get("heals", "")))  # fmt: skip
