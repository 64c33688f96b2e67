"""A bench engineer's diagnostic session against a brake ECU the rig does not start, as against
a real one: ``hil brake-ecu --serve`` on udp_multicast in a private namespace, ``hil run
--brakes external`` twice in real time (the first with BRAKE_TORQUE_CMD stopping at 3 s, the
second clean), and ``hil diag`` between them. The same reads are made with udsoncan's own
client, and once with ISO-TP frames written by hand (single frame, first frame, flow control,
consecutive frames), as an independent check of the framing.

Run as a script, this file does the bus part inside the private namespace the test made
(python tests/diag/test_diag_bench.py OUT).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

if __name__ == "__main__":  # run as a script inside the namespace: the checkout on the path for tests.*
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

REPO = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.bus, pytest.mark.realtime, pytest.mark.slow]

HIL = [sys.executable, "-m", "hil.cli"]
BUS = "udp_multicast"
STOP_S = 3.0  # BRAKE_TORQUE_CMD's last frame (the sending controller's simulated time)
# ACC-11's scenario: 0.9/0.3 for 5 s, BRAKE_TORQUE_CMD's last frame at 3 s
FAULTED = REPO / "hil" / "config" / "specs" / "scenarios" / "brake-commands-stop-3s.toml"


def _hil(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([*HIL, *args], capture_output=True, text=True, timeout=timeout)


def session(out: Path) -> dict:
    from tests.diag.reads import dtcs, udsoncan_reads
    from tests.diag.serving import serving_ecu

    res: dict = {}
    with serving_ecu(out) as (ecu, ready):
        res["ready"] = ready
        run = ["run", "--mode", "realtime", "--bus", "udp_multicast", "--brakes", "external", "--controller", "lqr"]
        p = _hil(*run, "--scenario", str(FAULTED), "--out", str(out / "run1"), timeout=300)
        res["run1"] = [p.returncode, p.stderr[-600:]]
        res["after_run1"] = dtcs(BUS)
        res["udsoncan"] = udsoncan_reads(BUS)
        p = _hil(*run, "--scenario", "paper-0.9-0.3", "--duration", "3", "--out", str(out / "run2"), timeout=300)
        res["run2"] = [p.returncode, p.stderr[-600:]]
        res["after_run2"] = dtcs(BUS)
        p = _hil("diag", "--bus", "udp_multicast", "clear")
        res["clear"] = [p.returncode, p.stdout, p.stderr[-400:]]
        res["after_clear"] = dtcs(BUS, None)
        p = _hil("diag", "--bus", "udp_multicast", "read", "0x1234")
        res["unknown_did"] = [p.returncode, p.stderr.strip()]
    res["ecu_rc"] = ecu.returncode
    return res


def test_a_bench_session_reads_keeps_and_clears_the_commands_lost_dtc(tmp_path):
    """About 25 s: two real-time runs (5 s and 3 s simulated) with their fixed cost, and seven
    hil diag or client sessions, each a process; one namespace and one ECU for all, as a bench has."""
    from hil.bus.netns import run_in_private_netns
    from tests.diag.reads import assert_commands_lost, assert_independent_reads

    p = run_in_private_netns([sys.executable, __file__, str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads(p.stdout.strip().splitlines()[-1])
    assert res["ready"] == "READY", res
    assert res["run1"][0] == 0 and res["run2"][0] == 0, (res["run1"], res["run2"])
    lost = assert_commands_lost(res["after_run1"], STOP_S)
    assert_independent_reads(res["udsoncan"], lost)
    # after the second, clean run: still confirmed (kept across runs), no longer pending (the cycle
    # before, the clean run, did not fail)
    kept = {d["code"]: d for d in res["after_run2"]["out"]["dtcs"]}["C1012"]
    assert "confirmedDTC" in kept["bits"] and "pendingDTC" not in kept["bits"], kept
    assert kept["snapshot"] == lost["snapshot"], "the snapshot is the first occurrence's"
    assert res["clear"][0] == 0, res["clear"]
    assert res["after_clear"]["rc"] == 0 and res["after_clear"]["out"]["dtcs"] == [], res["after_clear"]
    assert res["unknown_did"][0] == 1 and "negative response 0x31 requestOutOfRange" in res["unknown_did"][1], res["unknown_did"]
    assert res["ecu_rc"] == 0, res


if __name__ == "__main__":
    print(json.dumps(session(Path(sys.argv[1]))), flush=True)
