"""The ICD (dbc/aog.dbc), its loader and the rig's codec.

Expected payloads are written out by hand from the ICD's layout; the CRC byte comes from a
bitwise CRC-8 written here, independent of crccheck and of hil.bus.e2e.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import warnings
from pathlib import Path

import can
import cantools
import pytest
from crccheck.crc import Crc8SaeJ1850
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.bus.codec import CodecError, RigCodec, camel_case
from hil.bus.dbc import DEFAULT_DBC, cycle_time_s, data_id, load_database
from hil.bus.e2e import crc8
from hil.errors import ConfigError
from tests.bus.crc_reference import crc8_j1850_bitwise


def with_crc(frame_id: int, payload7: str) -> bytes:
    """Seven hand-written payload bytes plus the CRC over the data id 0x0A00 + frame id."""
    body = bytes.fromhex(payload7)
    did = 0x0A00 + frame_id
    return body + bytes([crc8_j1850_bitwise(bytes([did & 0xFF, did >> 8]) + body)])


@pytest.fixture(scope="module")
def codec() -> RigCodec:
    return RigCodec()


# --- the DBC ----------------------------------------------------------------------------

ICD = {  # id, sender, receivers, cycle ms: ARCHITECTURE.md's table (BRAKE_TORQUE_CMD also to PLANT)
    "WHEEL_SPEEDS": (0x110, "PLANT", {"CTRL", "BECU"}, 10),
    "INERTIAL": (0x120, "PLANT", {"CTRL"}, 10),
    "RUNWAY_POSITION": (0x130, "PLANT", {"CTRL"}, 10),
    "PLANT_STATUS": (0x140, "PLANT", {"CTRL", "BECU"}, 100),
    "RUDDER_CMD": (0x210, "CTRL", {"PLANT"}, 10),
    "BRAKE_TORQUE_CMD": (0x220, "CTRL", {"BECU", "PLANT"}, 10),
    "CTRL_STATUS": (0x230, "CTRL", {"PLANT"}, 100),
    "BRAKE_STATUS": (0x310, "BECU", {"PLANT", "CTRL"}, 10),
}
ENUMS = {"Phase": 7, "Mode": 4, "Fault": 5}  # signal: number of named values


def test_dbc_loads_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        db = cantools.database.load_file(DEFAULT_DBC, strict=True)
        load_database()
    assert [n.name for n in db.nodes] == ["PLANT", "CTRL", "BECU"]
    assert db.buses[0].baudrate == 500_000


def test_cantools_dump_exits_0():
    proc = subprocess.run([sys.executable, "-m", "cantools", "dump", str(DEFAULT_DBC)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "BRAKE_STATUS" in proc.stdout and "WheelSpeedsCrc" in proc.stdout


def test_dbc_matches_the_icd_table():
    db = load_database()
    assert sorted(m.name for m in db.messages) == sorted(ICD)
    for m in db.messages:
        fid, sender, receivers, cycle_ms = ICD[m.name]
        assert (m.frame_id, m.senders, set(m.receivers), m.cycle_time) == (fid, [sender], receivers, cycle_ms), m.name
        assert (m.length, m.is_extended_frame, m.is_fd) == (8, False, False), m.name
        assert data_id(m) == 0x0A00 + fid and cycle_time_s(m) == cycle_ms / 1000
        prefix = camel_case(m.name)
        ctr, crc = m.get_signal_by_name(prefix + "Counter"), m.get_signal_by_name(prefix + "Crc")
        assert (ctr.start, ctr.length, crc.start, crc.length) == (48, 4, 56, 8), m.name
        for s in m.signals:
            assert s.byte_order == "little_endian", s.name
            assert s.comment, f"{s.name} has no CM_"
            assert s.minimum is not None and s.maximum is not None, s.name
            raw_lo = -(2 ** (s.length - 1)) if s.is_signed else 0
            raw_hi = 2 ** (s.length - 1) - 1 if s.is_signed else 2**s.length - 1
            # the DBC range must fit the bits, or strict encode would pass values the frame cannot hold
            assert raw_lo * s.scale - 1e-9 <= s.minimum and s.maximum <= raw_hi * s.scale + 1e-9, s.name
            if s.name in ENUMS:
                assert len(s.choices) == ENUMS[s.name] and s.maximum == ENUMS[s.name] - 1, s.name


def test_dbc_scaling_as_specified():
    db = load_database()
    spec = {  # signal: (start, length, signed, factor, unit)
        "NoseWheelSpeed": (0, 16, False, 0.005, "rad/s"), "RightMainWheelSpeed": (32, 16, False, 0.005, "rad/s"),
        "YawRate": (0, 16, True, 0.0001, "rad/s"), "LateralAccel": (32, 16, True, 0.001, "m/s^2"),
        "LateralPosition": (0, 16, True, 0.001, "m"), "Heading": (16, 16, True, 0.0001, "rad"),
        "GroundSpeed": (32, 16, False, 0.01, "m/s"), "SimTime": (0, 24, False, 0.001, "s"),
        "Phase": (24, 4, False, 1, None), "OnRunway": (28, 1, False, 1, None), "OverrunCount": (32, 16, False, 1, None),
        "RudderAngleCmd": (0, 16, True, 0.001, "deg"), "RightBrakeTorqueCmd": (16, 16, False, 2, "N*m"),
        "Mode": (0, 4, False, 1, None), "FaultFlags": (8, 8, False, 1, None), "SolveTimeUs": (16, 16, False, 1, "us"),
        "YawMomentCmd": (32, 16, True, 20, "N*m"), "AntiskidActiveRight": (33, 1, False, 1, None),
        "Fault": (36, 4, False, 1, None), "LeftBrakeTorqueApplied": (0, 16, False, 2, "N*m"),
    }  # fmt: skip
    signals = {s.name: s for m in db.messages for s in m.signals}
    for name, (start, length, signed, factor, unit) in spec.items():
        s = signals[name]
        assert (s.start, s.length, s.is_signed, s.scale, s.unit) == (start, length, signed, factor, unit), name


def test_load_database_errors_name_the_file(tmp_path):
    missing = tmp_path / "nope.dbc"
    with pytest.raises(ConfigError, match="nope.dbc"):
        load_database(missing)
    bad = tmp_path / "bad.dbc"
    bad.write_text('VERSION ""\nBO_ 272 X: 8 PLANT\n SG_ A : 0|16@1+ (1,0) [0|1] "" CTRL\n SG_ B : 8|16@1+ (1,0) [0|1] "" CTRL\n')
    with pytest.raises(ConfigError, match=r"bad\.dbc: dbc: expected a DBC file cantools can parse"):
        load_database(bad)  # overlapping signals: a warning in lax mode, an error here


def test_codec_rejects_a_dbc_without_e2e_fields(tmp_path):
    text = DEFAULT_DBC.read_text().replace(" SG_ RudderCmdCrc : 56|8@1+", " SG_ RudderCmdChecksum : 56|8@1+")
    text = text.replace("CM_ SG_ 528 RudderCmdCrc", "CM_ SG_ 528 RudderCmdChecksum")
    path = tmp_path / "no_crc.dbc"
    path.write_text(text)
    with pytest.raises(ConfigError, match=re.escape("RUDDER_CMD: RudderCmdCrc: expected an unsigned Intel signal at 56|8")):
        RigCodec(path)


# --- CRC --------------------------------------------------------------------------------


def test_reference_crc_is_sae_j1850():
    assert crc8_j1850_bitwise(b"123456789") == 0x4B  # the published check value
    assert Crc8SaeJ1850.calc(b"123456789") == 0x4B


@given(st.integers(0, 0xFFFF), st.binary(min_size=7, max_size=63))  # a classical frame's 7 bytes to an FD frame's 63
def test_crc8_matches_the_bitwise_reference(did, payload):
    expected = crc8_j1850_bitwise(bytes([did & 0xFF, did >> 8]) + payload)
    assert crc8(did, payload) == expected == Crc8SaeJ1850.calc(did.to_bytes(2, "little") + payload)


# --- byte-literal tables ----------------------------------------------------------------

TABLE = [  # message, values, counter, the 7 payload bytes by hand (CRC appended by with_crc)
    ("WHEEL_SPEEDS", {"NoseWheelSpeed": 10.0, "LeftMainWheelSpeed": 20.0, "RightMainWheelSpeed": 30.0}, 3, "d0 07 a0 0f 70 17 03"),
    ("WHEEL_SPEEDS", {"NoseWheelSpeed": 327.675, "LeftMainWheelSpeed": 0.0, "RightMainWheelSpeed": 0.005}, 15, "ff ff 00 00 01 00 0f"),
    ("INERTIAL", {"YawRate": -0.1, "LongitudinalAccel": -2.5, "LateralAccel": 0.3}, 15, "18 fc 3c f6 2c 01 0f"),
    ("INERTIAL", {"YawRate": -3.2768, "LongitudinalAccel": 32.767, "LateralAccel": 0.0}, 4, "00 80 ff 7f 00 00 04"),
    ("RUNWAY_POSITION", {"LateralPosition": 1.234, "Heading": -0.0123, "GroundSpeed": 72.0}, 0, "d2 04 85 ff 20 1c 00"),
    ("PLANT_STATUS", {"SimTime": 12.345, "Phase": 1, "OnRunway": 1, "CommandTimeout": 0, "OverrunCount": 2}, 7, "39 30 00 11 02 00 07"),
    ("PLANT_STATUS", {"SimTime": 16777.215, "Phase": 4, "OnRunway": 0, "CommandTimeout": 1, "OverrunCount": 65535}, 16, "ff ff ff 24 ff ff 00"),
    ("RUDDER_CMD", {"RudderAngleCmd": -5.5}, 9, "84 ea 00 00 00 00 09"),
    ("RUDDER_CMD", {"RudderAngleCmd": 30.0}, 0x1A, "30 75 00 00 00 00 0a"),
    ("BRAKE_TORQUE_CMD", {"LeftBrakeTorqueCmd": 10000, "RightBrakeTorqueCmd": 131070}, 1, "88 13 ff ff 00 00 01"),
    ("CTRL_STATUS", {"Mode": 1, "FaultFlags": 9, "SolveTimeUs": 1234, "YawMomentCmd": -20000}, 2, "01 09 d2 04 18 fc 02"),
    ("BRAKE_STATUS", {"LeftBrakeTorqueApplied": 8000, "RightBrakeTorqueApplied": 7998, "AntiskidActiveLeft": 1,
                      "AntiskidActiveRight": 0, "Fault": 3}, 14, "a0 0f 9f 0f 31 00 0e"),
]  # fmt: skip


@pytest.mark.parametrize("name, values, counter, payload7", TABLE)
def test_encode_gives_the_hand_written_bytes(codec, name, values, counter, payload7):
    msg = codec.encode(name, values, counter)
    expected = with_crc(codec.frame_id(name), payload7)
    assert bytes(msg.data) == expected, f"{name}: {bytes(msg.data).hex(' ')} != {expected.hex(' ')}"
    assert (msg.arbitration_id, msg.is_extended_id, msg.is_fd, msg.dlc) == (codec.frame_id(name), False, False, 8)


@pytest.mark.parametrize("name, values, counter, payload7", TABLE)
def test_decode_of_the_hand_written_bytes(codec, name, values, counter, payload7):
    d = codec.decode(can.Message(arbitration_id=codec.frame_id(name), is_extended_id=False, data=with_crc(codec.frame_id(name), payload7)))
    assert (d.name, d.reason, d.crc_ok, d.dlc_ok, d.counter) == (name, None, True, True, counter & 0xF)
    assert d.values.keys() == values.keys()
    for k, v in values.items():
        assert d.values[k] == pytest.approx(v, abs=1e-9), k
    assert d.values == codec.quantise(name, values)


# --- round trips and quantise -----------------------------------------------------------


def _signals(codec: RigCodec, name: str):
    m = codec.db.get_message_by_name(name)
    return [m.get_signal_by_name(s) for s in codec.signal_names(name)]


def _in_range(sig) -> st.SearchStrategy:
    values = st.floats(sig.minimum, sig.maximum, allow_nan=False) | st.sampled_from([sig.minimum, sig.maximum])
    if float(sig.scale).is_integer():
        values |= st.integers(math.ceil(sig.minimum), math.floor(sig.maximum))
    return values


def _anything(sig) -> st.SearchStrategy:
    span = sig.maximum - sig.minimum
    edge = st.sampled_from([sig.minimum, sig.maximum]).flatmap(lambda e: st.floats(e - sig.scale, e + sig.scale))
    tol = abs(sig.scale) * 1e-6  # cantools' own slack at the range limits
    slack = st.sampled_from([sig.minimum - tol / 2, sig.maximum + tol / 2, sig.minimum - 2 * tol, sig.maximum + 2 * tol])
    return st.floats(sig.minimum - span, sig.maximum + span) | edge | slack | st.just(math.nan) | st.just(math.inf)


def _message_values(codec, name, strategy):
    return st.fixed_dictionaries({s.name: strategy(s) for s in _signals(codec, name)})


NAMES = list(ICD)


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_round_trip_over_full_ranges(codec, name, data):
    values = data.draw(_message_values(codec, name, _in_range))
    counter = data.draw(st.integers(0, 1000))
    d = codec.decode(codec.encode(name, values, counter))
    assert d.reason is None and d.counter == counter % 16
    assert d.values == codec.quantise(name, values)  # exactly, floats bit for bit
    for s in _signals(codec, name):
        assert abs(d.values[s.name] - values[s.name]) <= s.scale / 2 * (1 + 1e-9), s.name


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_quantise_rejects_exactly_what_cantools_rejects(codec, name, data):
    values = data.draw(_message_values(codec, name, _anything))
    m = codec.db.get_message_by_name(name)
    prefix = camel_case(name)
    try:
        raw = m.decode(m.encode({**values, prefix + "Counter": 0, prefix + "Crc": 0}, strict=True), decode_choices=False)
        expected = {k: raw[k] for k in values}
    except Exception:  # noqa: BLE001 - any refusal by cantools
        expected = None
    if expected is None:
        with pytest.raises(CodecError):
            codec.quantise(name, values)
        with pytest.raises(CodecError):
            codec.encode(name, values, 0)
    else:
        assert codec.quantise(name, values) == expected


# --- rejected values --------------------------------------------------------------------

RUDDER = {"RudderAngleCmd": 1.0}


@pytest.mark.parametrize(
    "values, pattern",
    [
        ({"RudderAngleCmd": 40.0}, r"RUDDER_CMD: RudderAngleCmd: expected a value in \[-32.768, 32.767\] deg, got 40.0"),
        ({"RudderAngleCmd": math.nan}, r"RUDDER_CMD: RudderAngleCmd: .* got nan"),
        ({"RudderAngleCmd": "left"}, r"RUDDER_CMD: RudderAngleCmd: expected an int or float, got 'left'"),
        ({"RudderAngleCmd": 1.0, "Rudder": 2.0}, r"RUDDER_CMD: Rudder: expected one of the signals RudderAngleCmd, got 2.0"),
        ({}, r"RUDDER_CMD: RudderAngleCmd: expected a value for every signal"),
        ({"RudderAngleCmd": 1.0, "RudderCmdCounter": 3}, r"RUDDER_CMD: RudderCmdCounter: expected no value: the codec sets"),
    ],
)
def test_encode_and_quantise_reject_bad_values_naming_the_signal(codec, values, pattern):
    with pytest.raises(CodecError, match=pattern):
        codec.encode("RUDDER_CMD", values, 0)
    with pytest.raises(CodecError, match=pattern):
        codec.quantise("RUDDER_CMD", values)


def test_undefined_enum_value_and_flag_are_rejected(codec):
    with pytest.raises(CodecError, match="PLANT_STATUS: Phase"):
        codec.encode("PLANT_STATUS", {"SimTime": 0.0, "Phase": 7, "OnRunway": 1, "CommandTimeout": 0, "OverrunCount": 0}, 0)
    with pytest.raises(CodecError, match="CTRL_STATUS: FaultFlags"):
        codec.encode("CTRL_STATUS", {"Mode": 0, "FaultFlags": 64, "SolveTimeUs": 0, "YawMomentCmd": 0}, 0)


def test_unknown_message_and_bad_counter(codec):
    with pytest.raises(CodecError, match="codec: message: expected one of WHEEL_SPEEDS"):
        codec.encode("RUDDER", RUDDER, 0)
    with pytest.raises(CodecError, match="RUDDER_CMD: RudderCmdCounter: expected an int"):
        codec.encode("RUDDER_CMD", RUDDER, 1.5)
    assert issubclass(CodecError, ValueError)


# --- received frames: classified, never raising -----------------------------------------


def _frame(codec, **kw) -> can.Message:
    good = codec.encode("RUDDER_CMD", RUDDER, 5)
    fields = dict(arbitration_id=good.arbitration_id, is_extended_id=False, data=bytes(good.data))
    return can.Message(**{**fields, **kw})


def test_flipped_payload_bit_is_a_crc_failure(codec):
    good = codec.decode(_frame(codec))
    assert good.ok and good.values == codec.quantise("RUDDER_CMD", RUDDER)
    for bit in range(64):
        data = bytearray(_frame(codec).data)
        data[bit // 8] ^= 1 << (bit % 8)
        d = codec.decode(_frame(codec, data=bytes(data)))
        assert (d.reason, d.crc_ok, d.dlc_ok, d.values) == ("crc", False, True, {}), f"bit {bit}"


def test_same_payload_under_another_id_fails_the_crc(codec):
    """The data id in the CRC catches a frame sent under the wrong id with a matching layout."""
    frame = codec.encode("WHEEL_SPEEDS", {"NoseWheelSpeed": 1.0, "LeftMainWheelSpeed": 1.0, "RightMainWheelSpeed": 1.0}, 1)
    d = codec.decode(can.Message(arbitration_id=0x120, is_extended_id=False, data=frame.data))
    assert (d.name, d.reason) == ("INERTIAL", "crc")


@pytest.mark.parametrize(
    "kw, reason",
    [
        (dict(arbitration_id=0x7FF), "unknown_id"),
        (dict(is_extended_id=True), "unknown_id"),  # 0x210 as a 29-bit id is another frame
        (dict(is_error_frame=True), "unknown_id"),
        (dict(data=b"\x01\x02\x03"), "dlc"),
        (dict(data=b""), "dlc"),
        (dict(is_remote_frame=True, data=None, dlc=8), "dlc"),
        (dict(is_fd=True), "dlc"),
    ],
)
def test_bad_frames_are_classified(codec, kw, reason):
    d = codec.decode(_frame(codec, **kw))
    assert d.reason == reason and d.values == {} and not d.ok
    assert (d.name is None) == (reason == "unknown_id")


@settings(max_examples=500, deadline=None)
@given(st.sampled_from([0x110, 0x120, 0x130, 0x140, 0x210, 0x220, 0x230, 0x310, 0x0, 0x7FF]), st.binary(max_size=8))
def test_decode_never_raises(codec, frame_id, data):
    d = codec.decode(can.Message(arbitration_id=frame_id, is_extended_id=False, data=data))
    assert d.reason in (None, "unknown_id", "dlc", "crc", "decode", "range")
    assert d.ok == (d.reason is None) and (not d.ok or d.crc_ok)


def test_lookups(codec):
    assert codec.message_names() == tuple(ICD)
    assert codec.cycle_time_s("PLANT_STATUS") == 0.1 and codec.frame_id("BRAKE_STATUS") == 0x310
    assert codec.senders("BRAKE_TORQUE_CMD") == ("CTRL",) and codec.receivers("BRAKE_TORQUE_CMD") == ("BECU", "PLANT")
    assert codec.signal_names("RUDDER_CMD") == ("RudderAngleCmd",) and codec.data_id("RUDDER_CMD") == 0x0C10
    assert Path(DEFAULT_DBC).name == "aog.dbc" and Path(DEFAULT_DBC).is_file()
