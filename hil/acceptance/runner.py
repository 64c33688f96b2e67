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

from hil.acceptance.judge import Judged, judge_metric, judge_reactions, judge_rows, judge_series
from hil.config.scenario import varied_text
from hil.config.spec import Check, Spec
from hil.artefacts.names import RunStatus

JUDGED_STATUSES = (RunStatus.COMPLETED, RunStatus.CONTROLLER_ERROR)  # a run whose predicates mean something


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
    brakes: str = ""  # internal, ecu (the emulated ECU) or external (the one on the bus)

    @property
    def name(self) -> str:
        return f"{self.requirement} check {self.check} ({self.mode})"

    def failures(self) -> str:
        bad = [j.line() for j in self.judged if not j.passed]
        return "; ".join(([self.why] if self.why else []) + bad)

    def as_dict(self) -> dict:
        d = {k: getattr(self, k) for k in ("requirement", "text", "check", "mode", "scenario", "controller", "verdict", "why",
                                           "folder", "seconds", "brakes")}  # fmt: skip
        d["judged"] = [j.as_dict() for j in self.judged]
        return d


def run_spec(spec: Spec, out: Path, mode: str, *, bus: str = "udp_multicast", dask: str | None = None, progress=None,
             ecu: str = "emulated") -> list[Verdict]:  # fmt: skip
    """Every check of ``spec`` in ``mode``; verdicts in the spec's order. ``progress(n)`` after
    each bus check (SIL checks report through the campaign engine's own bar). ``ecu``:
    ``external`` runs the checks with ``brakes = "ecu"`` against the brake ECU on ``bus``
    (``hil run --brakes external``) instead of the emulated one."""
    verdicts: list[Verdict] = []
    jobs: list[tuple[Verdict, Check, Path]] = []
    for req in spec.requirements:
        for check in req.checks:
            v = Verdict(req.id, req.text, check.index, mode, check.label, check.controller_name or check.controller)
            v.brakes = "external" if check.brakes == "ecu" and ecu == "external" and mode != "sil" else check.brakes
            verdicts.append(v)
            folder = out / "checks" / f"{req.id}-{check.index}"
            v.folder = str(folder)
            if mode not in check.modes:
                v.why = f"runs in {', '.join(check.modes)} only, not {mode}"
                continue
            if check.fault and not bus.startswith("udp_multicast"):
                v.why = f"the fault campaign runs on udp_multicast in a namespace of its own, not on {bus}"
                continue
            folder.mkdir(parents=True, exist_ok=True)
            scenario_file = folder / "scenario.toml"
            if check.kind == "scenario":
                scenario_file.write_text(varied_text(check.scenario, check.overrides))
            jobs.append((v, check, scenario_file))
    if mode == "sil":
        _run_sil([j for j in jobs if j[1].kind == "scenario"], dask, progress)
        for v, check, scenario_file in (j for j in jobs if j[1].kind == "campaign"):
            _run_campaign(v, check, scenario_file.parent, dask, quiet=progress is None)
    else:
        for n, (v, check, scenario_file) in enumerate(jobs):
            if check.kind == "fault":
                _run_fault(v, check, scenario_file.parent)
            else:
                _run_bus(v, check, scenario_file, mode, bus, v.brakes)
            if progress:
                progress(n + 1)
    return verdicts


def run_on_bus(scenario_file: Path, controller: str, out: Path, *, mode: str, bus: str, brakes: str, diag: str = ""):
    """One ``hil run`` of ``scenario_file`` into ``out``: (metrics or None, series, the process).
    ``diag``: read (read-clear) the brake ECU's DTCs at the run's end (``hil run --diag``)."""
    from hil.artefacts.folder import read_timeseries

    p = subprocess.run([sys.executable, "-m", "hil.cli", "run", "--bus", bus, "--mode", mode, "--scenario", str(scenario_file),
                        "--controller", str(controller), "--brakes", brakes, "--out", str(out), "--force",
                        *(["--diag", diag] if diag else [])], capture_output=True, text=True)  # fmt: skip
    if not (out / "metrics.json").exists():
        return None, {}, p
    series = read_timeseries(out / "timeseries.csv") if (out / "timeseries.csv").exists() else {}
    return json.loads((out / "metrics.json").read_text()), series, p


def _judge(v: Verdict, check: Check, metrics: dict, series: dict) -> None:
    status = metrics.get("status", RunStatus.COMPLETED)
    if status not in JUDGED_STATUSES:
        v.verdict, v.why = "error", f"the run ended {status}: {metrics.get('status_reason', '')}"
        return
    v.judged = [judge_metric(p, metrics) for p in check.expect] + [judge_series(p, series) for p in check.over]
    if status != RunStatus.COMPLETED:
        v.why = f"the run ended {status}: {metrics.get('status_reason', '')}"
    v.verdict = "pass" if status == RunStatus.COMPLETED and all(j.passed for j in v.judged) else "fail"


def _run_sil(jobs, dask: str | None, progress) -> None:
    from hil.artefacts.folder import new_run_id
    from hil.sil.outputs import write_run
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


def _run_bus(v: Verdict, check: Check, scenario_file: Path, mode: str, bus: str, brakes: str) -> None:
    folder = scenario_file.parent / "run"
    t0 = time.monotonic()
    diag = ("read-clear" if any(d.kind == "cleared" for d in check.dtc) else "read") if check.dtc else ""
    metrics, series, p = run_on_bus(scenario_file, check.controller, folder, mode=mode, bus=bus, brakes=brakes, diag=diag)
    v.seconds = round(time.monotonic() - t0, 3)
    v.folder = str(folder)
    if metrics is None:
        v.verdict, v.why = "error", f"hil run exit {p.returncode}: {(p.stderr.strip().splitlines() or [''])[-1]}"
        return
    _judge(v, check, metrics, series)
    if v.verdict in ("pass", "fail"):
        _judge_bus_log(v, check, folder / "bus.log", mode)


def _judge_bus_log(v: Verdict, check: Check, log, mode: str) -> None:
    """The check's bus and react predicates on a run's bus.log, added to its verdict."""
    from hil.acceptance.judge import judge_bus, run_frames
    from hil.bus.codec import load_codec
    from hil.bus.dbc import DEFAULT_DBC

    if not check.bus and not check.react and not check.dtc:
        return
    if not Path(log).exists():
        v.verdict, v.why = "error", f"no bus.log in {Path(log).parent}: its bus predicates cannot be judged"
        return
    codec = load_codec(DEFAULT_DBC)
    frames = run_frames(log, codec)  # read once for both kinds of predicate
    if check.bus:
        v.judged += judge_bus(check.bus, frames, codec, mode, log)
    if check.react:
        v.judged += judge_reactions(check.react, frames, codec)
    if check.dtc:
        from hil.acceptance.dtc_judge import judge_dtcs

        v.judged += judge_dtcs(check.dtc, Path(log).parent / "dtcs.json", frames, codec)
    v.verdict = "pass" if v.verdict == "pass" and all(j.passed for j in v.judged) else "fail"


def _run_fault(v: Verdict, check: Check, folder: Path) -> None:
    """A case of the fault campaign, judged on its row (what its own judge measured) and on
    its run's bus.log; the case's own verdict is the quantity ``passed``."""
    from hil.campaigns.faultcases import run_fault_campaign

    t0 = time.monotonic()
    row = run_fault_campaign(folder, [check.fault], check.controller, "paper-0.9-0.3", say=lambda text: None)[0]
    v.seconds = round(time.monotonic() - t0, 3)
    v.folder = str(folder / check.fault)
    if str(row.get("notes", "")).startswith("harness error"):
        v.verdict, v.why = "error", row["notes"]
        return
    v.judged = [judge_metric(p, row) for p in check.expect]
    series = folder / check.fault / "timeseries.csv"
    if check.over:
        from hil.artefacts.folder import read_timeseries

        v.judged += [judge_series(p, read_timeseries(series) if series.exists() else {}) for p in check.over]
    v.verdict = "pass" if all(j.passed for j in v.judged) else "fail"
    if not row.get("passed"):
        v.why = f"the case's own judge: {'; '.join(row.get('failed', [])) or row.get('notes', '')}"
    _judge_bus_log(v, check, folder / check.fault / "bus.log", row["mode"])


def _run_campaign(v: Verdict, check: Check, folder: Path, dask: str | None, quiet: bool) -> None:
    """A campaign's cases of the check's controller on the campaign engine; each ``expect``
    predicate must hold on every one, and the worst case is what the verdict shows."""
    import dataclasses

    from hil.campaigns.grid import run_campaign, write_outputs
    from hil.config.campaign import load_campaign

    campaign = load_campaign(check.campaign)
    campaign = dataclasses.replace(campaign, controllers=(check.controller,),
                                   cases=tuple(c for c in campaign.cases if c.controller == check.controller))  # fmt: skip
    t0 = time.monotonic()
    report = run_campaign(campaign, folder, dask=dask, quiet=quiet)
    write_outputs(campaign, report, folder)
    v.seconds = round(time.monotonic() - t0, 3)
    failed = [r for r in report.rows if r["status"] != "ok"]
    if failed:
        v.verdict, v.why = "error", f"{len(failed)} of {len(report.rows)} cases raised, e.g. {failed[0]['case_id']}: {failed[0]['error']}"
        return
    keys = campaign.grid_keys + campaign.mc_keys

    def label(row: dict) -> str:  # the case's values: what a reader can rerun
        return f"{row['case_id']} ({', '.join(f'{k} = {row[k]:.4g}' if isinstance(row[k], float) else f'{k} = {row[k]}' for k in keys)})"

    v.judged = [judge_rows(p, list(report.rows), label) for p in check.expect]
    v.verdict = "pass" if all(j.passed for j in v.judged) else "fail"
