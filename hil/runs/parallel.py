"""Run independent SIL cases in a local process pool, with progress on stderr."""

from __future__ import annotations

import os
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field

from hil.runs.progress import Progress
from hil.scenario import Scenario
from hil.runs.sil import RunResult, run_sil


@dataclass(frozen=True)
class Case:
    label: str
    scenario: Scenario
    controller: str
    options: dict = field(default_factory=dict)
    diagnostics: bool = False  # keep the controller's diagnostics, for a recording


def _run(case: Case) -> tuple[str, RunResult]:
    return case.label, run_sil(case.scenario, case.controller, controller_options=case.options, diagnostics=case.diagnostics)


def run_cases(cases: list[Case], *, workers: int | None = None, quiet: bool = False) -> dict[str, RunResult]:
    """Results by label, in the order of ``cases``. ``workers`` defaults to the CPU count."""
    workers = max(1, min(workers or os.cpu_count() or 1, len(cases)))
    done: dict[str, RunResult] = {}
    bar = Progress(len(cases), "cases", unit="", enabled=None if not quiet else False)
    try:
        if workers == 1:
            for i, case in enumerate(cases, 1):
                done.update([_run(case)])
                _report(i, len(cases), case.label, done[case.label], quiet, bar)
        else:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                futures = [pool.submit(_run, c) for c in cases]
                for i, fut in enumerate(as_completed(futures), 1):
                    label, result = fut.result()
                    done[label] = result
                    _report(i, len(cases), label, result, quiet, bar)
    finally:
        bar.close()
    return {c.label: done[c.label] for c in cases}


def _report(i: int, n: int, label: str, result: RunResult, quiet: bool, bar: Progress) -> None:
    m = result.metrics
    line = f"[{i}/{n}] {label}: {result.end_reason}, max |y| {m['max_abs_lateral_m']:.2f} m"
    if bar.enabled:
        bar.update(i, note=line)
    elif not quiet:
        print(line, file=sys.stderr, flush=True)
