"""docs/controllers.md is the whole contract, and it cannot go stale: its tables name exactly the
fields of the dataclasses they describe, and its worked example runs as the page gives it (the
law written from the page's code block into an empty folder, then the page's own commands)."""

from __future__ import annotations

import dataclasses
import json
import re
import shlex

import pytest

from controllers.base import ControllerContext
from controllers.braking import BrakeCommand
from controllers.types import Command, Measurement
from tests.conftest import REPO, hil
from tests.metrics_equal import metrics_differ

PAGE = REPO / "docs" / "controllers.md"
FENCE = re.compile(r"^```(\w*)(.*)$")


def blocks() -> list[tuple[str, str, str]]:
    """(language, the rest of the info string, text) of each fenced block of the page."""
    out, current = [], None
    for line in PAGE.read_text().splitlines():
        m = FENCE.match(line)
        if current is None and m:
            current = (m[1], m[2].strip(), [])
        elif current is not None and line.startswith("```"):
            out.append((current[0], current[1], "\n".join(current[2]) + "\n"))
            current = None
        elif current is not None:
            current[2].append(line)
    return out


def table_fields(heading: str) -> list[str]:
    """The first column's names of the first table after ``heading`` (a line that starts with it)."""
    lines = PAGE.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(heading))
    names, seen_table = [], False
    for line in lines[start + 1:]:
        if line.startswith("|"):
            seen_table = True
            cell = line.split("|")[1].strip()
            if cell.startswith("`"):
                names.append(cell.strip("`"))
        elif seen_table:
            break
    return names


@pytest.mark.parametrize("heading, record", [
    ("### What it is told once", ControllerContext),
    ("### What it gets each period", Measurement),
    ("### What it returns", Command),
    ("- `braking.step(t_s, meas, mt)`", BrakeCommand),
])  # fmt: skip
def test_each_table_names_every_field_of_its_record_and_no_other(heading, record):
    on_page = table_fields(heading)
    fields = [f.name for f in dataclasses.fields(record)]
    assert on_page == fields, f"docs/controllers.md, {heading!r}: the table lists {on_page}; {record.__name__} has {fields}"


@pytest.mark.bus
@pytest.mark.slow
def test_the_worked_example_runs_in_sil_and_on_the_bus_under_one_name_with_sils_metrics(tmp_path):
    """The page's law and its two commands, as they stand: over 15 s, because the page's
    commands are a whole SIL stop and a whole lockstep bus run (six processes)."""
    files = {info.split("=", 1)[1]: text for lang, info, text in blocks() if info.startswith("file=")}
    assert "my_law.py" in files, f"no ```python file=my_law.py block in {PAGE}"
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    commands = [line for lang, info, text in blocks() if lang == "sh" and info == "run" for line in text.splitlines()
                if line.startswith("hil ")]  # fmt: skip
    assert len(commands) == 2, f"the worked example's ```sh run block: {commands}"
    outs = []
    for line in commands:
        argv = shlex.split(line)[1:]
        p = hil(*argv, cwd=tmp_path, timeout=600, ok=True)
        assert "my-law" in p.stdout.splitlines()[0] and "brakes" in p.stdout and "ecu" in p.stdout, p.stdout
        outs.append(tmp_path / argv[argv.index("--out") + 1])
    sil, run = (json.loads((o / "metrics.json").read_text()) for o in outs)
    assert sil["controller"] == run["controller"] == "my-law", (sil["controller"], run["controller"])
    assert sil["brakes"] == run["brakes"] == "ecu", (sil["brakes"], run["brakes"])
    assert sil["status"] == run["status"] == "completed" and not sil["left_runway"], sil
    diff = metrics_differ(sil, run)
    assert not diff, f"the page's law: lockstep differs from SIL in {diff}"
