"""Run a spec's checks in one mode and judge them: SIL checks all at once on the campaign engine
(dask), bus checks one ``hil run`` after another. Each check gets a run folder
``OUT/checks/<requirement>-<n>/`` with the scenario file it ran, and a verdict:

- ``pass``: every predicate held; ``fail``: one did not, or the run ended other than
  ``completed`` because of what it tests (``controller_error``); ``error``: the run could not be
  judged (it aborted, a node was lost, a disk failed); ``skipped``: the check does not run in
  this mode (its ``modes``), with why.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from hil.acceptance.judge import Judged, judge_metric, judge_series
from hil.config.scenario import varied_text
from hil.config.spec import Check, Spec

JUDGED_STATUSES = ("completed", "controller_error")  # a run whose predicates mean something


@dataclass
class Verdict:
    requirement: str
    text: str
    check: int
    mode: str
    scenario: str
    controller: str
    verdict: str = "skipped"
    why: str = ""
    judged: list[Judged] = field(default_factory=list)
    folder: str = ""
    seconds: float = 0.0

    @property
    def name(self) -> str:
        return f"{self.requirement} check {self.check} ({self.mode})"

    def failures(self) -> str:
        bad = [j.line() for j in self.judged if not j.passed]
        return "; ".join(([self.why] if self.why else []) + bad)

    def as_dict(self) -> dict:
        d = {k: getattr(self, k) for k in ("requirement", "text", "check", "mode", "scenario", "controller", "verdict", "why",
                                           "folder", "seconds")}  # fmt: skip
        d["judged"] = [j.as_dict() for j in self.judged]
        return d


def run_spec(spec: Spec, out: Path, mode: str, *, bus: str = "udp_multicast", dask: str | None = None,
             progress=None) -> list[Verdict]:  # fmt: skip
    """Every check of ``spec`` in ``mode``; verdicts in the spec's order. ``progress(n)`` after
    each bus check (SIL checks report through the campaign engine's own bar)."""
    verdicts: list[Verdict] = []
    jobs: list[tuple[Verdict, Check, Path]] = []
    for req in spec.requirements:
        for check in req.checks:
            label = Path(check.scenario).stem if check.scenario.endswith(".toml") else check.scenario
            v = Verdict(req.id, req.text, check.index, mode, label, check.controller)
            verdicts.append(v)
            folder = out / "checks" / f"{req.id}-{check.index}"
            v.folder = str(folder)
            if mode not in check.modes:
                v.why = f"runs in {', '.join(check.modes)} only, not {mode}"
                continue
            folder.mkdir(parents=True, exist_ok=True)
            scenario_file = folder / "scenario.toml"
            scenario_file.write_text(varied_text(check.scenario, check.overrides))
            jobs.append((v, check, scenario_file))
    if mode == "sil":
        _run_sil(jobs, dask, progress)
    else:
        for n, (v, check, scenario_file) in enumerate(jobs):
            _run_bus(v, check, scenario_file, mode, bus)
            if progress:
                progress(n + 1)
    return verdicts


def run_on_bus(scenario_file: Path, controller: str, out: Path, *, mode: str, bus: str, brakes: str):
    """One ``hil run`` of ``scenario_file`` into ``out``: (metrics or None, series, the process)."""
    from hil.artefacts.folder import read_timeseries

    p = subprocess.run([sys.executable, "-m", "hil.cli", "run", "--bus", bus, "--mode", mode, "--scenario", str(scenario_file),
                        "--controller", str(controller), "--brakes", brakes, "--out", str(out), "--force"],
                       capture_output=True, text=True)  # fmt: skip
    if not (out / "metrics.json").exists():
        return None, {}, p
    series = read_timeseries(out / "timeseries.csv") if (out / "timeseries.csv").exists() else {}
    return json.loads((out / "metrics.json").read_text()), series, p


def _judge(v: Verdict, check: Check, metrics: dict, series: dict) -> None:
    status = metrics.get("status", "completed")
    if status not in JUDGED_STATUSES:
        v.verdict, v.why = "error", f"the run ended {status}: {metrics.get('status_reason', '')}"
        return
    v.judged = [judge_metric(p, metrics) for p in check.expect] + [judge_series(p, series) for p in check.over]
    if status != "completed":
        v.why = f"the run ended {status}: {metrics.get('status_reason', '')}"
    v.verdict = "pass" if status == "completed" and all(j.passed for j in v.judged) else "fail"


def _run_sil(jobs, dask: str | None, progress) -> None:
    from hil.artefacts.folder import new_run_id, write_run
    from hil.campaigns.engine import SilCase, run_sil_cases
    from hil.config.scenario import load_scenario

    if not jobs:
        return
    cases = [SilCase(v.name, load_scenario(str(f)), check.controller, {"study_brakes": True} if check.study_brakes else {},
                     brakes=check.brakes) for v, check, f in jobs]  # fmt: skip
    t0 = time.monotonic()
    results = run_sil_cases(cases, dask=dask, quiet=progress is None)
    for v, check, scenario_file in jobs:
        result = results[v.name]
        write_run(result, scenario_file.parent, run_id=new_run_id(), record=False)
        _judge(v, check, result.metrics, result.series)
        v.seconds = round((time.monotonic() - t0) / len(jobs), 3)  # the share of a parallel batch


def _run_bus(v: Verdict, check: Check, scenario_file: Path, mode: str, bus: str) -> None:
    folder = scenario_file.parent / "run"
    t0 = time.monotonic()
    metrics, series, p = run_on_bus(scenario_file, check.controller, folder, mode=mode, bus=bus, brakes=check.brakes)
    v.seconds = round(time.monotonic() - t0, 3)
    v.folder = str(folder)
    if metrics is None:
        v.verdict, v.why = "error", f"hil run exit {p.returncode}: {(p.stderr.strip().splitlines() or [''])[-1]}"
        return
    _judge(v, check, metrics, series)
    if check.bus and v.verdict in ("pass", "fail"):
        from hil.acceptance.judge import judge_bus
        from hil.bus.dbc import DEFAULT_DBC

        v.judged += judge_bus(check.bus, folder / "bus.log", DEFAULT_DBC, None, mode)
        v.verdict = "pass" if v.verdict == "pass" and all(j.passed for j in v.judged) else "fail"
