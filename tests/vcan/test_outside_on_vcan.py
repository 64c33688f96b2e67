"""The two outside nodes on the kernel's vcan0: the brake ECU written from docs/ecu.md alone
(tests/outside_ecu) and the outside controller (examples/outside-controller), python-can and
cantools only, both started apart from ``hil run --controller external --brakes external`` in
lockstep: every metric that of ``hil sil --brakes ecu`` with the same law. One run for both,
since a run in the micro-VM costs minutes; tests/test_outside_ecu.py and
tests/test_outside_controller.py hold each alone on udp_multicast, in real time too."""

from __future__ import annotations

import pytest

from tests.conftest import short_scenario
from tests.test_outside_ecu import assert_both_outside_equal_sil, both_outside
from tests.vcan.peers import VM_RUN_ARGS

pytestmark = pytest.mark.vcan


def test_the_outside_controller_and_the_pages_ecu_on_vcan0_give_sils_metrics(tmp_path):
    scenario, out = str(short_scenario(tmp_path, 6.0)), tmp_path / "run"  # the micro-VM is about 3 times slower than this host
    bus = assert_both_outside_equal_sil(both_outside(str(out), scenario, "socketcan:vcan0", VM_RUN_ARGS), out, scenario)
    assert bus["bus"] == "socketcan:vcan0", bus["bus"]
