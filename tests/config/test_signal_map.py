"""Signal maps: the rig's logical names on another DBC (``dbc/examples/supplier_ecu.dbc`` and its
map). Every bad map is one line naming file, key and value; frames through the map are the
supplier DBC's frames, read back by cantools on that DBC alone, with its CRC (computed here by a
bitwise reference) and its counter; and the whole rig runs on it: ``hil sil --signal-map`` is
close to plain ``hil sil`` and equals a lockstep ``hil run --signal-map`` exactly.
"""

from __future__ import annotations

import functools
import json
import shutil
from pathlib import Path

import can
import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.bus.codec import RigCodec, load_codec
from hil.bus.dbc import DEFAULT_DBC, shipped
from hil.bus.e2e import E2EStatus, MessageSupervisor, SMState
from hil.errors import ConfigError
from tests.bus.crc_reference import crc8_j1850_bitwise  # the independent CRC the codec is checked by
from tests.conftest import hil as _hil
from tests.metrics_equal import metrics_differ

EXAMPLES = shipped("examples")  # through the package, as an installed rig finds them
MAP = EXAMPLES / "supplier_ecu.toml"
SUPPLIER_DBC = EXAMPLES / "supplier_ecu.dbc"

hil = functools.partial(_hil, timeout=900, ok=True)  # a failed run shows its nodes' logs

@pytest.fixture(scope="module")
def codec() -> RigCodec:
    return load_codec(None, MAP)

@pytest.fixture(scope="module")
def supplier():
    return cantools.database.load_file(SUPPLIER_DBC, strict=True)

# --- the map as read ---------------------------------------------------------------------

def test_the_example_map_puts_every_rig_message_but_plant_status_on_the_supplier_dbc(codec, supplier):
    rig = RigCodec()
    # the rig's messages, then the restbus's (tests/config/test_restbus.py)
    assert codec.message_names() == rig.message_names() + codec.restbus_names()
    m = codec.signal_map
    assert m.kept == ("PLANT_STATUS",) and m.dbc == SUPPLIER_DBC.resolve()
    for name in rig.message_names():
        assert codec.signal_names(name) == rig.signal_names(name), name  # the rig's names, unchanged
        assert (codec.senders(name), codec.receivers(name)) == (rig.senders(name), rig.receivers(name)), name
        assert codec.cycle_time_s(name) == rig.cycle_time_s(name), name
        if name == "PLANT_STATUS":
            assert (codec.frame_id(name), codec.physical_name(name)) == (0x140, "PLANT_STATUS")
        else:
            phys = supplier.get_message_by_name(codec.physical_name(name))
            assert codec.frame_id(name) == phys.frame_id != rig.frame_id(name), name
    assert codec.e2e("CTRL_STATUS").counter_signal is None and codec.e2e("CTRL_STATUS").crc_signal is None
    assert codec.e2e("BRAKE_STATUS").data_id == 17056  # from the DBC's E2EDataId, the map gives none

# --- bad maps ------------------------------------------------------------------------------

def variant(tmp_path: Path, map_edits=(), dbc_edits=()) -> Path:
    text, dbc = MAP.read_text(), SUPPLIER_DBC.read_text()
    for old, new in map_edits:
        assert old in text, old
        text = text.replace(old, new)
    for old, new in dbc_edits:
        assert old in dbc, old
        dbc = dbc.replace(old, new)
    (tmp_path / "supplier_ecu.dbc").write_text(dbc)
    path = tmp_path / "map.toml"
    path.write_text(text)
    return path

BAD_MAPS = {  # case: (map edits, DBC edits, key named, value named)
    "unknown rig message": ([("[messages.WHEEL_SPEEDS", "[messages.WHEEL_SPEED")], [], "messages.WHEEL_SPEED", "'WHEEL_SPEED'"),
    "unknown rig signal": ([("NoseWheelSpeed =", "NoseWheelSped =")], [], "messages.WHEEL_SPEEDS.signals.NoseWheelSped", "'NoseWheelSped'"),
    "signal not in the DBC": ([('"WhlSpd_Nose"', '"WhlSpd_Nos"')], [], "messages.WHEEL_SPEEDS.signals.NoseWheelSpeed", "'WhlSpd_Nos'"),
    "rig signal unmapped": ([('RightMainWheelSpeed = "WhlSpd_RM"\n', "")], [], "messages.WHEEL_SPEEDS.signals", "RightMainWheelSpeed"),
    "message not in the DBC": ([('message = "IRS_DATA"', 'message = "IRS"')], [], "messages.INERTIAL.message", "'IRS'"),
    "scale too fine for the range": ([], [("IRS_YawRate : 0|16@1- (0.0002,0) [-6.5536|6.5534]",
                                           "IRS_YawRate : 0|16@1- (0.00005,0) [-1.6384|1.63835]")],
                                     "messages.INERTIAL.signals.YawRate", "[-1.6384, 1.63835]"),
    "unit": ([], [('[-6.5536|6.5534] "rad/s" FCC', '[-6.5536|6.5534] "deg/s" FCC')], "messages.INERTIAL.signals.YawRate", "deg/s"),
    "enum scaled": ([], [("FCC_Mode : 0|4@1+ (1,0) [0|3]", "FCC_Mode : 0|4@1+ (2,0) [0|6]")], "messages.CTRL_STATUS.signals.Mode", "(2,0)"),
    "counter modulo": ([("modulo = 256 }\ncrc = { signal = \"NAV_Chk\"", "modulo = 15 }\ncrc = { signal = \"NAV_Chk\"")], [],
                       "messages.RUNWAY_POSITION.counter.modulo", "15"),
    "no counter where the rig pairs by it": ([('counter = { signal = "BSCU_Alive", modulo = 256 }', 'counter = "none"')], [],
                                             "messages.BRAKE_STATUS.counter", "'none'"),
    "crc algorithm": ([('algorithm = "crc8_sae_j1850", data_id = 0x11A0', 'algorithm = "crc16", data_id = 0x11A0')], [],
                      "messages.RUDDER_CMD.crc.algorithm", "'crc16'"),
    "crc not a byte": ([('crc = { signal = "WhlSpd_Crc"', 'crc = { signal = "WhlSpd_Quality"')], [],
                       "messages.WHEEL_SPEEDS.crc.signal", "WhlSpd_Quality"),
    "data id": ([("data_id = 0x10A0", "data_id = 0x1FFFF")], [], "messages.WHEEL_SPEEDS.crc.data_id", "131071"),
    "crc key missing": ([('crc = "none"\n', "")], [], "messages.CTRL_STATUS.crc", "no such key"),
    "unmapped DBC signal without a value": ([("fixed = { IRS_Mode = 1 }\n", "")], [], "messages.INERTIAL.fixed.IRS_Mode", "'none'"),
    "fixed value out of range": ([("IRS_Mode = 1", "IRS_Mode = 99")], [], "messages.INERTIAL.fixed.IRS_Mode", "99"),
    "sender": ([('PLANT = "SIM"\nCTRL = "FCC"', 'PLANT = "FCC"\nCTRL = "SIM"')], [], "messages.WHEEL_SPEEDS.message", "SIM = CTRL"),
    "cycle time": ([], [('BA_ "GenMsgCycleTime" BO_ 176 10;', 'BA_ "GenMsgCycleTime" BO_ 176 20;')], "messages.INERTIAL.message", "20 ms"),
    "kept message collides": ([], [("BO_ 1696 BSCU_DIAG", "BO_ 320 BSCU_DIAG"), ("BO_ 1696 1000", "BO_ 320 1000")],
                              "messages.PLANT_STATUS", "'BSCU_DIAG'"),
    "two rig messages on one": ([('message = "BSCU_CMD"', 'message = "FCC_RUD"')], [], "messages.BRAKE_TORQUE_CMD.message", "RUDDER_CMD has it"),
    "unknown key": ([('dbc = "supplier_ecu.dbc"', 'dbc = "supplier_ecu.dbc"\nbus = "can0"')], [], "bus", "'bus'"),
    "unknown node": ([('BECU = "BSCU"', 'BECU = "ABS"')], [], "nodes.BECU", "'ABS'"),
    "toml": ([], [], "toml", ""),  # made below: a syntax error
}  # fmt: skip

@pytest.mark.parametrize("case", list(BAD_MAPS))
def test_a_bad_map_is_one_line_naming_file_key_and_value(tmp_path, case):
    map_edits, dbc_edits, key, value = BAD_MAPS[case]
    path = variant(tmp_path, map_edits, dbc_edits)
    if case == "toml":
        path.write_text(path.read_text() + "\n[messages.X\n")
    with pytest.raises(ConfigError) as info:
        load_codec(None, path)
    text = str(info.value)
    assert text.startswith(f"{path}: {key}") and ": expected " in text and "\n" not in text, f"{case}: {text}"
    assert value in text, f"{case}: {value!r} not in {text}"

def test_the_map_names_a_dbc_that_must_exist_and_parse(tmp_path):
    path = variant(tmp_path, [('dbc = "supplier_ecu.dbc"', 'dbc = "nope.dbc"')])
    with pytest.raises(ConfigError, match=r"nope\.dbc: file: expected an existing DBC file"):
        load_codec(None, path)
    with pytest.raises(ConfigError, match=r"missing\.toml: file: expected an existing signal map"):
        load_codec(None, tmp_path / "missing.toml")

def test_hil_sil_with_a_bad_map_exits_2_with_one_line(tmp_path):
    path = variant(tmp_path, [("NoseWheelSpeed =", "NoseWheelSped =")])
    p = _hil("sil", "--scenario", "paper-0.9-0.3", "--signal-map", str(path), "--out", str(tmp_path / "o"), timeout=120)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "messages.WHEEL_SPEEDS.signals.NoseWheelSped" in p.stderr and str(path) in p.stderr, p.stderr

# --- frames through the map ---------------------------------------------------------------

def _in_range(sig):
    lo, hi = sig.minimum, sig.maximum
    if sig.scale == 1 and sig.offset == 0:
        return st.integers(int(lo), int(hi))
    return st.floats(lo, hi, allow_nan=False)

@pytest.mark.parametrize("name", RigCodec().message_names())
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_round_trip_through_the_map_is_the_supplier_frame(codec, supplier, name, data):
    logical = codec.db.get_message_by_name(name)
    values = data.draw(st.fixed_dictionaries({s.name: _in_range(s) for s in logical.signals if s.name in codec.signal_names(name)}))
    counter = data.draw(st.integers(0, 15))
    frame = codec.encode(name, values, counter)
    d = codec.decode(frame)
    assert d.reason is None and d.counter == (None if name == "CTRL_STATUS" else counter), d
    assert d.values == codec.quantise(name, values)  # bit for bit
    if name == "PLANT_STATUS":
        return  # kept from the rig's DBC: tests/bus/test_codec.py holds its bytes
    # the supplier's DBC alone, by its own names, reads what the rig meant
    phys = supplier.get_message_by_name(codec.physical_name(name))
    assert frame.arbitration_id == phys.frame_id
    raw = phys.decode(bytes(frame.data), decode_choices=False)
    sig_map = dict(codec.signal_map.messages[[m.logical for m in codec.signal_map.messages].index(name)].signals)
    for logical_name, phys_name in sig_map.items():
        assert raw[phys_name] == d.values[logical_name], (logical_name, phys_name)
    e2e = codec.e2e(name)
    if e2e.crc_signal is not None:
        others = bytes(frame.data[: e2e.crc_byte] + frame.data[e2e.crc_byte + 1 :])
        expected = crc8_j1850_bitwise(bytes([e2e.data_id & 0xFF, e2e.data_id >> 8]) + others)
        assert raw[e2e.crc_signal] == frame.data[e2e.crc_byte] == expected
    if e2e.counter_signal is not None:
        assert raw[e2e.counter_signal] % 16 == counter

def test_a_modulo_256_counter_counts_to_255_on_the_wire(codec, supplier):
    phys = supplier.get_message_by_name("BSCU_STAT")
    values = {"LeftBrakeTorqueApplied": 4000.0, "RightBrakeTorqueApplied": 8000.0, "AntiskidActiveLeft": 0, "AntiskidActiveRight": 1, "Fault": 0}
    c = load_codec(None, MAP)  # its own send state
    wire = [phys.decode(bytes(c.encode("BRAKE_STATUS", values, k & 0xF).data))["BSCU_Alive"] for k in range(600)]
    assert wire == [k % 256 for k in range(600)], wire[250:260]
    sup = MessageSupervisor(0.01)
    statuses = {sup.receive(c.decode(c.encode("BRAKE_STATUS", values, k & 0xF)).counter, True, True, k * 0.01) for k in range(600)}
    assert statuses == {E2EStatus.OK} and sup.valid

def test_a_corrupt_supplier_frame_is_a_crc_reject(codec):
    frame = codec.encode("WHEEL_SPEEDS", {"NoseWheelSpeed": 50.0, "LeftMainWheelSpeed": 49.0, "RightMainWheelSpeed": 48.0}, 3)
    frame.data[4] ^= 0x01
    d = codec.decode(frame)
    assert (d.reason, d.crc_ok, d.counter) == ("crc", False, 3)

def test_a_message_without_e2e_is_supervised_by_age_alone(codec):
    values = {"Mode": 1, "FaultFlags": 0, "SolveTimeUs": 300, "YawMomentCmd": -4000.0}
    frames = [codec.encode("CTRL_STATUS", values, k & 0xF) for k in range(20)]
    assert len({bytes(f.data) for f in frames}) == 1  # no counter: every frame the same bytes
    sup = MessageSupervisor(codec.cycle_time_s("CTRL_STATUS"))
    got = [sup.receive(d.counter, d.crc_ok, d.dlc_ok, 0.1 * k) for k, d in enumerate(map(codec.decode, frames))]
    assert set(got) == {E2EStatus.OK} and sup.state is SMState.VALID, got
    assert sup.check(2.0 + 0.35) is E2EStatus.NO_NEW_DATA  # but it still goes stale
    assert sup.counts["repeated"] == 0

def test_quantisation_follows_the_supplier_scaling(codec):
    rig = RigCodec()
    v = {"YawRate": 0.12345, "LongitudinalAccel": -1.2345, "LateralAccel": 0.3333}
    assert rig.quantise("INERTIAL", v)["YawRate"] == pytest.approx(0.1234, abs=1e-12)
    assert codec.quantise("INERTIAL", v)["YawRate"] == pytest.approx(0.1234, abs=1e-12)  # 0.0002 steps
    assert codec.quantise("INERTIAL", v)["LongitudinalAccel"] == pytest.approx(-1.234, abs=1e-12)  # 0.002 steps
    assert rig.quantise("INERTIAL", v)["LateralAccel"] == pytest.approx(0.333)
    assert codec.quantise("INERTIAL", v)["LateralAccel"] == pytest.approx(0.334)

# --- the rig on the supplier DBC ----------------------------------------------------------

@pytest.mark.slow
def test_sil_through_the_map_is_close_to_the_rig_dbc(tmp_path):
    common = ["sil", "--scenario", "paper-0.9-0.3", "--controller", "lqr", "--no-plot"]
    hil(*common, "--out", str(tmp_path / "rig"))
    hil(*common, "--signal-map", str(MAP), "--out", str(tmp_path / "map"))
    a = json.loads((tmp_path / "rig" / "metrics.json").read_text())
    b = json.loads((tmp_path / "map" / "metrics.json").read_text())
    # coarser steps on the supplier's wire (2 mm, 0.01 rad/s, 4 N m ...): not equal, but close;
    # on the rig's brakes lqr stays within 3 cm and 0.03 deg, where a few of those steps are
    # percents, hence each figure's floor in its own unit
    assert a != b
    for key, rel, floor in (("max_abs_lateral_m", 0.02, 0.004), ("rms_lateral_m", 0.02, 0.004),
                            ("max_abs_heading_deg", 0.02, 0.005), ("stop_distance_m", 0.001, 0.0),
                            ("mean_decel_mps2", 0.002, 0.0), ("min_tlc_s", 0.05, 0.0)):  # fmt: skip
        va, vb = a[key], b[key]
        if key == "min_tlc_s":  # beyond 100 s a gear is nowhere near an edge: the figure is noise
            va, vb = min(va, 100.0), min(vb, 100.0)
        allowed = max(rel * abs(va), floor)
        assert abs(vb - va) <= allowed, f"{key}: rig DBC {a[key]}, supplier DBC {b[key]} (allowed {allowed:g})"
    assert a["end_reason"] == b["end_reason"] == "stopped" and not b["left_runway"]

@pytest.mark.bus
@pytest.mark.slow
def test_lockstep_rig_on_the_supplier_dbc_equals_sil_through_the_map(tmp_path):
    run_out, sil_out = tmp_path / "run", tmp_path / "sil"
    hil("run", "--bus", "udp_multicast", "--mode", "lockstep", "--brakes", "ecu", "--controller", "lqr",
        "--signal-map", str(MAP), "--out", str(run_out))  # fmt: skip
    hil("sil", "--scenario", "paper-0.9-0.3", "--controller", "lqr", "--brakes", "ecu", "--signal-map", str(MAP),
        "--no-plot", "--out", str(sil_out))  # fmt: skip
    bus = json.loads((run_out / "metrics.json").read_text())
    sil = json.loads((sil_out / "metrics.json").read_text())
    diff = metrics_differ(sil, bus)
    assert not diff, f"lockstep on the supplier DBC differs from hil sil --signal-map in {diff}"
    # every frame on the wire is the supplier's (or the rig's kept PLANT_STATUS), sound by its scheme
    codec = load_codec(None, MAP)
    with can.LogReader(str(run_out / "bus.log")) as reader:
        frames = list(reader)
    decoded = [codec.decode(f) for f in frames]
    bad = [d for d in decoded if d.reason is not None]
    assert len(frames) > 10000 and not bad, f"{len(bad)} of {len(frames)} frames fail: {bad[:3]}"
    ids = {f.arbitration_id for f in frames}
    assert ids == {codec.frame_id(n) for n in codec.message_names()}, sorted(map(hex, ids))
    timing = json.loads((run_out / "timing.json").read_text())
    for name, entry in timing["per_message"].items():
        for node, rejected in entry["rejected"].items():
            assert not rejected, f"{name}: {node} rejected {rejected}"  # CTRL_STATUS (no E2E) included
    lat = timing["sensor_to_command_latency"]
    assert lat["n"] > 1000 and lat["unanswered"] == 0, lat  # counters found where the map puts them
    # the restbus (the map's [restbus]) was on the bus all along, sound, its counters consecutive, and
    # the emulated ECU never lacked it (so the run is SIL's, above)
    periods = json.loads((run_out / "nodes" / "rest.json").read_text())["periods"]
    every = {name: round(codec.cycle_time_s(name) / 0.01) for name in codec.restbus_names() if not codec.is_event(name)}
    for name in every:
        mine = [d for d in decoded if d.name == name]
        # in lockstep one frame every `every` plant periods from period 0 on, nothing before
        assert len(mine) == (periods - 1) // every[name] + 1 and all(d.counter is not None for d in mine), (name, len(mine), periods)
        steps = {(b.counter - a.counter) % 16 for a, b in zip(mine, mine[1:], strict=False)}
        assert steps == {1}, (name, steps)
    # the plant sends them, period k's just before WHEEL_SPEEDS k (hil.nodes.restbus_node): so the ECU
    # has them when it steps period k, however the machine is loaded
    wheel = [i for i, d in enumerate(decoded) if d.name == "WHEEL_SPEEDS"]
    assert len(wheel) == periods, (len(wheel), periods)
    for k, (a, b) in enumerate(zip([-1, *wheel], wheel, strict=False)):
        got = sorted(d.name for d in decoded[a + 1 : b] if d.name in codec.restbus_names())
        # the on-change ACP_BRK_TEST once, in period 0: nothing changes it in this run
        assert got == sorted([n for n in every if k % every[n] == 0] + (["ACP_BRK_TEST"] if k == 0 else [])), (k, got)
    assert sum(d.name == "ACP_BRK_TEST" for d in decoded) == 1
    becu = json.loads((run_out / "nodes" / "becu.json").read_text())
    assert becu["degraded_periods"] == 0 and becu["aircraft_data_lacking"] == {}, {k: becu[k] for k in ("degraded_periods", "aircraft_data_lacking")}
    # its values are in the recording (the bus's entities, from bus.log) and in the MF4 (through bus.dbc)
    import asammdf

    from hil.recording.read import entity_rows

    rows = entity_rows(run_out / "recording.rrd")
    mdf = asammdf.MDF(str(run_out / "bus.mf4"))
    for name in codec.restbus_names():
        n = sum(d.name == name for d in decoded)
        for sig in codec.signal_names(name):
            assert rows.get(f"bus/{name}/{sig}") == n, (name, sig, rows.get(f"bus/{name}/{sig}"), n)
            group, index = mdf.whereis(f"{name}.{sig}")[0]
            assert len(mdf.get(f"{name}.{sig}", group=group, index=index).samples) == n, (name, sig)

def test_the_rig_dbc_itself_is_unchanged_by_the_example():
    # the example must not leak into the default: no map, the rig's ICD
    assert load_codec().frame_id("WHEEL_SPEEDS") == 0x110 and load_codec(DEFAULT_DBC).signal_map is None

def test_examples_are_self_contained(tmp_path):
    # a bench copies the two files anywhere: the map finds its DBC beside it
    for f in (MAP, SUPPLIER_DBC):
        shutil.copy(f, tmp_path / f.name)
    assert load_codec(None, tmp_path / MAP.name).frame_id("BRAKE_STATUS") == 0x2A0
