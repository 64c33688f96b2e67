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
import time
from pathlib import Path

import pytest

if __name__ == "__main__":  # run as a script inside the namespace: the checkout on the path for tests.*
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

REPO = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.bus, pytest.mark.realtime, pytest.mark.slow]

HIL = [sys.executable, "-m", "hil.cli"]
STOP_S = 3.0  # BRAKE_TORQUE_CMD's last frame (the sending controller's simulated time)
# ACC-11's scenario: 0.9/0.3 for 5 s, BRAKE_TORQUE_CMD's last frame at 3 s
FAULTED = REPO / "hil" / "config" / "specs" / "scenarios" / "brake-commands-stop-3s.toml"


def _hil(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([*HIL, *args], capture_output=True, text=True, timeout=timeout)


def _dtcs(mask: str | None = "0xff") -> dict:
    """hil diag dtc --json: every DTC (mask 0xff), or those with something to say (None: hil diag's default mask)."""
    p = _hil("diag", "--bus", "udp_multicast", "--json", "dtc", *(["--mask", mask] if mask else []))
    return {"rc": p.returncode, "out": json.loads(p.stdout) if p.returncode == 0 else None, "err": p.stderr[-800:]}


def _udsoncan_reads() -> dict:
    """udsoncan's client on can-isotp's stack, configured here, not through hil.diag."""
    import can
    import isotp
    import udsoncan
    from udsoncan.client import Client
    from udsoncan.connections import PythonIsoTpConnection

    from hil.bus.transport import open_bus, parse_bus_spec

    with open_bus(parse_bus_spec("udp_multicast")) as bus:
        stack = isotp.CanStack(bus, address=isotp.Address(isotp.AddressingMode.Normal_11bits, txid=0x7A0, rxid=0x7A8))
        config = dict(udsoncan.configs.default_client_config, data_identifiers={0xF187: udsoncan.AsciiCodec(13)})
        with Client(PythonIsoTpConnection(stack), config=config, request_timeout=5) as client:
            dtcs = client.get_dtc_by_status_mask(0x08).service_data.dtcs
            part = client.read_data_by_identifier(0xF187).service_data.values[0xF187]
        hand = _by_hand(bus, can)
    return {"confirmed": [f"{d.id:06X}:{d.status.get_byte_as_int():02X}" for d in dtcs], "part_number": part, "by_hand": hand}


def _by_hand(bus, can) -> dict:
    """ReadDTCInformation 0x0A (19 bytes back: a first frame and two consecutive frames) with
    every ISO-TP frame written and read here."""
    def recv(deadline: float):
        while time.monotonic() < deadline:
            m = bus.recv(0.05)
            if m is not None and m.arbitration_id == 0x7A8:
                return bytes(m.data)
        return None

    bus.send(can.Message(arbitration_id=0x7A0, data=bytes([0x02, 0x19, 0x0A, 0xCC, 0xCC, 0xCC, 0xCC, 0xCC]), is_extended_id=False))
    first = recv(time.monotonic() + 2.0)
    frames = [first]
    if first is not None and first[0] >> 4 == 1:  # a first frame: length in 12 bits, then flow control from here
        length = (first[0] & 0x0F) << 8 | first[1]
        bus.send(can.Message(arbitration_id=0x7A0, data=bytes([0x30, 0x00, 0x00] + [0xCC] * 5), is_extended_id=False))
        payload = bytearray(first[2:8])
        while len(payload) < length and (cf := recv(time.monotonic() + 2.0)) is not None:
            frames.append(cf)
            payload += cf[1:8]
        payload = bytes(payload[:length])
    else:
        payload = None if first is None else first[1:1 + (first[0] & 0x0F)]
    return {"frames": [f.hex() if f else None for f in frames], "payload": payload.hex() if payload else None}


def session(out: Path) -> dict:
    from tests.diag.serving import serving_ecu

    res: dict = {}
    with serving_ecu(out) as (ecu, ready):
        res["ready"] = ready
        run = ["run", "--mode", "realtime", "--bus", "udp_multicast", "--brakes", "external", "--controller", "lqr"]
        p = _hil(*run, "--scenario", str(FAULTED), "--out", str(out / "run1"), timeout=300)
        res["run1"] = [p.returncode, p.stderr[-600:]]
        res["after_run1"] = _dtcs()
        res["udsoncan"] = _udsoncan_reads()
        p = _hil(*run, "--scenario", "paper-0.9-0.3", "--duration", "3", "--out", str(out / "run2"), timeout=300)
        res["run2"] = [p.returncode, p.stderr[-600:]]
        res["after_run2"] = _dtcs()
        p = _hil("diag", "--bus", "udp_multicast", "clear")
        res["clear"] = [p.returncode, p.stdout, p.stderr[-400:]]
        res["after_clear"] = _dtcs(None)
        p = _hil("diag", "--bus", "udp_multicast", "read", "0x1234")
        res["unknown_did"] = [p.returncode, p.stderr.strip()]
    res["ecu_rc"] = ecu.returncode
    return res


def test_a_bench_session_reads_keeps_and_clears_the_commands_lost_dtc(tmp_path):
    """About 25 s: two real-time runs (5 s and 3 s simulated) with their fixed cost, and seven
    hil diag or client sessions, each a process; one namespace and one ECU for all, as a bench has."""
    from hil.bus.netns import run_in_private_netns

    p = run_in_private_netns([sys.executable, __file__, str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads(p.stdout.strip().splitlines()[-1])
    assert res["ready"] == "READY", res
    assert res["run1"][0] == 0 and res["run2"][0] == 0, (res["run1"], res["run2"])
    assert res["after_run1"]["rc"] == 0, res["after_run1"]
    by = {d["code"]: d for d in res["after_run1"]["out"]["dtcs"]}
    lost = by.get("C1012")
    # between two runs of a serving ECU: the run that failed was the last operation cycle, so the DTC
    # is confirmed and pending, and this cycle has tested nothing yet
    assert lost and {"confirmedDTC", "pendingDTC", "testNotCompletedThisOperationCycle"} <= set(lost["bits"]), res["after_run1"]
    assert "testFailedThisOperationCycle" not in lost["bits"], res["after_run1"]
    confirmed = sorted(c for c, d in by.items() if "confirmedDTC" in d["bits"])
    assert confirmed == ["C1012"], f"only the commands-lost DTC is the fault's: {confirmed}"
    snap = lost["snapshot"]
    # confirmed at the stop + the ECU's 50 ms command time-out + its 100 ms debounce, on the ECU's
    # clock (from the plant's first frame; the controller's clock starts with it within a period or two)
    assert STOP_S + 0.15 - 0.05 <= snap["t_s"] <= STOP_S + 0.15 + 0.25, snap
    assert 50.0 < snap["speed_mps"] < 72.0 and snap["cmd_left_Nm"] > 0.0, snap
    u = res["udsoncan"]
    assert u["confirmed"] == [f"501200:{lost['status']:02X}"] and u["part_number"] == "AOG-BSCU-0001", u
    frames, payload = u["by_hand"]["frames"], u["by_hand"]["payload"]
    assert frames[0].startswith("1013590a7f"), frames  # a first frame of 19 bytes: 59 0A, the availability mask...
    assert [f[:2] for f in frames[1:]] == ["21", "22"] and payload.startswith("590a7f501200"), u["by_hand"]
    assert len(bytes.fromhex(payload)) == 3 + 4 * 4, payload
    # after the second, clean run: still confirmed (kept across runs), no longer pending (the cycle
    # before, the clean run, did not fail)
    kept = {d["code"]: d for d in res["after_run2"]["out"]["dtcs"]}["C1012"]
    assert "confirmedDTC" in kept["bits"] and "pendingDTC" not in kept["bits"], kept
    assert kept["snapshot"] == snap, "the snapshot is the first occurrence's"
    assert res["clear"][0] == 0, res["clear"]
    assert res["after_clear"]["rc"] == 0 and res["after_clear"]["out"]["dtcs"] == [], res["after_clear"]
    assert res["unknown_did"][0] == 1 and "negative response 0x31 requestOutOfRange" in res["unknown_did"][1], res["unknown_did"]
    assert res["ecu_rc"] == 0, res


if __name__ == "__main__":
    print(json.dumps(session(Path(sys.argv[1]))), flush=True)
