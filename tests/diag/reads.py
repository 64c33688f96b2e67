"""What a diagnostic test reads from a serving brake ECU, on any bus the rig opens, and how it
judges the commands-lost DTC: ``hil diag`` (a process, or a call in this process where a
process's imports cost more than the read, as in the micro-VM), udsoncan's own client on
can-isotp's stack configured here and not through hil.diag, and ISO-TP frames written by hand
(single frame, first frame, flow control, consecutive frames) as an independent check of the
framing. Used by tests/diag/test_diag_bench.py (udp_multicast) and tests/vcan/test_diag_on_vcan.py.
"""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys
import time

HIL = [sys.executable, "-m", "hil.cli"]
REQUEST_ID, RESPONSE_ID = 0x7A0, 0x7A8  # dbc/aog_diag.toml's physical addressing
# confirmed at the stop + the ECU's 50 ms command time-out + its 100 ms debounce (dbc/aog_diag.toml)
LOST_AFTER_S = 0.15


def hil_diag(bus: str, *args: str, in_process: bool = False) -> dict:
    """``hil diag --bus BUS ARGS``: its exit code, its stdout (parsed where --json), its stderr."""
    argv = ["diag", "--bus", bus, *args]
    if in_process:
        from hil.cli import main

        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = main(argv)
        stdout, stderr = out.getvalue(), err.getvalue()
    else:
        p = subprocess.run([*HIL, *argv], capture_output=True, text=True, timeout=120)
        rc, stdout, stderr = p.returncode, p.stdout, p.stderr
    parsed = json.loads(stdout) if rc == 0 and "--json" in args else stdout
    return {"rc": rc, "out": parsed, "err": stderr[-800:]}


def dtcs(bus: str, mask: str | None = "0xff", in_process: bool = False) -> dict:
    """hil diag dtc --json: every DTC (mask 0xff), or those with something to say (None: hil diag's default mask)."""
    return hil_diag(bus, "--json", "dtc", *(["--mask", mask] if mask else []), in_process=in_process)


def udsoncan_reads(bus_text: str) -> dict:
    """The confirmed DTCs and the part number through udsoncan's client, then 0x19 0x0A by hand."""
    import can
    import isotp
    import udsoncan
    from udsoncan.client import Client
    from udsoncan.connections import PythonIsoTpConnection

    from hil.bus.transport import open_bus, parse_bus_spec

    with open_bus(parse_bus_spec(bus_text)) as bus:
        stack = isotp.CanStack(bus, address=isotp.Address(isotp.AddressingMode.Normal_11bits, txid=REQUEST_ID, rxid=RESPONSE_ID))
        config = dict(udsoncan.configs.default_client_config, data_identifiers={0xF187: udsoncan.AsciiCodec(13)})
        with Client(PythonIsoTpConnection(stack), config=config, request_timeout=5) as client:
            found = client.get_dtc_by_status_mask(0x08).service_data.dtcs
            part = client.read_data_by_identifier(0xF187).service_data.values[0xF187]
        hand = by_hand(bus, can)
    return {"confirmed": [f"{d.id:06X}:{d.status.get_byte_as_int():02X}" for d in found], "part_number": part, "by_hand": hand}


def by_hand(bus, can) -> dict:
    """ReadDTCInformation 0x0A (3 bytes and 4 a DTC back: a first frame and consecutive frames) with
    every ISO-TP frame written and read here."""
    def recv(deadline: float):
        while time.monotonic() < deadline:
            m = bus.recv(0.05)
            if m is not None and m.arbitration_id == RESPONSE_ID:
                return bytes(m.data)
        return None

    bus.send(can.Message(arbitration_id=REQUEST_ID, data=bytes([0x02, 0x19, 0x0A, 0xCC, 0xCC, 0xCC, 0xCC, 0xCC]), is_extended_id=False))
    first = recv(time.monotonic() + 2.0)
    frames = [first]
    if first is not None and first[0] >> 4 == 1:  # a first frame: length in 12 bits, then flow control from here
        length = (first[0] & 0x0F) << 8 | first[1]
        bus.send(can.Message(arbitration_id=REQUEST_ID, data=bytes([0x30, 0x00, 0x00] + [0xCC] * 5), is_extended_id=False))
        payload = bytearray(first[2:8])
        while len(payload) < length and (cf := recv(time.monotonic() + 2.0)) is not None:
            frames.append(cf)
            payload += cf[1:8]
        payload = bytes(payload[:length])
    else:
        payload = None if first is None else first[1:1 + (first[0] & 0x0F)]
    return {"frames": [f.hex() if f else None for f in frames], "payload": payload.hex() if payload else None}


def assert_commands_lost(after: dict, stop_s: float, late_s: float = 0.25, between_runs: bool = True) -> dict:
    """The DTCs read after a run whose BRAKE_TORQUE_CMD stopped at ``stop_s`` (the sending
    controller's simulated time): C1012 confirmed, and only it, its snapshot taken at the stop +
    LOST_AFTER_S on the ECU's clock, within ``late_s`` (the ECU's clock starts at the plant's
    first frame, the controller's within a period or two of it). ``between_runs``: read from a
    serving ECU once the run is over (a new operation cycle), else at the run's end (hil run --diag)."""
    assert after["rc"] == 0, after
    by = {d["code"]: d for d in after["out"]["dtcs"]}
    lost = by.get("C1012")
    if between_runs:  # the run that failed was the last operation cycle: this one has tested nothing yet
        assert lost and {"confirmedDTC", "pendingDTC", "testNotCompletedThisOperationCycle"} <= set(lost["bits"]), after
        assert "testFailedThisOperationCycle" not in lost["bits"], after
    else:  # the commands are still lost: failing now, in this cycle
        assert lost and {"confirmedDTC", "pendingDTC", "testFailed", "testFailedThisOperationCycle"} <= set(lost["bits"]), after
    confirmed = sorted(c for c, d in by.items() if "confirmedDTC" in d["bits"])
    assert confirmed == ["C1012"], f"only the commands-lost DTC is the fault's: {confirmed}"
    snap = lost["snapshot"]
    assert stop_s + LOST_AFTER_S - 0.05 <= snap["t_s"] <= stop_s + LOST_AFTER_S + late_s, snap
    assert 50.0 < snap["speed_mps"] < 72.0 and snap["cmd_left_Nm"] > 0.0, snap
    return lost


def assert_independent_reads(u: dict, lost: dict) -> None:
    """udsoncan's client and the hand-made ISO-TP frames read what hil diag read."""
    assert u["confirmed"] == [f"501200:{lost['status']:02X}"] and u["part_number"] == "AOG-BSCU-0001", u
    from hil.diag.description import load_description

    frames, payload = u["by_hand"]["frames"], u["by_hand"]["payload"]
    length = 3 + 4 * len(load_description().dtcs)  # 59 0A, the availability mask, then 3 bytes and a status per DTC
    assert frames[0].startswith(f"10{length:02x}590a7f"), frames  # a first frame: its 12-bit length, then the first 6 bytes
    consecutive = [f"{0x21 + i:02x}" for i in range(-(-(length - 6) // 7))]  # 7 bytes each after the first frame's 6
    assert [f[:2] for f in frames[1:]] == consecutive and payload.startswith("590a7f501200"), u["by_hand"]
    assert len(bytes.fromhex(payload)) == length, payload


def serve_reads(bus: str) -> None:
    """As a script: import everything the reads need, say READY, wait for a line on stdin, then
    read (hil diag dtc, udsoncan and by hand, hil diag clear, hil diag dtc) and print one JSON
    line. In the micro-VM a process's imports cost tens of seconds, so they overlap the run."""
    import can  # noqa: F401
    import isotp  # noqa: F401
    import udsoncan  # noqa: F401

    import hil.cli  # noqa: F401
    import hil.commands.diag  # noqa: F401

    print("READY", flush=True)
    sys.stdin.readline()
    res = {"after_run": dtcs(bus, in_process=True), "udsoncan": udsoncan_reads(bus)}
    res["clear"] = hil_diag(bus, "clear", in_process=True)
    res["after_clear"] = dtcs(bus, None, in_process=True)
    print(json.dumps(res), flush=True)


if __name__ == "__main__":
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the checkout, for tests.*
    serve_reads(sys.argv[1])
