"""The restbus in real time on udp_multicast (issue 34's must-show): the example map's run with
weight on the left main gear lost at 3 s (LGCIU_WOW.WOW_Left set to 0 by ``[[faults.restbus]]``,
the frames still coming): the emulated ECU goes degraded within its C1016 debounce, timed on
bus.log by a ``react`` predicate; its braking from then on is symmetric, as the degraded mode
says, and the aircraft keeps the runway. ``hil check``, listening mid-run, finds every restbus
message at its cycle with no counter or CRC error.

Run as a script, this file does the bus part inside the private namespace the test made
(python tests/config/test_restbus_realtime.py OUT).
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

if __name__ == "__main__":  # run as a script inside the namespace: the checkout on the path for tests.*
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from hil.bus.dbc import shipped

pytestmark = [pytest.mark.bus, pytest.mark.realtime, pytest.mark.slow]

MAP = shipped("examples") / "supplier_ecu.toml"
HIL = [sys.executable, "-m", "hil.cli"]
LOST_S = 3.0
SCENARIO = f"""name = "weight on the left main gear lost at {LOST_S:g} s"
[surface]
mu_left = 0.9
mu_right = 0.3
[initial]
speed_mps = 72.0
[braking]
target_decel_mps2 = 2.0
[sim]
max_time_s = 5.0
[faults]
[[faults.restbus]]
message = "LGCIU_WOW"
signal = "WOW_Left"
value = 0
from_s = {LOST_S}
"""
REACT = "BRAKE_STATUS.Fault == DEGRADED within 250 ms of LGCIU_WOW.WOW_Left == 0"
RESTBUS = ("LGCIU_WOW", "ADIRU_AIR", "ACP_AUTOBRK")


def session(out: Path) -> dict:
    """hil run in real time; hil check started once the restbus is on the bus, for 2 s."""
    import can

    from hil.bus.transport import open_bus, parse_bus_spec

    scenario = out / "wow-lost.toml"
    scenario.write_text(SCENARIO)
    run = subprocess.Popen([*HIL, "run", "--mode", "realtime", "--bus", "udp_multicast", "--brakes", "ecu", "--controller", "lqr",
                            "--signal-map", str(MAP), "--scenario", str(scenario), "--no-plot", "--out", str(out / "run")],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    res: dict = {}
    with open_bus(parse_bus_spec("udp_multicast")) as bus:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and run.poll() is None:
            m = bus.recv(0.5)
            if isinstance(m, can.Message) and m.arbitration_id == 0x2C0:  # LGCIU_WOW: the restbus is up
                break
    check = subprocess.run([*HIL, "check", "--bus", "udp_multicast", "--signal-map", str(MAP), "--messages", ",".join(RESTBUS),
                            "--duration", "2", "--json", str(out / "check.json")], capture_output=True, text=True, timeout=120)  # fmt: skip
    res["check"] = [check.returncode, check.stdout[-2000:], check.stderr[-800:]]
    stdout, stderr = run.communicate(timeout=300)
    res["run"] = [run.returncode, stdout[-2500:], stderr[-1500:]]
    return res


def test_weight_on_wheels_lost_puts_the_ecu_in_its_degraded_mode_within_its_debounce(tmp_path):
    """About 12 s: a real-time run of 5 s simulated with its start-up, and hil check's 2 s."""
    from hil.acceptance.judge import judge_reactions, run_frames
    from hil.bus.codec import load_codec
    from hil.bus.netns import run_in_private_netns
    from hil.config.reaction import parse_reaction

    p = run_in_private_netns([sys.executable, __file__, str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads(p.stdout.strip().splitlines()[-1])
    assert res["run"][0] == 0, res["run"]
    out = tmp_path / "run"
    codec = load_codec(None, MAP)
    (judged,) = judge_reactions((parse_reaction(REACT, "test", "react", codec),), run_frames(out / "bus.log", codec), codec)
    # C1016's 100 ms debounce, then the period's BRAKE_STATUS: at least 100 ms, a period or two more
    assert judged.passed and judged.unit == "ms" and 100.0 <= judged.measured <= 250.0, judged
    becu = json.loads((out / "nodes" / "becu.json").read_text())
    c1016 = becu["dtcs"]["C1016"]
    assert "confirmedDTC" in c1016["bits"] and LOST_S + 0.1 - 0.03 <= c1016["snapshot"]["t_s"] <= LOST_S + 0.25, c1016
    assert becu["aircraft_data_lacking"].keys() == {"LGCIU_WOW"}, becu["aircraft_data_lacking"]
    # the degraded mode's braking: each period's two applied torques equal (within the wire's 4 N m)
    with (out / "timeseries.csv").open() as fh:
        rows = [r for r in csv.DictReader(fh) if float(r["t_s"]) >= LOST_S + 0.5]
    worst = max(abs(float(r["brake_left_Nm"]) - float(r["brake_right_Nm"])) for r in rows)
    assert rows and worst <= 8.0, f"applied torques differ by {worst} N m in the degraded mode"
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["left_runway"] is False and metrics["max_abs_lateral_m"] < 1.0, metrics
    rc, text, err = res["check"]
    report = json.loads((tmp_path / "check.json").read_text())["messages"]
    for name in RESTBUS:
        m = report[name]
        assert m["ok"] and m["crc_errors"] == 0 and m["counter_errors"] == 0 and m["frames"] >= 2 / (m["cycle_ms"] / 1e3) - 2, (name, m, text)
    assert rc == 0, (text, err)


if __name__ == "__main__":
    print(json.dumps(session(Path(sys.argv[1]))), flush=True)
