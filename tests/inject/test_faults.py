"""Fault injection (``hil.config.fault_plan``, ``hil.inject``): the [faults] schema's one-line errors, the injector on
python-can's virtual bus with a real receiving Node, and a lockstep bus run with faults that
completes, counts match, and repeats exactly."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import uuid

import pytest

from hil.bus.codec import RigCodec
from hil.bus.transport import BusSpec, open_bus
from hil.config.fault_plan import check_brakes, check_mode, parse_faults
from hil.config.scenario import parse_scenario
from hil.errors import ConfigError
from hil.inject.injector import FaultInjector, injector_for
from tests.conftest import hil, scenario_file
from hil.nodes.node import Node

CODEC = RigCodec()
SRC = "scenarios/f.toml"
WHEELS = {"NoseWheelSpeed": 190.0, "LeftMainWheelSpeed": 125.0, "RightMainWheelSpeed": 125.0}
POSITION = {"LateralPosition": 1.0, "Heading": 0.0, "GroundSpeed": 70.0}


def faults(**table):
    return parse_faults(table, SRC)


# ---------------------------------------------------------------------------------- schema
@pytest.mark.parametrize(
    "table, key",
    [
        ({"seed": -1}, "faults.seed"),
        ({"seed": 1.5}, "faults.seed"),
        ({"sensor_loss_probability": 1.5}, "faults.sensor_loss_probability"),
        ({"sensor_loss_probability": "high"}, "faults.sensor_loss_probability"),
        ({"sensor_stop_s": -1.0}, "faults.sensor_stop_s"),
        ({"corrupt_frames": 10.5}, "faults.corrupt_frames"),
        ({"corrupt_frames": True}, "faults.corrupt_frames"),
        ({"corrupt_probability": 0.0}, "faults.corrupt_probability"),
        ({"lossprobability": 0.1}, "faults.lossprobability"),
        ({"message": {"message": "RUDDER_CMD"}}, "faults.message"),
        ({"message": [{"loss_probability": 0.1}]}, "faults.message[0].message"),
        ({"message": [{"message": "RUDDER"}]}, "faults.message[0].message"),
        ({"message": [{"message": "RUDDER_CMD", "delay": 0.1}]}, "faults.message[0].delay"),
        ({"message": [{"message": "RUDDER_CMD", "jitter_s": -0.1}]}, "faults.message[0].jitter_s"),
        ({"message": [{"message": "RUDDER_CMD"}, {"message": "RUDDER_CMD", "stop_s": 1.0}]}, "faults.message[1].message"),
        ({"signal": [{"message": "INERTIAL", "signal": "InertialCrc", "bias": 1.0}]}, "faults.signal[0].signal"),
        ({"signal": [{"message": "INERTIAL", "signal": "YawRate", "noise_std": -1.0}]}, "faults.signal[0].noise_std"),
        ({"signal": [{"message": "INERTIAL", "signal": "YawRate", "bias": math.inf}]}, "faults.signal[0].bias"),
        ({"node": [{"node": "GPS", "stop_s": 1.0}]}, "faults.node[0].node"),
        ({"node": [{"node": "CTRL"}]}, "faults.node[0].stop_s"),
        ({"restbus": [{"signal": "WOW_Left", "value": 0}]}, "faults.restbus[0].message"),
        ({"restbus": [{"message": "LGCIU_WOW", "signal": "WOW_Left"}]}, "faults.restbus[0].value"),
        ({"restbus": [{"message": "LGCIU_WOW", "stop": 3.0}]}, "faults.restbus[0].stop"),
        ({"brake": [{"side": "nose", "from_s": 1.0}]}, "faults.brake[0].side"),
        ({"brake": [{"side": "left"}]}, "faults.brake[0].from_s"),
        ({"brake": [{"side": "left", "from_s": 1.0, "capacity": 1.0}]}, "faults.brake[0].capacity"),
        ({"brake": [{"side": "left", "from_s": 1.0}, {"side": "left", "from_s": 2.0}]}, "faults.brake[1].side"),
        ({"brake": [{"side": "left", "from_s": 1.0, "pressure": 0.0}]}, "faults.brake[0].pressure"),
    ],
)
def test_every_bad_key_is_one_line_naming_file_and_key(table, key):
    data = {"surface": {"mu_left": 0.9, "mu_right": 0.3}, "faults": table}
    with pytest.raises(ConfigError) as info:
        parse_scenario(data, SRC)
    text = str(info.value)
    assert info.value.key == key and text.startswith(f"{SRC}: {key}: expected "), text
    assert "\n" not in text


def test_faults_default_to_none_and_parse_into_frozen_dataclasses():
    plain = parse_scenario({"surface": {"mu_left": 0.9, "mu_right": 0.3}}, SRC)
    assert not plain.faults.active and injector_for(plain.faults, "PLANT", CODEC) is None
    f = faults(seed=3, sensor_loss_probability=0.05, sensor_stop_s=10.0, corrupt_frames=1000,
               message=[{"message": "WHEEL_SPEEDS", "loss_probability": 0.2}])  # fmt: skip
    assert f.message_plan("WHEEL_SPEEDS").loss_probability == 0.2  # the entry overrides the global key
    assert f.message_plan("WHEEL_SPEEDS").stop_s == 10.0 and f.message_plan("INERTIAL").loss_probability == 0.05
    with pytest.raises(AttributeError):
        f.seed = 4  # frozen
    # only the plant sends sensor frames: the others get no injector
    assert injector_for(f, "CTRL", CODEC) is None and injector_for(f, "BECU", CODEC) is None


def test_restbus_faults_are_the_rigs_frame_and_value_faults_checked_against_the_runs_map():
    from hil.bus.codec import load_codec
    from hil.bus.dbc import shipped
    from hil.config.fault_plan import check_restbus

    f = faults(restbus=[{"message": "LGCIU_WOW", "signal": "WOW_Left", "value": 0, "from_s": 3.0},
                        {"message": "ADIRU_AIR", "stop_s": 2.0}])  # fmt: skip
    assert f.active and f.message_plan("ADIRU_AIR").stop_s == 2.0 and f.message_plan("LGCIU_WOW") is None
    (wow,) = [x for x in f.signals if x.message == "LGCIU_WOW"]
    assert (wow.signal, wow.value, wow.from_s) == ("WOW_Left", 0.0, 3.0)
    mapped = load_codec(None, shipped("examples") / "supplier_ecu.toml")
    check_restbus(f, mapped, SRC)
    inj = FaultInjector(f, "REST", mapped, messages=mapped.restbus_names())
    assert inj.values("LGCIU_WOW", {"WOW_Nose": 1, "WOW_Left": 1, "WOW_Right": 1, "Gear_DownLocked": 1}, 3.0)["WOW_Left"] == 0
    assert inj.values("LGCIU_WOW", {"WOW_Nose": 1, "WOW_Left": 1, "WOW_Right": 1, "Gear_DownLocked": 1}, 2.99)["WOW_Left"] == 1
    for bad, key in ((faults(restbus=[{"message": "WOW", "stop_s": 1.0}]), "faults.restbus[0].message"),
                     (faults(restbus=[{"message": "LGCIU_WOW", "signal": "WOW", "value": 0}]), "faults.restbus[0].signal")):  # fmt: skip
        for codec in (mapped, CODEC):  # the rig's own DBC has no restbus at all
            with pytest.raises(ConfigError) as info:
                check_restbus(bad, codec, SRC)
            if codec is mapped or key.endswith("message"):
                assert info.value.key == key, str(info.value)


def test_a_brake_failure_is_the_emulated_ecus_and_runs_in_lockstep():
    f = faults(brake=[{"side": "right", "from_s": 2.0, "capacity": 0.25}])
    assert not f.active and f.brake_capacity(1.99) == (1.0, 1.0) and f.brake_capacity(2.0) == (1.0, 0.25)
    check_mode(f, "lockstep", SRC)  # physics in the ECU's model, not a withheld frame
    check_brakes(f, "ecu", SRC)
    for brakes in ("internal", "external"):
        with pytest.raises(ConfigError) as info:
            check_brakes(f, brakes, SRC)
        assert info.value.key == "faults.brake[0]" and "--brakes ecu" in str(info.value), str(info.value)


def test_lockstep_refuses_frame_faults_on_what_the_plant_waits_for():
    bad = faults(message=[{"message": "RUDDER_CMD", "loss_probability": 0.1}])
    with pytest.raises(ConfigError) as info:
        check_mode(bad, "lockstep", SRC)
    assert info.value.key == "faults.message[0]" and "realtime" in str(info.value), str(info.value)
    check_mode(bad, "realtime", SRC)
    check_mode(faults(signal=[{"message": "RUDDER_CMD", "signal": "RudderAngleCmd", "bias": 0.5}]), "lockstep", SRC)


# ---------------------------------------------------------------------------------- injector on a virtual bus
@pytest.fixture
def pair():
    """(sending Node PLANT, receiving Node CTRL) on a fresh virtual bus."""
    name = f"faults-{uuid.uuid4().hex[:8]}"
    tx_bus, rx_bus = open_bus(BusSpec("virtual", name)), open_bus(BusSpec("virtual", name))
    yield Node("PLANT", tx_bus, CODEC), Node("CTRL", rx_bus, CODEC)
    tx_bus.shutdown()
    rx_bus.shutdown()


def _send(tx: Node, message: str, values: dict, periods: int, period_s: float = 0.01) -> None:
    for k in range(periods):
        tx.sim_time_s = k * period_s
        tx.send_due()
        tx.send(message, values, counter=k & 0xF)


def _drain_all(rx: Node, n_max: int) -> list:
    got = []
    for i in range(n_max):
        dec = rx.poll(0.02, now_s=i * 0.01)
        if dec is not None:
            got.append(dec)
    return got


def test_loss_rate_is_within_binomial_bounds_and_every_drop_is_counted(pair):
    tx, rx = pair
    tx.faults = FaultInjector(faults(seed=7, sensor_loss_probability=0.05), "PLANT", CODEC)
    n = 4000
    _send(tx, "WHEEL_SPEEDS", WHEELS, n)
    lost = tx.faults.counts.get("loss", 0)
    sigma = math.sqrt(n * 0.05 * 0.95)
    assert abs(lost - 0.05 * n) <= 4 * sigma, f"{lost} of {n} lost; expected {0.05 * n:.0f} +- {4 * sigma:.0f}"
    frames = 0
    while rx.bus.recv(0.05) is not None:
        frames += 1
    assert frames == n - lost, f"{frames} frames on the bus, {n} sent, {lost} counted as lost"
    # the same seed gives the same drops; another seed other drops
    again = FaultInjector(faults(seed=7, sensor_loss_probability=0.05), "PLANT", CODEC)
    other = FaultInjector(faults(seed=8, sensor_loss_probability=0.05), "PLANT", CODEC)
    frame = CODEC.encode("WHEEL_SPEEDS", WHEELS, 0)
    a = [len(again.frames("WHEEL_SPEEDS", frame, k * 0.01)) for k in range(n)]
    b = [len(other.frames("WHEEL_SPEEDS", frame, k * 0.01)) for k in range(n)]
    assert a.count(0) == lost and a != b, (a.count(0), lost, b.count(0))


def test_corrupt_count_is_exact_and_every_corrupted_frame_is_rejected_as_crc(pair):
    tx, rx = pair
    tx.faults = FaultInjector(faults(seed=2, corrupt_frames=150, corrupt_probability=0.3), "PLANT", CODEC)
    _send(tx, "WHEEL_SPEEDS", WHEELS, 1000)
    got = _drain_all(rx, 1000)
    corrupted = tx.faults.counts["corrupt"]
    assert corrupted == 150, f"{corrupted} corrupted, 150 asked"
    crc = rx.rejected["WHEEL_SPEEDS"].get("crc", 0)
    assert crc == 150, f"receiver rejected {crc} frames as crc, 150 corrupted; rejected {dict(rx.rejected['WHEEL_SPEEDS'])}"
    others = sum(v for k, v in rx.rejected["WHEEL_SPEEDS"].items() if k != "crc")
    assert len(got) + crc + others == 1000, (len(got), crc, others)


def test_delay_holds_frames_until_their_time(pair):
    tx, rx = pair
    tx.faults = FaultInjector(faults(message=[{"message": "WHEEL_SPEEDS", "delay_s": 0.05}]), "PLANT", CODEC)
    tx.sim_time_s = 0.0
    tx.send("WHEEL_SPEEDS", WHEELS, counter=0)
    assert rx.bus.recv(0.05) is None and tx.faults.held == 1, "a delayed frame went out at once"
    for k in range(1, 5):
        tx.sim_time_s = k * 0.01
        tx.send_due()
        assert rx.bus.recv(0.02) is None, f"released at t = {k * 0.01} s, before its 0.05 s delay"
    tx.sim_time_s = 0.05
    tx.send_due()
    msg = rx.bus.recv(0.5)
    assert msg is not None and CODEC.counter(msg) == 0 and tx.faults.held == 0
    assert tx.faults.counts == {"delay": 1}, tx.faults.counts


def test_duplicates_are_rejected_as_repeated(pair):
    tx, rx = pair
    tx.faults = FaultInjector(faults(message=[{"message": "WHEEL_SPEEDS", "duplicate_probability": 1.0}]), "PLANT", CODEC)
    _send(tx, "WHEEL_SPEEDS", WHEELS, 20)
    got = _drain_all(rx, 40)
    assert tx.faults.counts == {"duplicate": 20}, tx.faults.counts
    assert len(got) == 20 and dict(rx.rejected["WHEEL_SPEEDS"]) == {"repeated": 20}, (len(got), dict(rx.rejected["WHEEL_SPEEDS"]))


def test_a_frozen_counter_keeps_a_good_crc_and_is_rejected_as_repeated(pair):
    tx, rx = pair
    tx.faults = FaultInjector(faults(message=[{"message": "WHEEL_SPEEDS", "freeze_counter_from_s": 0.05}]), "PLANT", CODEC)
    _send(tx, "WHEEL_SPEEDS", WHEELS, 20)
    got = _drain_all(rx, 20)
    # periods 0..5 go out as they are; from 6 on they carry period 5's counter
    assert len(got) == 6 and dict(rx.rejected["WHEEL_SPEEDS"]) == {"repeated": 14}, (len(got), dict(rx.rejected["WHEEL_SPEEDS"]))
    assert tx.faults.counts == {"freeze_counter": 14}, tx.faults.counts


def test_stop_stops_and_counts_every_suppressed_frame(pair):
    tx, rx = pair
    tx.faults = FaultInjector(faults(sensor_stop_s=0.1), "PLANT", CODEC)
    _send(tx, "WHEEL_SPEEDS", WHEELS, 30)
    got = _drain_all(rx, 30)
    assert [d.counter for d in got] == list(range(10)), [d.counter for d in got]
    assert tx.faults.counts == {"stop": 20}, tx.faults.counts


def test_bias_and_stuck_values_show_in_the_decoded_frames(pair):
    tx, rx = pair
    tx.faults = FaultInjector(faults(signal=[{"message": "RUNWAY_POSITION", "signal": "LateralPosition", "bias": 0.5},
                                             {"message": "RUNWAY_POSITION", "signal": "GroundSpeed", "stuck_from_s": 0.02}]),
                              "PLANT", CODEC)  # fmt: skip
    for k in range(5):
        tx.sim_time_s = k * 0.01
        tx.send("RUNWAY_POSITION", {**POSITION, "GroundSpeed": 70.0 - k}, counter=k)
    got = _drain_all(rx, 5)
    assert [d.values["LateralPosition"] for d in got] == [1.5] * 5, [d.values for d in got]
    assert [d.values["GroundSpeed"] for d in got] == [70.0, 69.0, 68.0, 68.0, 68.0], [d.values["GroundSpeed"] for d in got]
    assert tx.faults.counts == {"bias": 5, "stuck": 3}, tx.faults.counts
    # a bias past the DBC's range saturates as a sensor would, and is counted
    tx.faults = FaultInjector(faults(signal=[{"message": "RUNWAY_POSITION", "signal": "LateralPosition", "bias": 100.0}]), "PLANT", CODEC)
    tx.send("RUNWAY_POSITION", POSITION, counter=5)
    dec = _drain_all(rx, 1)
    assert dec and dec[0].values["LateralPosition"] == pytest.approx(32.767), dec
    assert tx.faults.counts == {"bias": 1, "saturated": 1}, tx.faults.counts


# ---------------------------------------------------------------------------------- a lockstep bus run
FAULTS = {"name": "short faults", "sim.max_time_s": 7.0, "faults.seed": 1, "faults.corrupt_frames": 200,
          "faults.sensor_loss_probability": 0.02}  # fmt: skip


def _hil_run(out, scenario) -> subprocess.CompletedProcess:
    return hil("run", "--bus", "udp_multicast", "--scenario", str(scenario), "--controller", "lqr", "--brakes", "ecu",
               "--mode", "lockstep", "--out", str(out))  # fmt: skip


@pytest.mark.bus
@pytest.mark.slow
def test_a_lockstep_run_with_faults_completes_counts_match_and_repeats_exactly(tmp_path):
    scenario = scenario_file(tmp_path, **FAULTS)
    runs = []
    for name in ("a", "b"):
        p = _hil_run(tmp_path / name, scenario)
        assert p.returncode == 0, f"hil run exit {p.returncode}:\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}"
        runs.append(tmp_path / name)
    nodes = {n: json.loads((runs[0] / "nodes" / f"{n}.json").read_text()) for n in ("plant", "ctrl", "becu")}
    m = json.loads((runs[0] / "metrics.json").read_text())
    assert m["end_reason"] == "max_time" and abs(m["sim_time_s"] - 7.0) < 0.011, (m["end_reason"], m["sim_time_s"])
    inj, by = nodes["plant"]["faults_injected"], nodes["plant"]["faults_by_message"]
    assert inj["corrupt"] == 200 and inj["loss"] > 0, inj
    for node, messages in (("ctrl", ("WHEEL_SPEEDS", "INERTIAL", "RUNWAY_POSITION")), ("becu", ("WHEEL_SPEEDS",))):
        for msg in messages:
            crc = nodes[node]["rejected"].get(msg, {}).get("crc", 0)
            assert crc == by[msg].get("corrupt", 0), f"{node} rejected {crc} {msg} as crc, {by[msg]} injected"
            seen = nodes[node]["received"].get(msg, 0) + sum(nodes[node]["rejected"].get(msg, {}).values())
            put = nodes["plant"]["sent"][msg] - by[msg].get("loss", 0)
            assert seen == put, f"{node} saw {seen} {msg} frames, the plant put {put} on the bus"
    # deterministic: the second run is the same, row for row (solve times are wall clock)
    rows = [list(csv.DictReader((r / "timeseries.csv").read_text().splitlines())) for r in runs]
    diff = [(i, k, a[k], b[k]) for i, (a, b) in enumerate(zip(*rows, strict=True)) for k in a if k != "solve_time_us" and a[k] != b[k]]
    assert len(rows[0]) == len(rows[1]) and not diff, f"{len(rows[0])} vs {len(rows[1])} rows; first differences {diff[:5]}"
    again = json.loads((runs[1] / "nodes" / "plant.json").read_text())["faults_injected"]
    assert again == inj, (again, inj)
