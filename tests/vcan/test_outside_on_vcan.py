"""The outside controller (examples/outside-controller: python-can and cantools only) on the
kernel's vcan0 against ``hil run --controller external``: in lockstep, SIL's metrics exactly."""

from __future__ import annotations

import json

import pytest

from hil.config.scenario import load_scenario
from hil.sil.loop import run_sil
from tests.conftest import short_scenario
from tests.nodes.test_rig import NOT_COMPARED
from tests.test_outside_controller import OUTSIDE, OUTSIDE_OWN, pair

pytestmark = pytest.mark.vcan


def test_the_outside_controller_on_vcan0_gives_sils_metrics(tmp_path):
    scenario = short_scenario(tmp_path, 6.0)
    out = tmp_path / "run"
    res = pair(str(out), str(scenario), "lockstep", "socketcan:vcan0")
    said = f"hil run exit {res['run_rc']}\n{res['run'][0][-2000:]}\n{res['run'][1][-2000:]}\noutside: {res['ctrl'][1][-1500:]}"
    assert res["run_rc"] == 0 and res["ctrl_rc"] == 0, said
    bus = json.loads((out / "metrics.json").read_text())
    assert bus["status"] == "completed" and bus["bus"] == "socketcan:vcan0", bus
    sil = run_sil(load_scenario(str(scenario)), f"{OUTSIDE}:OutsideLaw").metrics
    diff = {k: (sil[k], bus.get(k)) for k in sil if k not in NOT_COMPARED | OUTSIDE_OWN and sil[k] != bus.get(k)}
    assert not diff, f"lockstep on vcan0 with the outside controller differs from SIL in {diff}"
