"""The diagnostic description as the docs' tables: ``python -m hil.diag.describe [DOC.md]``
prints them, or writes them into DOC.md between its ``<!-- diag:begin -->`` and
``<!-- diag:end -->`` lines (docs/ecu.md's are made so, never by hand)."""

from __future__ import annotations

import re
import sys
from pathlib import Path

from hil.artefacts.tables import markdown_table
from hil.diag.description import Description, load_description
from hil.diag.server import SNAPSHOT_DIDS

BEGIN = "<!-- diag:begin (python -m hil.diag.describe docs/ecu.md) -->"
END = "<!-- diag:end -->"


def tables(d: Description) -> str:
    link = markdown_table(["what", "value"], [
        ["request id (tester to ECU, physical)", f"`{d.request_id:#05x}`"], ["response id (ECU to tester)", f"`{d.response_id:#05x}`"],
        ["functional id (tester to every ECU)", f"`{d.functional_id:#05x}`"],
        ["addressing, frames", f"11-bit normal addressing, classical CAN, 8 bytes padded with `{d.padding:#04x}`"],
        ["the ECU's flow control", f"STmin {d.stmin_ms} ms, block size {d.blocksize}"],
        ["P2 / P2* / S3", f"{d.p2_s * 1e3:g} ms / {d.p2_star_s * 1e3:g} ms / {d.s3_s * 1e3:g} ms"],
        ["ClearDiagnosticInformation takes", f"{d.clear_time_s * 1e3:g} ms (answered 0x78 first where that is over P2)"],
    ])  # fmt: skip
    dtcs = markdown_table(["DTC", "on the wire", "name", "what sets it", "debounce", "what heals it"],
                          [[f"`{t.code}`", f"`{t.number:06X}`", t.name, t.sets, f"{t.debounce_s * 1e3:g} ms", t.heals] for t in d.dtcs])  # fmt: skip
    dids = markdown_table(["DID", "name", "what"], [[f"`{x.id:#06x}`", f"`{x.name}`", x.what] for x in d.dids])
    snap = markdown_table(["DID", "what"], [
        [f"`{SNAPSHOT_DIDS[0]:#06x}`", "ground speed (the nose wheel's), 0.01 m/s a bit"],
        [f"`{SNAPSHOT_DIDS[1]:#06x}`", "the last valid command, left and right, 2 N m a bit each"],
        [f"`{SNAPSHOT_DIDS[2]:#06x}`", "the torques applied, left and right, 2 N m a bit each"],
        [f"`{SNAPSHOT_DIDS[3]:#06x}`", "the run's time, ms (uint32)"],
    ])  # fmt: skip
    link, dtcs, dids, snap = (t.rstrip() for t in (link, dtcs, dids, snap))
    return (f"Generated from `{Path(d.source).name}`.\n\n{link}\n\nThe DTCs:\n\n{dtcs}\n\nReadDataByIdentifier's data "
            f"identifiers:\n\n{dids}\n\nEach DTC's snapshot, record 1 of ReadDTCInformation 0x04, taken when it is "
            f"confirmed:\n\n{snap}\n")


def write_into(doc: Path, d: Description) -> None:
    text = doc.read_text()
    block = f"{BEGIN}\n{tables(d)}{END}"
    pattern = re.compile(re.escape(BEGIN) + r".*?" + re.escape(END), re.S)
    if not pattern.search(text):
        raise SystemExit(f"{doc}: no {BEGIN} ... {END} block to write the tables into")
    doc.write_text(pattern.sub(lambda _: block, text))


if __name__ == "__main__":
    desc = load_description()
    if len(sys.argv) > 1:
        write_into(Path(sys.argv[1]), desc)
    else:
        print(tables(desc))
