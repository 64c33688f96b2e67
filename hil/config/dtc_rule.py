"""DTC predicates of a test spec (a check's ``dtc``): what the brake ECU's DTC memory must hold at
the end of a bus run, read over UDS through ``hil diag``'s tester (``hil.diag.client``) before
the ECU is stopped, whether it is the rig's emulated ECU or one on the bus apart.

    dtc = ["no dtc confirmed"]
    dtc = ["dtc C1012 confirmed within 300 ms of BRAKE_TORQUE_CMD stopping",
           "no dtc confirmed but C1012",
           "dtc cleared stays cleared"]

``dtc CODE confirmed``: its confirmedDTC bit is set; ``within N ms|s of TRIGGER`` (TRIGGER as a
reaction's: ``MESSAGE stopping`` or ``MESSAGE.Signal OP VALUE``, hil.config.reaction) also
times its confirmation, its snapshot's time on the ECU's clock, from the trigger on the bus.
``no dtc confirmed [but CODE, ...]``: no other DTC is. ``dtc cleared stays cleared``: after the
read, ClearDiagnosticInformation, then a second read finds no DTC with anything to say. Codes are
checked against the diagnostic description when the spec is read.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from hil.config.reaction import _COND, NUMBER, Condition, _condition
from hil.errors import ConfigError

_CODE = r"[PCBU][0-3][0-9A-F]{3}"
_NONE = re.compile(rf"^\s*no\s+dtc\s+confirmed(?:\s+but\s+(?P<but>{_CODE}(?:\s*,\s*{_CODE})*))?\s*$")
_CONFIRMED = re.compile(rf"^\s*dtc\s+(?P<code>{_CODE})\s+confirmed(?:\s+within\s+(?P<limit>{NUMBER})\s*(?P<unit>ms|s)\s+of\s+"
                        + _COND.format(p="t", n=NUMBER) + r")?\s*$")  # fmt: skip
_CLEARED = re.compile(r"^\s*dtc\s+cleared\s+stays\s+cleared\s*$")
EXPECTED = ("'no dtc confirmed [but CODE, ...]', 'dtc CODE confirmed [within N ms of TRIGGER]' or 'dtc cleared stays cleared' "
            "(CODE as C1012; TRIGGER 'MESSAGE stopping' or 'MESSAGE.Signal OP VALUE')")  # fmt: skip


@dataclass(frozen=True)
class DtcRule:
    text: str
    kind: str  # "none", "confirmed" or "cleared"
    codes: tuple[str, ...] = ()  # confirmed: the DTC; none: those allowed
    trigger: Condition | None = None
    limit_s: float | None = None
    unit: str = ""

    @property
    def scale(self) -> float:
        return 1e3 if self.unit == "ms" else 1.0


def parse_dtc_rule(text, source: str, key: str, codec, known: tuple[str, ...]) -> DtcRule:
    """One ``dtc`` entry; its codes among ``known`` (the description's), its trigger's names the DBC's."""
    if not isinstance(text, str):
        raise ConfigError(source, key, EXPECTED, text)
    if _CLEARED.match(text):
        return DtcRule(text.strip(), "cleared")
    if m := _NONE.match(text):
        codes = tuple(c.strip() for c in (m["but"] or "").split(",") if c.strip())
        _known(codes, source, key, known)
        return DtcRule(text.strip(), "none", codes)
    m = _CONFIRMED.match(text)
    if m is None:
        raise ConfigError(source, key, EXPECTED, text)
    _known((m["code"],), source, key, known)
    if m["limit"] is None:
        return DtcRule(text.strip(), "confirmed", (m["code"],))
    limit = float(m["limit"])
    if limit <= 0:
        raise ConfigError(source, key, "a positive time limit", m["limit"])
    trigger = _condition(m, "t", source, key, codec)
    return DtcRule(text.strip(), "confirmed", (m["code"],), trigger, limit / (1e3 if m["unit"] == "ms" else 1.0), m["unit"])


def _known(codes, source: str, key: str, known: tuple[str, ...]) -> None:
    for c in codes:
        if c not in known:
            raise ConfigError(source, key, f"a DTC of the diagnostic description ({', '.join(known)})", c)
