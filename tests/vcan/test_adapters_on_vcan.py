"""python-can's own bus options on the kernel's vcan0: ``hil run -i socketcan -c vcan0`` hands
the one spec to every node, and ``hil check`` judges that bus by the same options."""

from __future__ import annotations

import json

import pytest

from tests.conftest import hil, short_scenario

pytestmark = pytest.mark.vcan


def test_pythoncans_options_run_the_rig_on_vcan0(tmp_path):
    out = tmp_path / "run"
    hil("run", "-i", "socketcan", "-c", "vcan0", "-b", "500000", "--mode", "lockstep", "--controller", "lqr", "--brakes",
        "internal", "--scenario", str(short_scenario(tmp_path, 3.0)), "--out", str(out), ok=True, timeout=600)  # fmt: skip
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "completed" and m["bus"] == "socketcan:vcan0,bitrate=500000", m["bus"]
    p = hil("check", "-i", "socketcan", "-c", "vcan0", "--duration", "0.5", timeout=120)
    assert "socketcan:vcan0, 0.5 s" in p.stdout, p.stdout[-800:]
