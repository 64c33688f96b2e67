"""The brake ECU's diagnostics on the kernel's vcan0, in real time: ``hil brake-ecu --serve``
started apart as a bench ECU is, ``hil run --brakes external`` with BRAKE_TORQUE_CMD stopping at
3 s (ACC-11's scenario; lockstep refuses frame faults on the commands), then ``hil diag dtc``,
udsoncan's own client, ISO-TP frames written by hand, ``hil diag clear`` and ``hil diag dtc``
again. tests/diag/test_diag_bench.py makes the same session on udp_multicast."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.diag.reads import assert_commands_lost, assert_independent_reads
from tests.diag.serving import serving_ecu
from tests.vcan.peers import BUS, VM_RUN_ARGS, finish_run, hil_cmd

pytestmark = pytest.mark.vcan

REPO = Path(__file__).resolve().parents[2]
FAULTED = REPO / "hil" / "config" / "specs" / "scenarios" / "brake-commands-stop-3s.toml"
STOP_S = 3.0
# The ECU's clock starts at the plant's first frame and the controller's within a period or
# two of it on a host; under the emulated CPU the controller's first frames come later.
LATE_S = 0.5


def test_the_brake_ecu_confirms_reads_and_clears_the_commands_lost_dtc_on_vcan0(tmp_path):
    """About 150 s in the guest: three processes' start-up (the ECU, the run, the reader) under
    the emulated CPU, the reader's overlapping the others; the real-time run itself is 5 s."""
    out = tmp_path / "run"
    run = hil_cmd("run", "--mode", "realtime", "--bus", BUS, "--brakes", "external", "--controller", "lqr",
                  "--scenario", str(FAULTED), "--out", str(out), *VM_RUN_ARGS)  # fmt: skip
    # all three start at once: the plant waits at the start barrier for the ECU's BRAKE_STATUS
    reader = subprocess.Popen([sys.executable, str(REPO / "tests" / "diag" / "reads.py"), BUS], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    proc = subprocess.Popen(run, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        with serving_ecu(tmp_path, BUS) as (ecu, ready):
            assert ready == "READY", ready
            finish_run(proc, out)
            assert reader.stdout.readline().strip() == "READY", reader.stderr.read()[-2000:]
            reader.stdin.write("go\n")
            reader.stdin.flush()
            line = reader.stdout.readline()
            assert line, reader.stderr.read()[-3000:]
            res = json.loads(line)
    finally:
        for p in (proc, reader):
            if p.poll() is None:
                p.kill()
            p.communicate()
    assert ecu.returncode == 0, f"hil brake-ecu --serve ended {ecu.returncode} on SIGTERM"
    lost = assert_commands_lost(res["after_run"], STOP_S, LATE_S)
    assert_independent_reads(res["udsoncan"], lost)
    assert res["clear"]["rc"] == 0, res["clear"]
    assert res["after_clear"]["rc"] == 0 and res["after_clear"]["out"]["dtcs"] == [], res["after_clear"]
