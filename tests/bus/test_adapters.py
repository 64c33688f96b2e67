"""Any adapter python-can knows, by the rig's --bus or by python-can's own -i/-c/-b options, its
configuration file and its environment: parsed to one spec, checked against the DBC's bitrate,
and opened through python-can's real virtual interface (the one adapter that needs no hardware)."""

from __future__ import annotations

import importlib.util
import os

import pytest

from hil.bus.transport import BusSpec, parse_bus_spec
from hil.errors import ConfigError
from tests.conftest import hil


@pytest.mark.parametrize("text, spec", [
    ("pcan:PCAN_USBBUS1,bitrate=500000", BusSpec("pcan", "PCAN_USBBUS1", (("bitrate", 500000),))),
    ("kvaser:0", BusSpec("kvaser", "0")),
    ("slcan:/dev/ttyACM0,bitrate=500000,tty_baudrate=115200", BusSpec("slcan", "/dev/ttyACM0", (("bitrate", 500000), ("tty_baudrate", 115200)))),
    ("socketcan:can0,fd=true,data_bitrate=2000000", BusSpec("socketcan", "can0", (("data_bitrate", 2000000), ("fd", True)))),
    ("vector:0,app_name=CANalyzer", BusSpec("vector", "0", (("app_name", "CANalyzer"),))),
])  # fmt: skip
def test_an_adapter_spec_reads_and_writes_back_the_same(text, spec):
    got = parse_bus_spec(text)
    assert got == spec and parse_bus_spec(str(got)) == got, (got, str(got))


@pytest.mark.parametrize("text, said", [
    ("pcan:", "expected a bus spec"),
    ("nonesuch:0", "expected a bus spec"),
    ("pcan:PCAN_USBBUS1,bitrate=fast", "expected bitrate=an integer in bit/s"),
    ("pcan:PCAN_USBBUS1,fd=maybe", "expected fd=true or false"),
    ("pcan:PCAN_USBBUS1,500000", "expected INTERFACE:CHANNEL,key=value"),
])  # fmt: skip
def test_a_bad_adapter_spec_is_one_error_naming_it(text, said):
    with pytest.raises(ConfigError, match=r"^--bus: bus: ") as e:
        parse_bus_spec(text)
    assert said in str(e.value), str(e.value)


def run_check(*argv, env=None):
    return hil("check", *argv, "--duration", "0.3", timeout=120, **({} if env is None else {"env": env}))


def test_pythoncans_own_options_open_its_virtual_interface():
    p = run_check("-i", "virtual", "-c", "bench0", "-b", "500000")
    # nothing sends on it, so every message is missing (exit 1), but the bus was opened as asked
    assert p.returncode == 1 and "virtual:bench0,bitrate=500000, 0.3 s" in p.stdout, (p.returncode, p.stdout[-600:], p.stderr)


def test_a_bitrate_other_than_the_dbcs_is_refused_before_any_bus_opens():
    for argv in (("-i", "virtual", "-c", "x", "-b", "250000"), ("--bus", "virtual:x,bitrate=250000")):
        p = run_check(*argv)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1, (p.returncode, p.stderr)
        assert "bitrate: expected the DBC's bitrate, 500000 bit/s" in lines[0] and "got '250000 bit/s'" in lines[0], lines[0]


def test_pythoncans_environment_and_config_file_are_the_default_bus(tmp_path):
    env = {**os.environ, "CAN_INTERFACE": "virtual", "CAN_CHANNEL": "from_env"}
    p = run_check(env=env)
    assert p.returncode == 1 and "virtual:from_env, 0.3 s" in p.stdout, (p.stdout[-600:], p.stderr)
    (tmp_path / "can.conf").write_text("[bench]\ninterface = virtual\nchannel = from_file\nbitrate = 500000\n")
    home = {**os.environ, "HOME": str(tmp_path)}  # python-can reads ~/can.conf
    p = run_check("--bus", "context:bench", env=home)
    assert p.returncode == 1 and "virtual:from_file,bitrate=500000, 0.3 s" in p.stdout, (p.stdout[-600:], p.stderr)
    p = run_check("--bus", "context:other", env=home)
    assert p.returncode == 2 and "expected a section [other] naming an interface" in p.stderr, p.stderr


def test_both_forms_at_once_or_a_channel_without_an_interface_is_refused():
    assert "either --bus or -i/-c, not both" in run_check("--bus", "virtual:a", "-i", "virtual", "-c", "b").stderr
    assert "expected -i INTERFACE with it" in run_check("-c", "can0").stderr


@pytest.mark.bus
@pytest.mark.slow
def test_pythoncans_options_reach_every_node_of_a_run(tmp_path):
    """-i/-c fold into one spec, and that spec is what each node of hil run opened."""
    import json

    from tests.conftest import short_scenario

    out = tmp_path / "run"
    hil("run", "-i", "udp_multicast", "-c", "239.74.163.9", "--mode", "lockstep", "--controller", "lqr", "--brakes", "internal",
        "--scenario", str(short_scenario(tmp_path, 2.0)), "--out", str(out), ok=True)  # fmt: skip
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "completed" and m["bus"] == "udp_multicast:239.74.163.9", m["bus"]
    logs = {p.name: p.read_text() for p in (out / "logs").glob("*.log")}
    assert "udp_multicast:239.74.163.9" in logs["record.log"], logs["record.log"]


@pytest.mark.skipif(importlib.util.find_spec("serial") is not None, reason="pyserial is installed here")
def test_an_adapter_whose_driver_is_missing_is_one_line_naming_what_to_install():
    p = run_check("--bus", "slcan:/dev/ttyACM0,bitrate=500000")
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and "python-can[serial]" in lines[0], p.stderr
