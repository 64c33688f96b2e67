"""A spec run against a serving brake ECU on the kernel's vcan0 (``hil test --ecu external``),
as a bench runs one against a real ECU on can0: only ``--bus`` differs from the udp_multicast
test (tests/test_external_ecu.py)."""

from __future__ import annotations

import pytest

from tests.test_external_ecu import bench, check_bench, ecu_spec

pytestmark = pytest.mark.vcan


def test_a_spec_runs_against_a_serving_ecu_on_vcan0(tmp_path):
    out = tmp_path / "out"
    check_bench(bench(str(ecu_spec(tmp_path)), str(out), "socketcan:vcan0"), out)
