"""CAN FD through a signal map (``dbc/examples/supplier_ecu_fd.dbc`` and its map): 16-, 12- and
64-byte FD frames, the bit-rate switch as the DBC's CANFD_BRS says, 29-bit ids, the CRC over
every other byte; a bus opened for FD wherever the codec carries FD; and the whole rig on it, a
lockstep ``hil run --signal-map`` equal to ``hil sil --signal-map`` exactly, its bus.mf4 decoded
by asammdf to its bus.log, its frames judged by hil check's own code."""

from __future__ import annotations

import functools
import json

import can
import cantools
import pytest

from hil.bus.adapters import fd_spec
from hil.bus.codec import EFF_FLAG, load_codec
from hil.bus.dbc import shipped
from hil.bus.health import BusCheck, CheckConfig, table
from hil.bus.load import fd_frame_bits, frame_bits, worst_case_load
from hil.bus.transport import parse_bus_spec
from hil.errors import ConfigError
from tests.bus.crc_reference import crc8_j1850_bitwise  # the independent CRC the codec is checked by
from tests.conftest import hil as _hil
from tests.metrics_equal import metrics_differ

FD_MAP = shipped("examples") / "supplier_ecu_fd.toml"
FD_DBC = shipped("examples") / "supplier_ecu_fd.dbc"
hil = functools.partial(_hil, timeout=900)

SAMPLES = {
    "WHEEL_SPEEDS": {"NoseWheelSpeed": 123.455, "LeftMainWheelSpeed": 0.0, "RightMainWheelSpeed": 327.675},
    "BRAKE_TORQUE_CMD": {"LeftBrakeTorqueCmd": 131070.0, "RightBrakeTorqueCmd": 12.5},
    "BRAKE_STATUS": {"LeftBrakeTorqueApplied": 4000.5, "RightBrakeTorqueApplied": 0.0, "AntiskidActiveLeft": 1,
                     "AntiskidActiveRight": 0, "Fault": 2},
}  # fmt: skip
# (message, physical name, 29-bit, length, bit-rate switch), as supplier_ecu_fd.dbc has them
ON_WIRE = [("WHEEL_SPEEDS", "WHL_SPD_FD", 0x0A0, False, 16, False), ("BRAKE_TORQUE_CMD", "BSCU_CMD_FD", 0x18FF11A0, True, 12, True),
           ("BRAKE_STATUS", "BSCU_STAT_FD", 0x18FF21A0, True, 64, True)]  # fmt: skip


@pytest.fixture(scope="module")
def codec():
    return load_codec(None, FD_MAP)


@pytest.mark.parametrize("name, physical, ident, extended, length, brs", ON_WIRE)
def test_a_mapped_fd_message_goes_as_the_supplier_dbc_defines_it(codec, name, physical, ident, extended, length, brs):
    frame = codec.encode(name, SAMPLES[name], counter=37)
    assert (frame.arbitration_id, frame.is_extended_id, frame.is_fd, frame.bitrate_switch, frame.dlc, len(frame.data)) == (
        ident, extended, True, brs, length, length), frame
    # the supplier's DBC alone reads it: its names, its scaling, the counter advanced mod 256
    sup = cantools.database.load_file(str(FD_DBC)).get_message_by_name(physical)
    got = sup.decode(bytes(frame.data), decode_choices=False)
    alive, crc_signal = {"WHEEL_SPEEDS": ("WhlSpd_Alive", "WhlSpd_Crc"), "BRAKE_TORQUE_CMD": ("TrqCmd_Alive", "TrqCmd_Crc"),
                         "BRAKE_STATUS": ("BSCU_Alive", "BSCU_Crc")}[name]  # fmt: skip
    assert got[alive] % 16 == 37 % 16, got
    crc_byte = sup.get_signal_by_name(crc_signal).start // 8
    rest = bytes(frame.data[:crc_byte]) + bytes(frame.data[crc_byte + 1:])
    data_id = codec.data_id(name)
    assert got[crc_signal] == crc8_j1850_bitwise(bytes([data_id & 0xFF, data_id >> 8]) + rest), f"the CRC over {len(rest)} bytes"
    back = codec.decode(frame)
    assert back.ok and back.values == codec.quantise(name, SAMPLES[name]), back


def test_a_frame_of_another_kind_than_the_dbcs_is_rejected_not_taken(codec):
    good = codec.encode("BRAKE_STATUS", SAMPLES["BRAKE_STATUS"], counter=3)
    classical = can.Message(arbitration_id=good.arbitration_id, is_extended_id=True, is_fd=False, data=bytes(good.data[:8]))
    assert codec.decode(classical).reason == "dlc"
    short = can.Message(arbitration_id=good.arbitration_id, is_extended_id=True, is_fd=True, data=bytes(good.data[:32]))
    assert codec.decode(short).reason == "dlc"
    flipped = bytearray(good.data)
    flipped[63] ^= 0x01  # the last byte of 64 is under the CRC too
    assert codec.decode(can.Message(arbitration_id=good.arbitration_id, is_extended_id=True, is_fd=True, data=flipped)).reason == "crc"
    # a 29-bit frame with the number of the rig's 11-bit INERTIAL (0x120) is not INERTIAL
    inertial = codec.encode("INERTIAL", {"YawRate": 0.0, "LongitudinalAccel": 0.0, "LateralAccel": 0.0}, counter=1)
    assert codec.decode(inertial).ok and not inertial.is_fd
    other = can.Message(arbitration_id=inertial.arbitration_id, is_extended_id=True, data=bytes(inertial.data))
    assert codec.decode(other).reason == "unknown_id"
    assert codec.frame_id("BRAKE_STATUS") == 0x18FF21A0 | EFF_FLAG


def test_the_bus_is_opened_for_fd_and_a_spec_against_it_is_one_error(codec):
    assert dict(fd_spec(parse_bus_spec("udp_multicast:239.74.163.9"), codec).options)["fd"] is True
    assert fd_spec(parse_bus_spec("socketcan:vcan0"), load_codec()) == parse_bus_spec("socketcan:vcan0")  # no FD, untouched
    with pytest.raises(ConfigError, match=r"^--bus: fd: expected fd=true: WHEEL_SPEEDS, BRAKE_TORQUE_CMD, BRAKE_STATUS are CAN FD"):
        fd_spec(parse_bus_spec("socketcan:vcan0,fd=false"), codec)
    with pytest.raises(ConfigError, match=r"data_bitrate: expected the DBC's data bitrate, 2000000 bit/s"):
        fd_spec(parse_bus_spec("socketcan:vcan0,data_bitrate=5000000"), codec)
    p = hil("check", "--bus", "virtual:x,fd=false", "--signal-map", str(FD_MAP), "--duration", "0.2")
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and "fd: expected fd=true" in lines[0], (p.returncode, p.stderr)


def test_fd_frames_count_their_data_phase_at_the_data_rate():
    # by hand (ISO 11898-1:2015, worst-case stuffing): 11-bit, 8 bytes: arbitration 17 + 4 stuff,
    # tail 12; data 1 + 4 + 64 = 69 + 17 stuff, stuff count 4, CRC 17 + 6 fixed stuff, delimiter 1
    assert fd_frame_bits(8) == (33, 114)
    # 29-bit, 64 bytes: arbitration 36 + 8, tail 12; data 517 + 129, 4 + CRC 21 + 7 + 1
    assert fd_frame_bits(64, extended=True) == (56, 679)
    db = cantools.database.load_file(str(FD_DBC))
    rows = {r.name: r for r in worst_case_load(db, 500_000)[1]}
    assert rows["BSCU_STAT_FD"].bits == pytest.approx(56 + 679 * 500_000 / 2_000_000)  # the switch: 4x faster data
    assert rows["WHL_SPD_FD"].bits == pytest.approx(sum(fd_frame_bits(16)))  # CANFD_BRS 0: all at 500 kbit/s
    assert rows["BSCU_STAT_FD"].bits < 2 * frame_bits(8, extended=True), "64 bytes switched cost less than two classical frames"


@pytest.mark.bus
@pytest.mark.slow
def test_lockstep_rig_on_an_fd_supplier_dbc_equals_sil_through_the_map(tmp_path, codec):
    from tests.recording.test_mf4 import assert_same

    run_out, sil_out = tmp_path / "run", tmp_path / "sil"
    p = hil("run", "--bus", "udp_multicast", "--mode", "lockstep", "--controller", "lqr", "--signal-map", str(FD_MAP),
            "--out", str(run_out))  # fmt: skip
    assert p.returncode == 0, (p.stdout[-1500:], p.stderr[-2000:])
    hil("sil", "--scenario", "paper-0.9-0.3", "--controller", "lqr", "--brakes", "ecu", "--signal-map", str(FD_MAP),
        "--no-plot", "--out", str(sil_out), ok=True)  # fmt: skip
    bus = json.loads((run_out / "metrics.json").read_text())
    sil = json.loads((sil_out / "metrics.json").read_text())
    diff = metrics_differ(sil, bus)
    assert not diff, f"lockstep on the FD supplier DBC differs from hil sil --signal-map in {diff}"
    with can.LogReader(str(run_out / "bus.log")) as reader:
        frames = list(reader)
    bad = [d for d in map(codec.decode, frames) if not d.ok]
    assert len(frames) > 10000 and not bad, f"{len(bad)} of {len(frames)} frames fail: {bad[:3]}"
    kinds = {(f.arbitration_id, f.is_extended_id, f.is_fd, f.bitrate_switch, len(f.data)) for f in frames}
    for _, _, ident, extended, length, brs in ON_WIRE:  # as the DBC says, through the log and back
        assert (ident, extended, True, brs, length) in kinds, sorted(kinds)
    # bus.mf4 carries the FD frames, with the bus's own DBC (bus.dbc) embedded, asammdf decodes them
    assert_same(run_out, run_out / "bus.dbc")
    (run_out / "bus.mf4").unlink()  # as after a kill: hil export remakes it, finding bus.dbc itself
    p = hil("export", str(run_out), "--mf4")
    assert p.returncode == 0 and "bus.dbc embedded" in p.stdout, (p.stdout, p.stderr)
    assert_same(run_out, run_out / "bus.dbc")
    # hil check's judge on the run's frames: every FD message named as such, every frame sound (a
    # lockstep run is faster than the DBC's cycle, so its rates are not judged here)
    check = BusCheck(codec, CheckConfig(duration_s=frames[-1].timestamp - frames[0].timestamp))
    for f in frames:
        check.observe(f)
    report = check.report("bus.log")
    text = table(report)
    for name, physical, ident, extended, length, brs in ON_WIRE:
        m = next(m for m in report.messages if m.name == name)
        assert m.frame == f"CAN FD{' BRS' if brs else ''} {length} B" and m.frames > 1000, m
        assert m.crc_errors == m.dlc_errors == m.decode_errors == 0, m
        # the ECU's counter runs on from its start-barrier announcements into the run: one break there
        assert m.counter_errors == (1 if name == "BRAKE_STATUS" else 0), m
        line = next(line for line in text.splitlines() if line.startswith(name))
        assert physical in line and m.frame in line and (f"0x{ident:08X}x" if extended else f"0x{ident:03X}") in line, line
