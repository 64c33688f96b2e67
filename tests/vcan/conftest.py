"""The real-kernel SocketCAN tier: every test here needs vcan0 up in this network namespace.

Without it (a kernel without CAN, as on the development machines) the tests skip, naming the
script that runs them in a micro-VM. Inside that VM (``HIL_VCAN_REQUIRED=1``) a missing vcan0
or can-utils is an error instead: a tier that skips there would pass without testing anything.
"""

from __future__ import annotations

import os
import shutil

import pytest

from hil.bus.transport import parse_bus_spec
from tests.vcan.peers import ERROR_FRAME, PYTHONCAN_OPTIONS, InjectedRun, fault_frames, load_dbc, run_with_injections

SCRIPT = "tests/vcan/run-in-vm.sh"
CAN_UTILS = ("candump", "cansend", "canplayer")


def _missing() -> str | None:
    if parse_bus_spec("auto") != parse_bus_spec("socketcan:vcan0"):
        return f"vcan0 is not up here; {SCRIPT} runs these tests in a micro-VM with vcan0"
    absent = [tool for tool in CAN_UTILS if shutil.which(tool) is None]
    if absent:
        return f"can-utils ({', '.join(absent)}) not installed; {SCRIPT} installs them"
    return None


def pytest_collection_modifyitems(config, items):
    ours = [item for item in items if item.get_closest_marker("vcan")]
    if not ours or (reason := _missing()) is None:
        return
    if os.environ.get("HIL_VCAN_REQUIRED") == "1":
        raise pytest.UsageError(f"HIL_VCAN_REQUIRED=1 but {reason}")
    for item in ours:
        item.add_marker(pytest.mark.skip(reason=reason))


# ---------------------------------------------------------------------- runs shared by several test files
# Each `hil run` costs minutes in the VM, nearly all of it start-up, so a run is made once per
# session and several test files read it.


@pytest.fixture(scope="session")
def lockstep_run(tmp_path_factory) -> InjectedRun:
    """`hil run --brakes ecu --controller lqr` on vcan0, the brake-ECU node with its kernel
    receive filter among the nodes, with candump and two more `hil record`s (ASC, BLF) listening
    from before the first frame, and the faults of ``fault_frames`` and a bus-error frame
    injected with cansend a few periods in. Every injected frame is one a node must reject or
    ignore, so the closed loop is still SIL's. One run for test_lockstep_on_vcan,
    test_faults_on_vcan and test_replay_on_vcan: each run in the VM costs minutes, nearly all
    of them start-up."""
    d = tmp_path_factory.mktemp("lockstep")
    frames = [*fault_frames(load_dbc()).values(), ERROR_FRAME]
    # --diag read: the brake ECU's DTCs read over UDS on vcan0 at the run's end (test_faults_on_vcan)
    # the BLF's recorder opens vcan0 by python-can's own bus options (-i socketcan -c vcan0 -b 500000)
    return run_with_injections(d / "run", d / "capture.log", ("--controller", "lqr", "--brakes", "ecu", "--diag", "read"), frames,
                               record_to=(d / "bus.asc", d / "bus.blf"), record_bus={d / "bus.blf": PYTHONCAN_OPTIONS})  # fmt: skip
