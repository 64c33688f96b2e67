"""The launcher's channel is a node's own: a plugin that prints the node protocol's words and
10 kB of text every step runs as the same law without prints, and its node's log keeps every
line it printed, each stamped with its time (hil.nodes.channel)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from hil.config.scenario import load_scenario
from hil.sil.loop import run_sil
from tests.conftest import hil, short_scenario
from tests.metrics_equal import metrics_differ

pytestmark = [pytest.mark.bus]
SECONDS = 2.0
NOISY = '''
from controllers.lqr import RecedingHorizonLqr


class NoisyLqr:
    """lqr, printing what a debugging engineer might, and what the launcher's channel says."""

    name = "noisy-lqr"

    def __init__(self, ctx):
        self.inner = RecedingHorizonLqr(ctx)
        print("READY")

    def step(self, t_s, meas):
        print(f"noisy t={t_s:.2f}")
        print(("x" * 99 + "\\n") * 100, end="")  # 10 kB a step
        if abs(t_s - 1.0) < 1e-6:
            print("END debugging: reached 1 s")
        if abs(t_s - 1.5) < 1e-6:
            print("ERROR not really")
        return self.inner.step(t_s, meas)
'''
STAMP = r"\d\d:\d\d:\d\d\.\d{3} "


def _noisy_run(tmp_path: Path, mode: str, *extra: str) -> tuple[dict, dict, str, str]:
    """A ``hil run`` of the noisy law: (its metrics, SIL's of lqr on the same runway, its
    controller's log, what hil run wrote on stderr)."""
    law = tmp_path / "noisy.py"
    law.write_text(NOISY)
    scenario = short_scenario(tmp_path, SECONDS)
    out = tmp_path / mode
    p = hil("run", "--scenario", str(scenario), "--controller", f"{law}:NoisyLqr", "--mode", mode, "--brakes", "internal",
            "--no-plot", "--out", str(out), *extra, timeout=300, ok=True)  # fmt: skip
    bus = json.loads((out / "metrics.json").read_text())
    sil = run_sil(load_scenario(str(scenario)), "lqr").metrics
    return bus, sil, (out / "logs" / "controller.log").read_text(), p.stderr


def _every_line_kept(log: str) -> None:
    for word in ("READY", "END debugging: reached 1 s", "ERROR not really"):
        assert re.search(rf"^{STAMP}{word}$", log, re.M), f"{word!r} is not in the controller's log"
    steps = set(re.findall(rf"^{STAMP}noisy t=(\d+\.\d\d)$", log, re.M))
    want = {f"{k * 0.01:.2f}" for k in range(int(SECONDS / 0.01))}
    assert want <= steps, f"{len(want - steps)} steps' lines missing from the log, e.g. {sorted(want - steps)[:5]}"
    padding = len(re.findall(rf"^{STAMP}x{{99}}$", log, re.M))
    assert padding >= 100 * len(want), f"{padding} of the {100 * len(want)} lines of 99 x's in the log"


def test_a_plugins_prints_change_nothing_in_lockstep_and_all_reach_its_log(tmp_path):
    bus, sil, log, said = _noisy_run(tmp_path, "lockstep", "--verbose")
    assert bus["status"] == "completed" and bus["controller"] == "noisy-lqr", bus
    diff = metrics_differ(sil, bus)
    assert not diff, f"the noisy law in lockstep differs from lqr's SIL in {diff}"
    _every_line_kept(log)
    # --verbose: every node's log lines as they come, behind its name
    assert re.search(rf"^\[controller\] {STAMP}noisy t=1\.50$", said, re.M) and "[plant] " in said, said[-2000:]


@pytest.mark.realtime
def test_a_plugins_prints_change_nothing_in_real_time_and_all_reach_its_log(tmp_path):
    bus, sil, log, _ = _noisy_run(tmp_path, "realtime")
    plant = json.loads((tmp_path / "realtime" / "nodes" / "plant.json").read_text())
    said = f"noisy lqr in real time: {bus}; plant {plant.get('command_timeouts')} time-outs"
    assert bus["status"] == "completed" and bus["end_reason"] == "max_time", said
    # on the wall clock the plant applies the latest command when it comes: the trajectory is
    # SIL's to within what a period's latency moves it, not to the bit
    for key, tol in (("max_abs_lateral_m", 1e-3), ("mean_decel_mps2", 0.02), ("max_abs_rudder_deg", 0.05)):
        assert abs(bus[key] - sil[key]) <= tol, f"{key}: {bus[key]} in real time against {sil[key]} in SIL (+-{tol}); {said}"
    _every_line_kept(log)
