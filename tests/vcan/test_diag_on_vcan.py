"""The brake ECU's diagnostics on the kernel's vcan0, in real time: ``hil run --brakes ecu --diag
read-clear`` with BRAKE_TORQUE_CMD stopping at 3 s (ACC-11's scenario; lockstep refuses frame
faults on the commands). At the run's end hil run's tester (hil diag's, udsoncan on can-isotp)
reads the ECU's DTCs over UDS on vcan0, clears them and reads again. One process tree: in the
micro-VM each process's start-up costs more than the run (tests/diag/test_diag_bench.py makes
the bench session, the ECU started apart, udsoncan's own client and hand-made ISO-TP frames, on
udp_multicast). And ``hil check`` opens vcan0 by python-can's own options."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil.cli import main
from tests.diag.reads import assert_commands_lost
from tests.vcan.peers import BUS, PYTHONCAN_OPTIONS, RUN_TIMEOUT_S, VM_RUN_ARGS, hil_cmd, node_logs

pytestmark = pytest.mark.vcan

REPO = Path(__file__).resolve().parents[2]
FAULTED = REPO / "hil" / "config" / "specs" / "scenarios" / "brake-commands-stop-3s.toml"
STOP_S = 3.0
# the ECU's clock starts at the plant's first frame, the controller's within a period or two of it
# on a host; under the emulated CPU a controller's period may come later
LATE_S = 0.5


def test_the_brake_ecu_confirms_the_commands_lost_dtc_and_clears_it_over_uds_on_vcan0(tmp_path, capsys):
    """About 90 s in the guest: one real-time run of 5 s with its start-up under the emulated CPU."""
    import subprocess

    out = tmp_path / "run"
    run = hil_cmd("run", "--mode", "realtime", "--bus", BUS, "--brakes", "ecu", "--controller", "lqr", "--diag", "read-clear",
                  "--scenario", str(FAULTED), "--out", str(out), *VM_RUN_ARGS)  # fmt: skip
    p = subprocess.run(run, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert p.returncode == 0, (p.stdout[-1500:], p.stderr[-2000:], node_logs(out))
    doc = json.loads((out / "dtcs.json").read_text())
    assert doc["error"] is None, doc
    # read while the run's operation cycle is still open: C1012 failed this cycle too
    lost = assert_commands_lost({"rc": 0, "out": doc}, STOP_S, LATE_S, between_runs=False)
    assert lost["snapshot"]["cmd_left_Nm"] > 0.0, lost
    left = [d for d in doc["after_clear"] if d["status"] & 0x0F]
    assert not left, f"after the clear, DTCs with something to say: {left}"
    # python-can's own bus options, read here in-process (a process of its own costs a minute in the guest)
    assert main(["check", *PYTHONCAN_OPTIONS, "--duration", "0.5"]) in (0, 1)
    said = capsys.readouterr().out
    assert "socketcan:vcan0,bitrate=500000, 0.5 s" in said, said[-800:]
