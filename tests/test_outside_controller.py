"""A controller in another process that knows only dbc/aog.dbc (examples/outside-controller:
python-can and cantools, no import of this project) against ``hil run --controller external``:
in lockstep its run's metrics are those of the same law run in-process by ``hil sil``, exactly.

Run as a script, this file starts the pair inside the private namespace the test made
(python tests/test_outside_controller.py pair OUT SCENARIO MODE).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

OUTSIDE = Path(__file__).resolve().parents[1] / "examples" / "outside-controller" / "outside_pd.py"

pytestmark = [pytest.mark.bus, pytest.mark.slow]

# what only the rig's own controller node reports: an outside controller keeps its own account
OUTSIDE_OWN = {"controller_failed_at_s", "commands_limited"}


def pair(out: str, scenario: str, mode: str, bus: str = "udp_multicast") -> dict:
    """``hil run --controller external`` and the outside controller, side by side on ``bus``
    (udp_multicast, or socketcan:vcan0 in the vcan tier); what each said and its exit code."""
    run = subprocess.Popen([sys.executable, "-m", "hil.cli", "run", "--bus", bus, "--mode", mode, "--controller", "external",
                            "--brakes", "internal", "--scenario", scenario, "--out", out],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    dbc = Path(__file__).resolve().parents[1] / "dbc" / "aog.dbc"
    interface, _, channel = bus.partition(":")
    ctrl = subprocess.Popen([sys.executable, str(OUTSIDE), "--dbc", str(dbc), "--interface", interface,
                             *(["--channel", channel] if channel else [])],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        run_out = run.communicate(timeout=500)
        ctrl_out = ctrl.communicate(timeout=30)
    finally:
        for p in (run, ctrl):
            if p.poll() is None:
                p.kill()
    return {"run_rc": run.returncode, "run": run_out, "ctrl_rc": ctrl.returncode, "ctrl": ctrl_out}


@pytest.mark.parametrize("mode", ["lockstep", pytest.param("realtime", marks=pytest.mark.realtime)])
def test_an_outside_controller_runs_the_rig_and_lockstep_equals_sil(tmp_path, mode):
    from hil.bus.netns import run_in_private_netns
    from hil.config.scenario import load_scenario
    from hil.sil.loop import run_sil
    from tests.conftest import short_scenario
    scenario = short_scenario(tmp_path, 12.0)
    out = tmp_path / "run"
    p = run_in_private_netns([sys.executable, __file__, "pair", str(out), str(scenario), mode], capture_output=True, text=True,
                             timeout=600)  # fmt: skip
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads(p.stdout.strip().splitlines()[-1])
    said = f"hil run exit {res['run_rc']}\n{res['run'][0][-2000:]}\n{res['run'][1][-2000:]}\noutside: {res['ctrl'][1][-1500:]}"
    assert res["run_rc"] == 0 and res["ctrl_rc"] == 0, said
    assert "periods answered" in res["ctrl"][0], said
    bus = json.loads((out / "metrics.json").read_text())
    assert bus["status"] == "completed" and bus["controller"] == "external" and not bus["left_runway"], bus
    if mode == "realtime":
        # on the wall clock: the runway kept and (nearly) every period answered. A loaded host
        # may hold a frame past the plant's 50 ms command time-out now and then (docs/testing.md),
        # which the plant then rides out in its safe state: counted, not judged
        plant = json.loads((out / "nodes" / "plant.json").read_text())
        answered = int(res["ctrl"][0].split("outside-pd: ")[1].split()[0])
        assert answered >= 0.9 * plant["periods"], f"{answered} of {plant['periods']} periods answered; {plant['command_timeouts']}"
        return
    sil = run_sil(load_scenario(str(scenario)), f"{OUTSIDE}:OutsideLaw").metrics
    from tests.metrics_equal import metrics_differ  # run as a script, this file imports no test module at the top
    diff = metrics_differ(sil, bus, also=OUTSIDE_OWN)
    assert not diff, f"lockstep with the outside controller differs from SIL in {diff}"


if __name__ == "__main__":
    print(json.dumps(pair(*sys.argv[2:5])), flush=True)
