"""The brake ECU's DTC memory and UDS server on their own (no bus): the status bits through a
DTC's life, every service and sub-function, and each negative response the standard gives."""

from __future__ import annotations

import struct

import pytest

from hil.diag.description import dtc_code, dtc_number, load_description, parse_description
from hil.diag.dtc import CLEARED, CONFIRMED, PENDING, TEST_FAILED, TEST_FAILED_THIS_CYCLE, DtcMemory, Snapshot
from hil.diag.server import UdsServer, parse_snapshot
from hil.errors import ConfigError

DESC = load_description()
SNAP = Snapshot(3.05, 41.2, 12000.0, 11000.0, 9000.0, 8500.0)


def server(speed_mps: float = 0.0) -> tuple[UdsServer, DtcMemory]:
    mem = DtcMemory(DESC.dtcs)
    dids = {"part_number": DESC.part_number.encode(), "software_version": DESC.software_version.encode(),
            "ecu_mode": b"\x01\x01", "counters": struct.pack(">IIII", 300, 12, 40, 2)}  # fmt: skip
    return UdsServer(DESC, mem, dids.__getitem__, lambda: speed_mps), mem


def ask(srv: UdsServer, hexreq: str, now: float = 0.0, **kw) -> list[str]:
    return [r.hex() for _, r in srv.handle(bytes.fromhex(hexreq), now, **kw)]


def fail_for(mem: DtcMemory, code: str, seconds: float, t0: float = 0.0, dt: float = 0.01) -> None:
    for k in range(round(seconds / dt) + 1):
        mem.report(code, True, t0 + k * dt, SNAP)


def test_dtc_codes_go_on_the_wire_as_iso_14229_gives_them():
    assert dtc_number("C1012") == 0x501200 and dtc_code(0x501200) == "C1012"
    assert dtc_number("P0300") == 0x030000 and dtc_number("U3FFF") == 0xFFFF00
    for code in ("P0000", "C1234", "B2ABC", "U0100"):
        assert dtc_code(dtc_number(code)) == code


def test_a_dtc_confirms_after_its_debounce_heals_and_stays_confirmed():
    mem = DtcMemory(DESC.dtcs)
    d = DESC.dtc("C1012")
    assert mem.status("C1012") == CLEARED == 0x50
    fail_for(mem, "C1012", d.debounce_s - 0.02)  # not yet
    assert not mem.status("C1012") & CONFIRMED and mem.status("C1012") & 0x50 == 0
    fail_for(mem, "C1012", 0.03, t0=d.debounce_s - 0.02)  # the condition unbroken past the debounce
    st = mem.status("C1012")
    assert st == TEST_FAILED | TEST_FAILED_THIS_CYCLE | PENDING | CONFIRMED | 0x20, hex(st)
    assert mem.snapshot(d.number) == SNAP
    mem.report("C1012", False, 1.0, SNAP)  # healed: testFailed off, the rest stays
    assert mem.status("C1012") == st & ~TEST_FAILED
    mem.new_cycle()  # a run without the fault: pending and this-cycle go, confirmed stays
    mem.report("C1012", False, 0.0, SNAP)
    mem.new_cycle()
    assert mem.status("C1012") & 0x0F == CONFIRMED, hex(mem.status("C1012"))


def test_a_broken_condition_restarts_the_debounce():
    mem = DtcMemory(DESC.dtcs)
    d = DESC.dtc("C1015")
    for k in range(60):  # 0.6 s, but never 0.2 s at a stretch
        mem.report("C1015", k % 15 != 0, k * 0.01, SNAP)
    assert d.debounce_s == pytest.approx(0.2) and not mem.status("C1015") & CONFIRMED


def test_read_dtc_information_by_mask_count_snapshot_and_supported():
    srv, mem = server()
    fail_for(mem, "C1012", 0.2)
    assert ask(srv, "190108") == ["59017f010001"]  # one DTC confirmed; format 1 is ISO 14229-1
    assert ask(srv, "190208") == ["59027f5012002f"]
    assert ask(srv, "190a")[0] == "590a7f" + "5012002f" + "".join(f"50{c}0050" for c in ("13", "14", "15", "16"))
    (snap,) = ask(srv, "19045012000" + "1")
    assert snap.startswith("59045012002f0104"), snap
    got = parse_snapshot(bytes.fromhex(snap)[8:])
    assert got["t_s"] == pytest.approx(SNAP.t_s) and got["speed_mps"] == pytest.approx(SNAP.speed_mps)
    assert (got["cmd_left_Nm"], got["applied_right_Nm"]) == (12000.0, 8500.0)
    assert ask(srv, "1904501300" + "01") == ["59045013005" + "0"], "a DTC with no snapshot: its status alone"


def test_clear_answers_response_pending_then_clears():
    srv, mem = server()
    fail_for(mem, "C1012", 0.2)
    out = srv.handle(bytes.fromhex("14ffffff"), 10.0)
    assert [(t, r.hex()) for t, r in out] == [(10.0, "7f1478"), (pytest.approx(10.0 + DESC.clear_time_s), "54")]
    assert DESC.clear_time_s > DESC.p2_s, "the clear takes longer than P2: hence the response pending"
    assert ask(srv, "190208") == ["59027f"] and mem.status("C1012") == CLEARED
    assert ask(srv, "14501200")[-1] == "54" and ask(srv, "14123456") == ["7f1431"]  # one DTC; no such group


def test_read_data_by_identifier_one_and_several():
    srv, _ = server()
    assert ask(srv, "22f187") == ["62f187" + DESC.part_number.encode().hex()]
    assert ask(srv, "2201000101") == ["620100" + "0101" + "0101" + struct.pack(">IIII", 300, 12, 40, 2).hex()]
    assert ask(srv, "221234") == ["7f2231"]


@pytest.mark.parametrize("req, nrc", [
    ("31", "7f3111"),            # RoutineControl: not a service this ECU has
    ("1002ff", "7f1013"),        # a session request one byte too long
    ("1005", "7f1012"),          # no such session
    ("1101", "7f117f"),          # ECUReset in the default session
    ("1905", "7f1912"),          # a ReadDTCInformation sub-function it does not have
    ("1902", "7f1913"),          # by status mask, without the mask
    ("22f1", "7f2213"),          # half a DID
    ("3e01", "7f3e12"),
])  # fmt: skip
def test_negative_responses(req, nrc):
    srv, _ = server()
    assert ask(srv, req) == [nrc]


def test_ecu_reset_needs_the_extended_session_and_a_standing_aircraft():
    rolling, _ = server(speed_mps=20.0)
    assert ask(rolling, "1003")[0].startswith("5003") and ask(rolling, "1101") == ["7f1122"]
    standing, _ = server(speed_mps=0.0)
    assert ask(standing, "1003")[0] == "5003" + struct.pack(">HH", 50, 200).hex()  # P2 50 ms, P2* 2000 ms in 10 ms
    assert ask(standing, "1101") == ["5101"] and standing.session == 0x01


def test_suppressed_positive_responses_functional_requests_and_s3():
    srv, _ = server()
    assert ask(srv, "3e80") == [] and ask(srv, "3e00") == ["7e00"]
    assert ask(srv, "1083") == [] and srv.session == 0x03
    assert ask(srv, "31", functional=True) == [], "no negative answer to a functional request"
    srv.tick(0.0 + DESC.s3_s + 0.1)
    assert srv.session == 0x01, "the extended session ends S3 after the tester's last request"


def test_a_bad_description_is_one_line_naming_the_key(tmp_path):
    good = (load_description().source)
    text = open(good).read()
    for old, new, key in (("request_id = 0x7A0", "request_id = 0x800", "transport.request_id"),
                          ('code = "C1013"', 'code = "X1013"', "dtc[1].code"),
                          ("p2_ms = 50", "p2_ms = -5", "timing.p2_ms")):  # fmt: skip
        import tomllib

        with pytest.raises(ConfigError) as exc:
            parse_description(tomllib.loads(text.replace(old, new)), "d.toml")
        assert str(exc.value).startswith(f"d.toml: {key}: ") and "\n" not in str(exc.value), str(exc.value)
