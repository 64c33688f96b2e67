"""The one reader of the rig's TOML files (scenarios, their ``[faults]``, campaigns, signal maps).

Each reader method takes the parsed value and the key's full dotted name and returns the value
checked, or raises ``ConfigError(source, key, expected, got)``: one line that names the file,
the key, what was expected and what came, in TOML's words (``hil.errors.shown``).
"""

from __future__ import annotations

import json

import math
import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, NoReturn

from hil.errors import ConfigError, Said, shown

REQUIRED = Said("nothing (the key is required)")  # the default of a key that must be there


class Reader:
    """Typed access to one parsed TOML file; every failure names ``source``."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, expected: str, got: object, *, as_is: bool = False) -> NoReturn:
        raise ConfigError(self.source, key, expected, got if as_is else shown(got))

    def table(self, raw: Any, key: str, allowed: tuple[str, ...], header: str = "") -> dict:
        """``raw``, checked to be a table whose keys are all in ``allowed``."""
        header = header or (f"[{key}]" if key else "the top level")
        if not isinstance(raw, dict):
            self.fail(key, f"a table, written {header}", raw)
        prefix = f"{key}." if key else ""
        for k in raw:
            if k not in allowed:
                self.fail(prefix + k, f"a key of {header} (one of: {', '.join(allowed)})", Said("an unknown key"))
        return raw

    def entries(self, raw: Any, key: str) -> list[dict]:
        """``raw``, checked to be an array of tables, ``[[key]]``."""
        if not isinstance(raw, list) or not all(isinstance(e, dict) for e in raw):
            self.fail(key, f"an array of tables, written [[{key}]]", raw)
        return raw

    def number(self, table: dict, key: str, interval: str | None, default: Any = REQUIRED) -> Any:
        """The float at ``key``'s last part, inside ``interval`` written as in maths ("(5, 100]",
        None for any finite number); ``default`` where the key is absent (``REQUIRED``: it must
        be there)."""
        name = key.rsplit(".", 1)[-1]
        lo, hi, lo_open, hi_open = _interval(interval)
        if interval is None:
            expected = "a number"
        elif hi == math.inf:
            expected = f"a number {'>' if lo_open else '>='} {lo:g}"
        else:
            expected = f"a number in {interval}"
        if name not in table:
            if default is REQUIRED:
                self.fail(key, expected, REQUIRED)
            return float(default) if isinstance(default, (int, float)) else default
        value = table[name]
        # bool is a subclass of int; `true` where a number belongs is a typo, not 1.
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, expected, value)
        x = float(value)
        inside_lo = x > lo if lo_open else x >= lo
        inside_hi = x < hi if hi_open else x <= hi
        if not (math.isfinite(x) and inside_lo and inside_hi):
            self.fail(key, expected, value)
        return x

    def integer(self, table: dict, key: str, lo: int, default: int) -> int:
        name = key.rsplit(".", 1)[-1]
        if name not in table:
            return default
        v = table[name]
        if not isinstance(v, int) or isinstance(v, bool) or v < lo:
            self.fail(key, f"an integer >= {lo}", v)
        return v

    def name(self, table: dict, key: str, choices: tuple[str, ...], what: str) -> str:
        """A required string that is one of ``choices``."""
        name = key.rsplit(".", 1)[-1]
        if name not in table:
            self.fail(key, f"{what} (the key is required)", Said("nothing"))
        v = table[name]
        if not isinstance(v, str) or v not in choices:
            self.fail(key, f"{what}: one of {', '.join(choices)}", v)
        return v


BUILTIN_PREFIX = "builtin:"  # how a shipped file is named in messages: builtin:paper-0.9-0.3


def builtins(kind: str) -> list[str]:
    """Stems of the files shipped in ``hil/config/<kind>/`` ("scenarios", "campaigns"), sorted."""
    folder = resources.files("hil.config") / kind
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def read_source(name_or_path: str, kind: str, what: str) -> tuple[str, str]:
    """(source, text) of a shipped file by its stem, or of a file by its path."""
    names = builtins(kind)
    if name_or_path in names:
        return BUILTIN_PREFIX + name_or_path, (resources.files("hil.config") / kind / f"{name_or_path}.toml").read_text("utf-8")
    try:
        return name_or_path, Path(name_or_path).read_bytes().decode("utf-8")
    except OSError as e:
        expected = f"a path to a .toml file or a builtin {what} ({', '.join(names)})"
        reason = (e.strerror or type(e).__name__).lower()
        raise ConfigError(name_or_path, "file", expected, Said(f"no readable file ({reason})")) from None
    except UnicodeDecodeError as e:
        raise ConfigError(name_or_path, "file", "UTF-8 text", Said(f"byte {e.start} not UTF-8")) from None


def parse_toml(source: str, text: str) -> dict:
    """``text`` parsed; a syntax error is one line that names the line and shows what stands there."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise _syntax_error(source, text, e) from None


def _syntax_error(source: str, text: str, e: tomllib.TOMLDecodeError) -> ConfigError:
    # tomllib puts the position at the end of its message; moving it into the key slot and the
    # offending line into "got" keeps the message on one line and shows what to fix.
    msg = str(e)
    where = re.search(r"\(at line (\d+), column (\d+)\)$", msg)
    if where is None:  # "(at end of document)"
        reason = msg.rsplit(" (at ", 1)[0]
        return ConfigError(source, "end of file", f"valid TOML ({reason})", Said("the end of the file"))
    line, column = int(where.group(1)), int(where.group(2))
    reason = msg[: where.start()].strip()
    lines = text.splitlines()
    got = lines[line - 1].strip() if line <= len(lines) else Said("the end of the file")
    return ConfigError(source, f"line {line}", f"valid TOML ({reason}, column {column})", got)


def _interval(text: str | None) -> tuple[float, float, bool, bool]:
    if text is None:
        return -math.inf, math.inf, True, True
    m = re.fullmatch(r"([\[(])\s*([^,]+),\s*([^\])]+)([\])])", text)
    assert m is not None, text
    return float(m.group(2)), float(m.group(3)), m.group(1) == "(", m.group(4) == ")"


def with_dotted(data: dict, dotted: dict) -> dict:
    """``data`` (a parsed TOML document, changed in place and returned) with each dotted key
    (``"sim.max_time_s"``) set, as a campaign's ``set`` names them."""
    for key, value in dotted.items():
        *tables, name = key.split(".")
        table = data
        for t in tables:
            table = table.setdefault(t, {})
        table[name] = value
    return data


def dump_toml(data: dict, prefix: str = "") -> str:
    """A TOML document of plain tables, strings, numbers, booleans and arrays (what the rig's
    own files hold), so a scenario varied in code is a file every process reads the same."""

    def key(k: str) -> str:
        return k if k and all(c.isalnum() or c in "_-" for c in k) else json.dumps(k)

    def value(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):  # a table inside an array ([[faults.message]]): inline
            return "{ " + ", ".join(f"{key(k)} = {value(x)}" for k, x in v.items()) + " }"
        return json.dumps(v) if isinstance(v, str) else repr(v)

    lines = [f"{key(k)} = {value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"\n[{prefix}{k}]\n{dump_toml(v, f'{prefix}{k}.')}".rstrip("\n"))
    return "\n".join(lines) + "\n"
