"""A pytest plugin (entry point ``pytest11``: ``aog_hil``) for those who write their checks in
pytest: the ``rig`` fixture runs the rig and returns what the run gave.

    def test_my_law_keeps_the_runway(rig):
        r = rig.sil("paper-0.9-0.3", "my_pkg.law:MyLaw", **{"initial.lateral_offset_m": 2.0})
        r.require("max_abs_lateral_m <= 3.0", "abs(y_m) <= 1.0 for t_s >= 15")

``rig.sil`` runs in this process, ``rig.run`` a ``hil run`` on the bus (lockstep by default).
Both take dotted scenario overrides, write a run folder under the test's tmp_path and return a
``RigResult``: ``metrics``, ``series``, ``folder``. ``require`` judges predicates as
``hil test`` does (docs/acceptance.md) and fails with each measured value, limit and unit; every
headline metric is recorded as a JUnit property (``--junitxml``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

HEADLINE = ("left_runway", "max_abs_lateral_m", "stop_distance_m", "mean_decel_mps2", "max_abs_rudder_deg", "status")


@dataclass
class RigResult:
    metrics: dict
    series: dict
    folder: Path

    def require(self, *predicates: str) -> None:
        """Every predicate must hold: a metric (``max_abs_lateral_m <= 3``) or a series in a window
        (``abs(y_m) <= 1 for t_s >= 15``); a failure says what was measured against what."""
        from hil.acceptance.judge import judge_metric, judge_series
        from hil.config.spec import parse_predicate

        judged = []
        for text in predicates:
            series = text.strip().startswith("abs(") or " for " in text or text.split()[0] in self.series
            p = parse_predicate(text, "rig.require", "predicate", series=series)
            judged.append(judge_series(p, self.series) if series else judge_metric(p, self.metrics))
        bad = [j.line() for j in judged if not j.passed]
        if bad:
            pytest.fail(f"{len(bad)} of {len(judged)} requirements not met in {self.folder}: " + "; ".join(bad), pytrace=False)


class Rig:
    def __init__(self, tmp_path: Path, record_property):
        self._tmp = tmp_path
        self._record = record_property
        self._n = 0

    def _scenario(self, scenario: str, overrides: dict) -> tuple[Path, Path]:
        from hil.config.scenario import varied_text

        self._n += 1
        folder = self._tmp / f"rig-{self._n}"
        folder.mkdir(parents=True)
        path = folder / "scenario.toml"
        path.write_text(varied_text(scenario, overrides))
        return folder, path

    def sil(self, scenario: str, controller="mpc", **overrides) -> RigResult:
        from hil.artefacts.folder import new_run_id
        from hil.sil.outputs import write_run
        from hil.config.scenario import load_scenario
        from hil.sil.loop import run_sil

        folder, path = self._scenario(scenario, overrides)
        result = run_sil(load_scenario(str(path)), controller)
        write_run(result, folder / "run", run_id=new_run_id(), record=False)
        return self._done(result.metrics, result.series, folder / "run")

    def run(self, scenario: str, controller: str = "mpc", *, mode: str = "lockstep", bus: str = "udp_multicast",
            brakes: str = "internal", **overrides) -> RigResult:  # fmt: skip
        from hil.acceptance.runner import run_on_bus

        folder, path = self._scenario(scenario, overrides)
        metrics, series, p = run_on_bus(path, controller, folder / "run", mode=mode, bus=bus, brakes=brakes)
        if metrics is None:
            pytest.fail(f"hil run exit {p.returncode}, no metrics.json: {p.stderr.strip()[-1500:]}", pytrace=False)
        return self._done(metrics, series, folder / "run")

    def _done(self, metrics: dict, series: dict, folder: Path) -> RigResult:
        for key in HEADLINE:
            if key in metrics:
                self._record(f"rig-{self._n}.{key}", metrics[key])
        return RigResult(metrics, series, folder)


@pytest.fixture
def rig(tmp_path, record_property) -> Rig:
    """Runs of the rig for this test: ``rig.sil(scenario, controller, **overrides)``,
    ``rig.run(scenario, controller, mode=..., **overrides)``."""
    return Rig(tmp_path, record_property)
