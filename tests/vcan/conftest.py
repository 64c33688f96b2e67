"""The real-kernel SocketCAN tier: every test here needs vcan0 up in this network namespace.

Without it (a kernel without CAN, as on the development machines) the tests skip, naming the
script that runs them in a micro-VM. Inside that VM (``HIL_VCAN_REQUIRED=1``) a missing vcan0
or can-utils is an error instead: a tier that skips there would pass without testing anything.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
from pathlib import Path

import can
import pytest

from hil.bus.transport import parse_bus_spec
from tests.vcan.peers import Candump, HilRecord, finish_run, run_cmd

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
# Each `hil run` costs a minute or two in the VM, nearly all of it start-up, so a run is made
# once per session and several test files read it.


@dataclasses.dataclass(frozen=True)
class LockstepRun:
    out: Path  # the run folder (metrics.json, bus.log, nodes/*.json, ...)
    capture: list[can.Message]  # candump -L, started before anything else
    asc: Path  # hil record, started before the run
    blf: Path
    stdout: str


@pytest.fixture(scope="session")
def lockstep_run(tmp_path_factory) -> LockstepRun:
    """`hil run --brakes internal --controller lqr` on vcan0, with candump and two more `hil
    record`s (ASC, BLF) listening from before the first frame. Nothing else is sent meanwhile."""
    d = tmp_path_factory.mktemp("lockstep")
    out = d / "run"
    recorders: list[HilRecord] = []
    try:
        with Candump(d / "capture.log") as capture:
            recorders = [HilRecord(d / "bus.asc"), HilRecord(d / "bus.blf")]
            for r in recorders:
                r.wait_ready()
            proc = subprocess.Popen(run_cmd(out, "--controller", "lqr", "--brakes", "internal"),
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
            stdout = finish_run(proc, out)
            for r in recorders:
                r.wait()
        return LockstepRun(out, capture.frames(), d / "bus.asc", d / "bus.blf", stdout)
    finally:
        for r in recorders:
            r.kill()
