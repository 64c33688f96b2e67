"""CAN FD on the kernel's vcan0 (MTU 72, set up by run-in-vm.sh): the rig in lockstep on the
example FD supplier DBC through its signal map gives hil sil --signal-map's metrics exactly, and
hil check, listening on vcan0 while it runs, lists the FD frames with sound CRCs and lengths,
and the map's restbus message (weight on wheels) with sound counter and CRC."""

from __future__ import annotations

import json
import signal

import pytest

from hil.bus.codec import load_codec
from hil.bus.dbc import shipped
from hil.config.scenario import load_scenario
from hil.sil.loop import run_sil
from tests.conftest import hil, hil_start, short_scenario
from tests.metrics_equal import metrics_differ
from tests.vcan.peers import BUS, DURATION_S, RUN_TIMEOUT_S, VM_RUN_ARGS

pytestmark = pytest.mark.vcan

FD_MAP = shipped("examples") / "supplier_ecu_fd.toml"


def test_an_fd_map_runs_on_vcan0_as_in_sil_and_hil_check_lists_its_fd_frames(tmp_path):
    scenario = short_scenario(tmp_path, DURATION_S)
    report = tmp_path / "check.json"
    check = hil_start("check", "--bus", BUS, "--signal-map", str(FD_MAP), "--duration", "3000", "--json", str(report))
    try:
        said = check.stderr.readline()
        assert "hil check: listening on socketcan:vcan0,fd=true" in said, said + check.stderr.read()[-2000:]
        p = hil("run", "--bus", BUS, "--mode", "lockstep", "--controller", "lqr", "--signal-map", str(FD_MAP),
                "--scenario", str(scenario), "--out", str(tmp_path / "run"), *VM_RUN_ARGS, timeout=RUN_TIMEOUT_S)  # fmt: skip
    finally:
        check.send_signal(signal.SIGINT)  # the report is printed and written as at the end of --duration
        stdout, stderr = check.communicate(timeout=300)
    assert p.returncode == 0, (p.stdout[-1500:], p.stderr[-2000:])
    bus = json.loads((tmp_path / "run" / "metrics.json").read_text())
    sil = run_sil(load_scenario(str(scenario)), "lqr", codec=load_codec(None, FD_MAP), brakes="ecu").metrics
    diff = metrics_differ(sil, bus)
    assert not diff, f"lockstep on vcan0 through the FD map differs from SIL through it (sil, bus) in {diff}"
    messages = json.loads(report.read_text())["messages"]
    # the map's restbus (weight on wheels, a classical frame among the FD ones) with them, and the ECU never lacked it
    becu = json.loads((tmp_path / "run" / "nodes" / "becu.json").read_text())
    assert becu["degraded_periods"] == 0 and becu["aircraft_data_lacking"] == {}, becu["aircraft_data_lacking"]
    for name, frame in (("WHEEL_SPEEDS", "CAN FD 16 B"), ("BRAKE_TORQUE_CMD", "CAN FD BRS 12 B"), ("BRAKE_STATUS", "CAN FD BRS 64 B"),
                        ("LGCIU_WOW", "CAN 8 B")):
        m = messages[name]
        assert m["frame"] == frame and m["frames"] > 50 and m["crc_errors"] == m["dlc_errors"] == 0, m
        assert any(line.startswith(name) and frame in line for line in stdout.splitlines()), stdout[-3000:]
    # the plant sends the restbus in lockstep from period 0 on, nothing before (a rig node's counter
    # starts again at period 0 after its announcements, which hil check counts once as a counter error)
    assert messages["LGCIU_WOW"]["counter_errors"] == 0, messages["LGCIU_WOW"]
