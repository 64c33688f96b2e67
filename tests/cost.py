"""What the suite cost, from the JUnit files ``./rig test`` leaves in ``runs/test/``.

    python -m tests.cost summary runs/test        counts per pass, every skip with its reason, the slowest tests
    python -m tests.cost docs runs/test docs/testing.md    the cost-by-file table in docs/testing.md, regenerated
    python -m tests.cost phases docs/testing.md RUN...     where each bus run's wall time went (its timing.json)

A pass is one JUnit file: ``parallel.xml`` (pytest -n 2, what is not real time), ``realtime.xml``
(the real-time tests alone, serially) and ``vcan.xml`` (the micro-VM's tier). A test's time is
JUnit's: its setup, call and teardown, so a shared run is booked to the first test that asked
for it. ``wall.txt`` beside them holds each pass's wall time, as ``./rig test`` measured it.
"""

from __future__ import annotations

import re
import sys
import xml.etree.ElementTree as ET
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

PASSES = ("parallel", "realtime", "vcan")
BLOCKS = {"cost": ("<!-- cost:begin (python -m tests.cost docs) -->", "<!-- cost:end -->"),
          "phases": ("<!-- phases:begin (python -m tests.cost phases) -->", "<!-- phases:end -->")}
PHASES = (("recorder_start_s", "recorder start-up"), ("nodes_start_and_barrier_s", "nodes' start-up and the start barrier"),
          ("run_s", "the run"), ("nodes_exit_s", "nodes' exit"), ("timing_and_metrics_s", "timing.json, metrics.json"),
          ("recording_merge_s", "merged recording"), ("recording_verify_s", "rerun rrd verify"), ("plot_s", "plot.png"),
          ("mf4_s", "bus.mf4"), ("artefacts_s", "the end's files (merge and verify beside plot and MF4)"),
          ("total_s", "hil run's launcher in all"))  # fmt: skip


@dataclass(frozen=True)
class Case:
    tier: str
    file: str  # tests/... .py
    name: str
    seconds: float
    outcome: str  # passed, failed, skipped, xfailed (an expected failure, which JUnit files as a skip)
    message: str = ""


def _file_of(case: ET.Element) -> str:
    path = case.get("file")
    if path:
        return path
    module = case.get("classname", "")  # tests.nodes.test_rig or tests.nodes.test_rig.TestX
    parts = module.split(".")
    while parts and not parts[-1].startswith("test_"):
        parts.pop()
    return "/".join(parts) + ".py" if parts else module


def read(folder: Path) -> list[Case]:
    cases = []
    for tier in PASSES:
        path = folder / f"{tier}.xml"
        if not path.exists():
            continue
        for case in ET.parse(path).getroot().iter("testcase"):
            outcome, message = "passed", ""
            for tag in ("failure", "error", "skipped"):
                child = case.find(tag)
                if child is not None:
                    outcome = "failed" if tag != "skipped" else "xfailed" if child.get("type") == "pytest.xfail" else "skipped"
                    message = next(iter((child.get("message") or child.text or "").strip().splitlines()), "")
                    break
            cases.append(Case(tier, _file_of(case), case.get("name", "?"), float(case.get("time") or 0.0), outcome, message))
    return cases


def walls(folder: Path) -> dict[str, float]:
    """Each pass's wall time (``wall.txt``: ``pass seconds`` lines)."""
    out = {}
    path = folder / "wall.txt"
    for line in path.read_text().splitlines() if path.exists() else ():
        name, _, secs = line.partition(" ")
        try:
            out[name] = float(secs)
        except ValueError:
            continue
    return out


def in_all(wall: dict[str, float]) -> float:
    """The passes' wall time end to end: the vcan tier's own wall overlaps the real-time pass
    where ``vcan-beyond-realtime`` says what it took after it."""
    overlapped = {"vcan"} if "vcan-beyond-realtime" in wall else set()
    return sum(v for k, v in wall.items() if k not in overlapped)


def summary(cases: list[Case], wall: dict[str, float], slowest: int = 12) -> str:
    lines = []
    for tier in PASSES:
        mine = [c for c in cases if c.tier == tier]
        if not mine and tier not in wall:
            continue
        n = {k: sum(c.outcome == k for c in mine) for k in ("passed", "failed", "skipped", "xfailed")}
        took = f", {wall[tier]:.0f} s wall" if tier in wall else ""
        xfailed = f", {n['xfailed']} xfailed" if n["xfailed"] else ""
        lines.append(f"rig test: {tier} pass: {n['passed']} passed, {n['failed']} failed, {n['skipped']} skipped{xfailed}{took}")
    if "vcan-beyond-realtime" in wall:
        lines.append(f"rig test: the passes end to end {in_all(wall):.0f} s (the vcan tier beside the real-time pass, "
                     f"{wall['vcan-beyond-realtime']:.0f} s after it)")  # fmt: skip
    skipped = [c for c in cases if c.outcome == "skipped"]
    for c in skipped:
        lines.append(f"rig test: skipped {c.file}::{c.name} ({c.tier}): {c.message}")
    lines.append(f"rig test: the {slowest} slowest tests (setup, call and teardown):")
    for c in sorted(cases, key=lambda c: -c.seconds)[:slowest]:
        lines.append(f"  {c.seconds:7.1f} s  {c.tier:8s} {c.file}::{c.name}")
    return "\n".join(lines)


def by_file(cases: list[Case]) -> list[tuple[str, str, int, float]]:
    """(tier, file, tests, seconds) by seconds, most first."""
    acc: dict[tuple[str, str], list] = defaultdict(lambda: [0, 0.0])
    for c in cases:
        acc[(c.tier, c.file)][0] += 1
        acc[(c.tier, c.file)][1] += c.seconds
    return sorted(((t, f, n, s) for (t, f), (n, s) in acc.items()), key=lambda r: -r[3])


def table(cases: list[Case], wall: dict[str, float]) -> str:
    rows = by_file(cases)
    lines = ["| pass | file | tests | seconds (test time) | share of its pass |", "|---|---|---:|---:|---:|"]
    totals = defaultdict(float)
    for tier, _, _, secs in rows:
        totals[tier] += secs
    for tier, file, n, secs in rows:
        share = secs / totals[tier] if totals[tier] else 0.0
        lines.append(f"| {tier} | `{file}` | {n} | {secs:.1f} | {share:.0%} |")
    lines.append("")
    for tier in PASSES:
        if tier in totals or tier in wall:
            w = f"{wall[tier]:.0f} s wall" if tier in wall else "wall not recorded"
            lines.append(f"- {tier}: {sum(1 for c in cases if c.tier == tier)} tests, {totals[tier]:.0f} s of test time, {w}")
    if "vcan-prepare-wait" in wall:  # the VM's set-up runs beside the main suite: what was left of it after
        lines.append(f"- the VM's set-up, still going after the parallel pass: {wall['vcan-prepare-wait']:.0f} s")
    if "vcan-beyond-realtime" in wall:  # the vcan tier runs beside the real-time pass: what it took after
        lines.append(f"- the vcan tier, beside the real-time pass, went on {wall['vcan-beyond-realtime']:.0f} s after it")
    if wall:
        lines.append(f"- `./rig test` in all: {in_all(wall):.0f} s of the passes' wall time")
    return "\n".join(lines)


def phases_table(runs: list[Path]) -> str:
    """One column a run: its ``launcher_phases_s`` (timing.json), with its mode and controller."""
    import json

    cols = []
    for run in runs:
        timing = json.loads((run / "timing.json").read_text())
        metrics = json.loads((run / "metrics.json").read_text())
        bus = str(metrics.get("bus", "?")).split(":")[0]
        label = (f"{metrics.get('controller')} {metrics.get('mode')} on {bus}, brakes {metrics.get('brakes')}, "
                 f"{metrics.get('sim_time_s', 0):.1f} s simulated")
        cols.append((label, timing.get("launcher_phases_s", {})))
    lines = ["| phase (s) | " + " | ".join(label for label, _ in cols) + " |", "|---|" + "---:|" * len(cols)]
    for key, text in PHASES:
        cells = [f"{p[key]:.2f}" if key in p else "" for _, p in cols]
        lines.append(f"| {text} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def rewrite(doc: Path, text: str, block: str = "cost") -> None:
    begin, end = BLOCKS[block]
    page = doc.read_text()
    pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.S)
    if not pattern.search(page):
        raise SystemExit(f"{doc}: no {begin} ... {end} block to regenerate")
    doc.write_text(pattern.sub(lambda _: f"{begin}\n{text}\n{end}", page))


def main(argv: list[str]) -> int:
    if len(argv) < 2 or argv[0] not in ("summary", "docs", "phases"):
        print(__doc__, file=sys.stderr)
        return 2
    if argv[0] == "phases":
        if len(argv) < 3:
            print("python -m tests.cost phases DOC.md RUN...", file=sys.stderr)
            return 2
        rewrite(Path(argv[1]), phases_table([Path(a) for a in argv[2:]]), "phases")
        return 0
    folder = Path(argv[1])
    cases, wall = read(folder), walls(folder)
    if argv[0] == "summary":
        print(summary(cases, wall))
        return 0
    if len(argv) < 3:
        print("python -m tests.cost docs RESULTS_FOLDER DOC.md", file=sys.stderr)
        return 2
    rewrite(Path(argv[2]), table(cases, wall))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
