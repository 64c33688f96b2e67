"""Reaction predicates of a test spec (a check's ``react``): how soon one frame follows an event,
judged on the run's bus.log, so the time is what the bus saw, not what a node says of itself.

    react = ["CTRL_STATUS.Mode == SAFE within 60 ms of WHEEL_SPEEDS stopping",
             "PLANT_STATUS.CommandTimeout != NONE within 80 ms of CTRL_STATUS stopping",
             "BRAKE_STATUS.Fault == CMD_TIMEOUT within 100 ms of PLANT_STATUS.CommandTimeout != NONE"]

``RESPONSE within N ms|s of TRIGGER``. RESPONSE is ``MESSAGE.Signal OP VALUE``: the first sound
frame (CRC, counter, decode) after the trigger that meets it ends the reaction. TRIGGER is either
``MESSAGE stopping`` (its last sound frame, if the bus went on for three of its cycles after it)
or ``MESSAGE.Signal OP VALUE`` (the first sound frame that meets it). VALUE is a number or a
name from the DBC's value table of that signal (``SAFE``). Names are checked against the DBC
when the spec is read, so a misspelt message is an error before anything runs.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from hil.errors import ConfigError

NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"  # a spec's numbers (hil.config.spec too)
_COND = r"(?P<{p}m>[A-Z][A-Z0-9_]*)(?:\.(?P<{p}s>\w+)\s*(?P<{p}op><=|>=|==|!=|<|>)\s*(?P<{p}v>{n}|\w+)|\s+(?P<{p}stop>stopping))"
_REACT = re.compile(r"^\s*" + _COND.format(p="r", n=NUMBER) + rf"\s+within\s+(?P<limit>{NUMBER})\s*(?P<unit>ms|s)\s+of\s+"
                    + _COND.format(p="t", n=NUMBER) + r"\s*$")  # fmt: skip
EXPECTED = "'MESSAGE.Signal OP VALUE within N ms of TRIGGER', TRIGGER 'MESSAGE stopping' or 'MESSAGE.Signal OP VALUE'"


@dataclass(frozen=True)
class Condition:
    message: str
    signal: str = ""  # "": the message stopping
    op: str = ""
    value: float = 0.0
    text: str = ""

    @property
    def stopping(self) -> bool:
        return not self.signal


@dataclass(frozen=True)
class Reaction:
    text: str
    response: Condition
    trigger: Condition
    limit_s: float
    unit: str  # "ms" or "s", as the spec wrote it: the unit its verdict is shown in

    @property
    def scale(self) -> float:
        return 1e3 if self.unit == "ms" else 1.0


def parse_reaction(text, source: str, key: str, codec) -> Reaction:
    """One ``react`` entry, its names checked against ``codec``'s DBC."""
    m = _REACT.match(text) if isinstance(text, str) else None
    if m is None:
        raise ConfigError(source, key, EXPECTED, text)
    response, trigger = (_condition(m, p, source, key, codec) for p in ("r", "t"))
    if response.stopping:
        raise ConfigError(source, key, "a response 'MESSAGE.Signal OP VALUE' (a frame that comes, not one that stops)", text)
    limit = float(m["limit"])
    if limit <= 0:
        raise ConfigError(source, key, "a positive time limit", m["limit"])
    return Reaction(text.strip(), response, trigger, limit / (1e3 if m["unit"] == "ms" else 1.0), m["unit"])


def _condition(m, p: str, source: str, key: str, codec) -> Condition:
    message, signal = m[f"{p}m"], m[f"{p}s"]
    if message not in codec.message_names():
        raise ConfigError(source, key, f"a message of the DBC ({', '.join(codec.message_names())})", message)
    if m[f"{p}stop"]:
        return Condition(message, text=f"{message} stopping")
    if signal not in codec.signal_names(message):
        raise ConfigError(source, key, f"a signal of {message} ({', '.join(codec.signal_names(message))})", signal)
    raw = m[f"{p}v"]
    names = codec.value_choices(message, signal)
    if re.fullmatch(NUMBER, raw):
        value = float(raw)
    elif raw in names:
        value = float(names[raw])
    else:
        said = f"({', '.join(names)})" if names else "(it has none)"
        raise ConfigError(source, key, f"a number or a value name of {message}.{signal} {said}", raw)
    return Condition(message, signal, m[f"{p}op"], value, f"{message}.{signal} {m[f'{p}op']} {raw}")
