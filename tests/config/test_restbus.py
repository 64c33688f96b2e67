"""The restbus (``hil.config.restbus``, ``hil.nodes.restbus_node``): the example supplier map's
``[restbus]`` sends every message the BSCU receives that no rig message is mapped onto, each at
its DBC cycle with its start values, counter and CRC; a bad ``[restbus]`` is one line naming
file, key and value; the emulated ECU without it is degraded (symmetric braking, C1016), and
says so; with it, the mapped lockstep run is SIL's (tests/config/test_signal_map.py, the same
run) and its frames are sound."""

from __future__ import annotations

import json

import cantools
import pytest

from hil.bus.codec import load_codec
from hil.bus.dbc import shipped
from hil.errors import ConfigError
from plant.ecu_model import BrakeEcu, EcuFault
from plant.presets import A320
from tests.bus.crc_reference import crc8_j1850_bitwise
from tests.config.test_signal_map import variant
from tests.conftest import hil

MAP = shipped("examples") / "supplier_ecu.toml"
SUPPLIER = cantools.database.load_file(shipped("examples") / "supplier_ecu.dbc", strict=True)
RESTBUS = {"LGCIU_WOW": 0.02, "ADIRU_AIR": 0.05, "ACP_AUTOBRK": 0.1}  # the BSCU's receptions no rig message maps, and their DBC cycles


def test_the_restbus_is_every_cyclic_and_on_change_message_the_ecu_receives_that_no_rig_node_sends():
    codec = load_codec(None, MAP)
    assert {n: codec.cycle_time_s(n) for n in codec.restbus_names() if not codec.is_event(n)} == RESTBUS
    by = {r.name: r for r in codec.restbus}
    # the on-change one is sent too, without a cycle (its receivers judge counter and CRC, not age)
    assert by["ACP_BRK_TEST"].send_type == "OnChange" and by["ACP_BRK_TEST"].sent and not by["ACP_BRK_TEST"].cyclic
    assert codec.is_event("ACP_BRK_TEST") and codec.restbus_names()[-1] == "ACP_BRK_TEST"
    received = {m.name for m in SUPPLIER.messages if "BSCU" in m.receivers}
    mapped = {m.physical for m in codec.signal_map.messages}
    assert set(by) == received - mapped, (set(by), received - mapped)
    # start values from the DBC's GenSigStartValue (raw) in physical units
    assert dict(by["ADIRU_AIR"].values) == {"ADR_Cas": 72.0, "ADR_AltBaro": 12, "ADR_Status": 3}
    assert dict(by["LGCIU_WOW"].expect) == {"WOW_Left": 1, "WOW_Right": 1}


@pytest.mark.parametrize("counter", [0, 7, 15])
def test_a_restbus_frame_is_the_supplier_dbcs_with_its_counter_and_crc(counter):
    codec = load_codec(None, MAP)
    for r in codec.restbus:
        if not r.sent:
            continue
        frame = codec.encode(r.name, dict(r.values), counter)
        phys = SUPPLIER.get_message_by_name(r.name)
        raw = phys.decode(bytes(frame.data), decode_choices=False)
        assert frame.arbitration_id == phys.frame_id and {k: raw[k] for k, _ in r.values} == dict(r.values), r.name
        e = r.scheme
        if e.crc_signal is None and e.counter_signal is None:  # the on-change ACP_BRK_TEST has no E2E: its values alone
            assert codec.decode(frame).reason is None, r.name
            continue
        others = bytes(frame.data[: e.crc_byte] + frame.data[e.crc_byte + 1 :])
        assert raw[e.crc_signal] == crc8_j1850_bitwise(bytes([e.data_id & 0xFF, e.data_id >> 8]) + others), r.name
        assert raw[e.counter_signal] % 16 == counter and codec.decode(frame).reason is None, r.name


BAD = {  # case: (map edits, DBC edits, key named, value named)
    "not the ECU's": ([("[restbus.messages.ACP_AUTOBRK]", "[restbus.messages.BSCU_DIAG]")], [], "restbus.messages.BSCU_DIAG",
                      "not one the ECU receives"),
    "mapped": ([("[restbus.messages.ACP_AUTOBRK]", "[restbus.messages.BSCU_CMD]")], [], "restbus.messages.BSCU_CMD", "mapped from BRAKE_TORQUE_CMD"),
    "unknown key": ([("expect = { WOW_Left = 1, WOW_Right = 1 }", "expects = { WOW_Left = 1 }")], [],
                    "restbus.messages.LGCIU_WOW.expects", "expects"),
    "expect unknown signal": ([("expect = { WOW_Left = 1, WOW_Right = 1 }", "expect = { WOW_Centre = 1 }")], [],
                              "restbus.messages.LGCIU_WOW.expect.WOW_Centre", "WOW_Centre"),
    "value out of range": ([('ecu = "BSCU"', 'ecu = "BSCU"\n[restbus.messages.ACP_AUTOBRK.values]\nABRK_Mode = 9')], [],
                           "restbus.messages.ACP_AUTOBRK.values.ABRK_Mode", "9"),
    "no cycle time": ([], [('BA_ "GenMsgCycleTime" BO_ 720 50;\n', "")], "restbus.messages.ADIRU_AIR", "None"),
    "counter not a field": ([('counter = { signal = "LG_Alive", modulo = 16 }', 'counter = { signal = "WOW_Nose", modulo = 16 }')], [],
                            "restbus.messages.LGCIU_WOW.counter.signal", "WOW_Nose"),
    "unknown ecu": ([('ecu = "BSCU"', 'ecu = "ABS"')], [], "restbus.ecu", "'ABS'"),
}  # fmt: skip


@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_restbus_is_one_line_naming_file_key_and_value(tmp_path, case):
    map_edits, dbc_edits, key, value = BAD[case]
    path = variant(tmp_path, map_edits, dbc_edits)
    with pytest.raises(ConfigError) as info:
        load_codec(None, path)
    text = str(info.value)
    assert text.startswith(f"{path}: {key}") and ": expected " in text and "\n" not in text, f"{case}: {text}"
    assert value in text, f"{case}: {value!r} not in {text}"


def test_a_degraded_ecu_brakes_symmetrically_and_says_so_under_a_worse_fault():
    ecu = BrakeEcu(A320)
    wheels = (190.0, 125.0, 125.0)
    for k in range(50):
        st = ecu.step(k * 0.01, 0.01, (20000.0, 60000.0), wheels, degraded=True)
    assert st.fault == EcuFault.DEGRADED and st.left_applied_Nm == pytest.approx(st.right_applied_Nm) == pytest.approx(40000.0, rel=1e-3)
    for k in range(50, 100):  # the commands stop too: the time-out is said, the braking stays symmetric
        st = ecu.step(k * 0.01, 0.01, None, wheels, degraded=True)
    assert st.fault == EcuFault.CMD_TIMEOUT and st.command_lost


@pytest.mark.bus
@pytest.mark.slow
def test_without_the_restbus_the_emulated_ecu_is_degraded_from_the_start_and_the_run_says_why(tmp_path):
    """A 2 s lockstep run on the example map with ``--restbus off`` (about 6 s)."""
    out = tmp_path / "run"
    p = hil("run", "--bus", "udp_multicast", "--mode", "lockstep", "--brakes", "ecu", "--controller", "lqr", "--signal-map", str(MAP),
            "--restbus", "off", "--duration", "2", "--no-plot", "--out", str(out), timeout=600)  # fmt: skip
    assert p.returncode == 0, p.stderr[-2000:]
    becu = json.loads((out / "nodes" / "becu.json").read_text())
    # C1016 fails at 0.1 s (period 10: its 100 ms debounce), the monitor running after each period's
    # step, so the ECU brakes degraded from period 11 on
    assert becu["degraded_periods"] == becu["periods"] - 11 and becu["aircraft_data_lacking"] == {n: becu["periods"] for n in RESTBUS}, becu
    c1016 = becu["dtcs"]["C1016"]
    assert "confirmedDTC" in c1016["bits"] and c1016["snapshot"]["t_s"] == pytest.approx(0.1), c1016
    assert [c for c, d in becu["dtcs"].items() if "confirmedDTC" in d["bits"]] == ["C1016"], becu["dtcs"]
    said = [line for line in p.stdout.splitlines() if "BRAKE ECU DEGRADED" in line or line.strip().startswith("restbus")]
    assert len(said) == 2 and "C1016" in said[1] and "LGCIU_WOW 201" in said[1], p.stdout[-2000:]
    assert not (out / "nodes" / "rest.json").exists()


# the crew asks for a brake test at 2 s; the autobrake is set to RTO at 1 s
ON_CHANGE_FAULTS = [{"message": "ACP_BRK_TEST", "signal": "BrkTest_Request", "value": 1, "from_s": 2.0},
                    {"message": "ACP_AUTOBRK", "signal": "ABRK_Mode", "value": 4, "from_s": 1.0}]


def test_an_on_change_message_goes_at_the_start_and_on_each_change_and_a_cyclic_one_at_its_cycle(tmp_path):
    """The plant's lockstep restbus (``RestbusSender``) on python-can's virtual bus, read back by a
    second bus on the channel: ACP_BRK_TEST (OnChange) in period 0 with its start value, then once
    in the period its request is set (2 s: period 200), never between; ACP_AUTOBRK (100 ms) every
    tenth period, its mode set from 1 s on without a frame more."""
    import can

    from hil.nodes.restbus_node import RestbusSender
    from tests.conftest import scenario as varied_scenario

    scenario = varied_scenario(**{"sim.max_time_s": 5.0, "faults.restbus": ON_CHANGE_FAULTS})
    codec = load_codec(None, MAP)
    channel = f"rb-{tmp_path.name}"
    seen: list[tuple[int, str, float]] = []
    with can.Bus(interface="virtual", channel=channel) as tx, can.Bus(interface="virtual", channel=channel) as rx:
        sender = RestbusSender(scenario, tx, codec, shared=True)
        for k in range(300):
            sender.lockstep_period(k)
            while (f := rx.recv(0.0)) is not None:
                d = codec.decode(f)
                assert d.ok, (k, d)
                if d.name == "ACP_BRK_TEST":
                    seen.append((k, d.name, d.values["BrkTest_Request"]))
                elif d.name == "ACP_AUTOBRK":
                    seen.append((k, d.name, d.values["ABRK_Mode"]))
    assert [s for s in seen if s[1] == "ACP_BRK_TEST"] == [(0, "ACP_BRK_TEST", 0), (200, "ACP_BRK_TEST", 1)], seen
    autobrake = [s for s in seen if s[1] == "ACP_AUTOBRK"]
    assert [k for k, _, _ in autobrake] == list(range(0, 300, 10)), autobrake
    start = dict(next(r for r in codec.restbus if r.name == "ACP_AUTOBRK").values)["ABRK_Mode"]  # the map's MED
    assert start != 4 and all(mode == (4 if k >= 100 else start) for k, _, mode in autobrake), autobrake
    counts = sender.node.stats()["sent"]
    assert counts["ACP_BRK_TEST"] == 2 and counts["ACP_AUTOBRK"] == 30, counts


AIRCRAFT = shipped("examples") / "aircraft_restbus.dbc"


@pytest.mark.bus
@pytest.mark.slow
def test_a_restbus_from_an_aircraft_dbc_without_a_map_runs_on_the_rigs_own_icd(tmp_path):
    """``hil run --restbus DBC:NODE`` (lockstep, 5 s): the rig's messages on dbc/aog.dbc's ids,
    and every message of the aircraft's DBC that BSCU receives and no rig node sends (not its
    WHEEL_SPEEDS, the rig's own id), at its cycle; the ECU never lacks them, so the run is SIL's;
    the folder keeps the map it ran on (about 12 s: one lockstep run)."""
    import can

    from hil.config.scenario import load_scenario
    from hil.sil.loop import run_sil
    from tests.conftest import short_scenario
    from tests.metrics_equal import metrics_differ

    scenario, out = short_scenario(tmp_path, 5.0), tmp_path / "run"
    p = hil("run", "--bus", "udp_multicast", "--mode", "lockstep", "--controller", "lqr", "--brakes", "ecu", "--scenario", str(scenario),
            "--restbus", f"{AIRCRAFT}:BSCU", "--out", str(out), ok=True)  # fmt: skip
    assert "ACP_BRK_TEST on change" in p.stdout, p.stdout[-1500:]
    codec = load_codec(None, out / "restbus_map.toml")
    assert codec.restbus_names() == ("LGCIU_WOW", "ADIRU_AIR", "ACP_AUTOBRK", "ACP_BRK_TEST"), codec.restbus_names()
    assert codec.frame_id("WHEEL_SPEEDS") == load_codec().frame_id("WHEEL_SPEEDS") == 0x110
    with can.LogReader(str(out / "bus.log")) as reader:
        names = [codec.decode(f).name for f in reader]
    periods = names.count("WHEEL_SPEEDS")
    assert {n: names.count(n) for n in codec.restbus_names()} == {"LGCIU_WOW": (periods + 1) // 2, "ADIRU_AIR": (periods + 4) // 5,
                                                                  "ACP_AUTOBRK": (periods + 9) // 10, "ACP_BRK_TEST": 1}, periods  # fmt: skip
    becu = json.loads((out / "nodes" / "becu.json").read_text())
    assert becu["degraded_periods"] == 0 and becu["aircraft_data_lacking"] == {}, becu["aircraft_data_lacking"]
    sil = run_sil(load_scenario(str(scenario)), "lqr", brakes="ecu").metrics
    diff = metrics_differ(sil, json.loads((out / "metrics.json").read_text()))
    assert not diff, f"the run with a restbus from the aircraft's DBC differs from SIL in {diff}"


@pytest.mark.parametrize("value, extra, words", [
    ("no_such.dbc:BSCU", (), "--restbus: DBC: expected an existing DBC file"),
    (f"{AIRCRAFT}:NOPE", (), "NODE: expected the ECU under test among the DBC's nodes (SIM, BSCU, LGCIU, ADIRU, ACP)"),
    (f"{AIRCRAFT}", (), "expected the ECU under test among the DBC's nodes"),
    (f"{AIRCRAFT}:BSCU", ("--signal-map", str(MAP)), "--restbus: DBC: expected on or off with --signal-map"),
])  # fmt: skip
def test_a_bad_restbus_dbc_is_one_line_and_exit_2_before_anything_runs(tmp_path, value, extra, words):
    out = tmp_path / "run"
    p = hil("run", "--restbus", value, *extra, "--out", str(out))
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and words in lines[0], (p.returncode, p.stderr)
    assert not out.exists() or not any(out.iterdir()), list(out.iterdir())
