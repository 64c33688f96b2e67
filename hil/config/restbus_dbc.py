"""``hil run --restbus DBC[:NODE]``: the rest of the aircraft's bus from an aircraft DBC, without a
signal map. The rig keeps its own ICD (``dbc/aog.dbc``) and sends every message of DBC that NODE,
the ECU under test, receives and that no rig node sends, as a signal map's ``[restbus]`` does
(``hil.config.restbus``). It is one: the run writes ``restbus_map.toml`` into its folder, a map
with a ``[restbus]`` and no ``[messages]``, which every node, ``hil check --signal-map`` and
``hil export`` then read like any other. A message of DBC on a rig message's id is that rig
message on the aircraft's bus: the rig sends it, the restbus does not. Without a map to say
where, the messages go without counter or CRC (a signal that is one carries its start value);
for those, write the map out and give each message its entry.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from hil.errors import ConfigError

SWITCHES = ("on", "off")
DEFAULT_NODE = "BECU"  # the rig's own name for the brake ECU, where the aircraft's DBC uses it too


def parse_restbus(text: str) -> tuple[Path, str | None] | None:
    """``--restbus``'s value: None for on/off, else (DBC, NODE or None). NODE follows the last
    colon where what follows is a DBC node's name (a path may hold colons too)."""
    if text in SWITCHES:
        return None
    path, colon, node = text.rpartition(":")
    if colon and re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", node) and path:
        return Path(path), node
    return Path(text), None


def map_text(dbc: Path, node: str | None) -> str:
    """The signal map of ``--restbus DBC[:NODE]``: DBC's node NODE is the rig's brake ECU."""
    from hil.bus import dbc as dbcmod

    where = f"--restbus {dbc}{':' + node if node else ''}"
    if not dbc.is_file():
        raise ConfigError("--restbus", "DBC", "an existing DBC file (DBC or DBC:NODE)", str(dbc))
    db = dbcmod.load_database(dbc)  # a bad DBC names its file
    names = [n.name for n in db.nodes]
    ecu = node or (DEFAULT_NODE if DEFAULT_NODE in names else None)
    if ecu not in names:
        raise ConfigError(where, "NODE", f"the ECU under test among the DBC's nodes ({', '.join(names) or 'none'}), as DBC:NODE",
                          node or "none given")  # fmt: skip
    return "\n".join([
        f"# written by hil run {where}: the rig's own messages (dbc/aog.dbc) and, from the DBC, the rest",
        f"# of the aircraft's bus that {ecu} receives (docs/bench.md, the restbus)",
        f"dbc = {json.dumps(str(dbc.resolve()))}",
        "",
        "[nodes]",
        f"BECU = {json.dumps(ecu)}",
        "",
        "[restbus]",
        f"ecu = {json.dumps(ecu)}",
        "",
    ])  # fmt: skip


def write_map(text: str, folder: Path) -> Path:
    from hil.artefacts.folder import RESTBUS_MAP, write_text

    return write_text(text, Path(folder) / RESTBUS_MAP)
