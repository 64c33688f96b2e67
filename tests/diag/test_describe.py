"""docs/ecu.md's diagnostic tables are the description's, made by ``python -m hil.diag.describe``."""

from __future__ import annotations

from hil.diag.describe import BEGIN, END, tables
from hil.diag.description import load_description
from tests.conftest import REPO


def test_the_ecu_page_carries_the_descriptions_tables():
    text = (REPO / "docs" / "ecu.md").read_text()
    assert BEGIN in text and END in text, "docs/ecu.md has no diagnostic tables block"
    block = text.split(BEGIN, 1)[1].split(END, 1)[0]
    want = tables(load_description())
    assert block == "\n" + want, "docs/ecu.md's diagnostic tables are not dbc/aog_diag.toml's: python -m hil.diag.describe docs/ecu.md"
    for code in ("C1012", "C1013", "C1014", "C1015"):
        assert f"`{code}`" in block
