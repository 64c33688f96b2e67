"""The code rules of pyproject.toml's [tool.ruff] (pyflakes, syntax errors, bugbear, lines of at
most 150 characters), held over the whole tree by ruff; and the same rules catching what they
are for, so that a configuration that checks nothing cannot pass."""

from __future__ import annotations

import subprocess
import sys

from tests.conftest import REPO


def _ruff(*args: str, cwd=REPO) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=120)  # fmt: skip


def test_the_tree_meets_the_code_rules():
    p = _ruff(".")
    assert p.returncode == 0, f"ruff check (pyproject.toml [tool.ruff]):\n{p.stdout[-4000:]}{p.stderr[-1000:]}"


def test_the_rules_catch_an_unused_import_a_mutable_default_and_a_long_line(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("import os\n\n\ndef f(x=[]):\n    return x\n\n\n" + f"y = {'1 + ' * 80}1\n")
    p = _ruff("--config", str(REPO / "pyproject.toml"), str(bad), cwd=tmp_path)
    found = {code for code in ("F401", "B006", "E501") if code in p.stdout}
    assert p.returncode == 1 and found == {"F401", "B006", "E501"}, p.stdout + p.stderr
