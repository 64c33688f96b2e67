"""``hil check``: the bus judgement on frames made here, and the command against real processes
on udp_multicast: a healthy real-time rig passes; a bus with a message missing, one 50 % late
or one with corrupt CRCs fails with exit 1 and says which.

Run as a script, this file is also the programs the namespace tests run (roles at the bottom):
a test sender built on hil's codec, and the drivers that start it or the rig beside hil check
in one private network namespace.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from hil.bus.check import BusCheck, CheckConfig, table
from hil.bus.codec import load_codec
from hil.bus.netns import run_in_private_netns
from hil.bus.transport import open_bus, parse_bus_spec
from hil.errors import ConfigError

MAP = Path(__file__).resolve().parents[1] / "dbc" / "examples" / "supplier_ecu.toml"


def neutral_values(codec, name: str) -> dict:
    """A value per signal inside its range (0 where the range allows it)."""
    out = {}
    for sig in codec.db.get_message_by_name(name).signals:
        if sig.name in codec.signal_names(name):
            lo = sig.minimum if sig.minimum is not None else 0
            hi = sig.maximum if sig.maximum is not None else 0
            out[sig.name] = min(max(0, lo), hi)
    return out


def synthetic(codec, seconds: float, *, late: dict | None = None, skip=(), corrupt=(), repeat=()) -> list[can.Message]:
    """Every message at its cycle time (``late``: times its cycle), stamped as a bus would."""
    late = late or {}
    frames = []
    for name in codec.message_names():
        if name in skip:
            continue
        period = codec.cycle_time_s(name) * late.get(name, 1.0)
        for k in range(int(seconds / period)):
            msg = codec.encode(name, neutral_values(codec, name), 0 if name in repeat else k & 0xF)
            if name in corrupt and k % 10 == 5:
                b = codec.e2e(name).crc_byte
                msg.data[b] ^= 0x5A
            msg.timestamp = 1000.0 + k * period
            frames.append(msg)
    return sorted(frames, key=lambda m: m.timestamp)


def judge(codec, frames, seconds: float = 2.0, **kw):
    check = BusCheck(codec, CheckConfig(duration_s=seconds, **kw))
    for m in frames:
        check.observe(m)
    return check.report("test")


@pytest.mark.parametrize("signal_map", [None, MAP])
def test_a_healthy_bus_passes(signal_map):
    codec = load_codec(None, signal_map)
    report = judge(codec, synthetic(codec, 2.0))
    assert report.ok, table(report)
    by = {m.name: m for m in report.messages}
    assert by["WHEEL_SPEEDS"].frames == 200 and abs(by["WHEEL_SPEEDS"].rate_error_pct) < 1e-6, table(report)
    if signal_map is not None:  # the supplier's status has neither CRC nor counter: not judged, shown as "-"
        assert by["CTRL_STATUS"].crc_errors is None and by["CTRL_STATUS"].counter_errors is None
        assert by["WHEEL_SPEEDS"].physical == "WHL_SPD" and "WHL_SPD" in table(report)


def test_missing_late_corrupt_and_stuck_messages_are_violations():
    codec = load_codec()
    frames = synthetic(codec, 2.0, skip=("INERTIAL",), late={"BRAKE_STATUS": 1.5}, corrupt=("RUDDER_CMD",), repeat=("CTRL_STATUS",))
    report = judge(codec, frames)
    text = table(report)
    bad = {m.name: m for m in report.messages if not m.ok}
    assert set(bad) == {"INERTIAL", "BRAKE_STATUS", "RUDDER_CMD", "CTRL_STATUS"}, text
    assert bad["INERTIAL"].problems == ("missing",), text
    assert abs(bad["BRAKE_STATUS"].rate_error_pct - 50.0) < 0.1, text
    assert bad["RUDDER_CMD"].crc_errors == 20, text
    assert bad["CTRL_STATUS"].counter_errors == 19, text
    assert "4 of 8 messages violate" in text.splitlines()[-1], text


def test_tolerance_decides_a_message_slightly_off():
    codec = load_codec()
    frames = synthetic(codec, 2.0, late={"WHEEL_SPEEDS": 1.05})
    assert judge(codec, frames, tolerance=0.10).ok
    assert not judge(codec, frames, tolerance=0.02).ok


def test_bad_config_names_the_option():
    with pytest.raises(ConfigError, match="^--duration: "):
        CheckConfig(duration_s=0)
    with pytest.raises(ConfigError, match="^--tolerance: "):
        CheckConfig(duration_s=1, tolerance=1.5)
    with pytest.raises(ConfigError, match="^--messages: .*NO_SUCH"):
        BusCheck(load_codec(), CheckConfig(duration_s=1, messages=("NO_SUCH",)))


@pytest.mark.parametrize("argv, where", [
    (["--bus", "can0"], "--bus"),
    (["--duration", "-1"], "--duration"),
    (["--tolerance", "0"], "--tolerance"),
    (["--signal-map", "/nonexistent/map.toml"], "/nonexistent/map.toml"),
    (["--dbc", "/nonexistent/x.dbc"], "/nonexistent/x.dbc"),
])  # fmt: skip
def test_bad_input_is_one_line_and_exit_2(argv, where):
    p = subprocess.run([sys.executable, "-m", "hil.cli", "check", *argv], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and where in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


# ---- against real processes on udp_multicast ------------------------------------------------


def _in_netns(*role: str, timeout: float = 180) -> dict:
    p = run_in_private_netns([sys.executable, __file__, *role], capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, f"driver exit {p.returncode}\nstdout: {p.stdout}\nstderr: {p.stderr}"
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.mark.bus
@pytest.mark.slow
def test_check_passes_on_a_healthy_realtime_rig(tmp_path):
    res = _in_netns("rig", str(tmp_path))
    print(f"\n{res['stdout']}")
    assert res["rc"] == 0, f"hil check exit {res['rc']}:\n{res['stdout']}\n{res['stderr']}\nrig: {res['rig']}"
    report = json.loads(Path(res["json"]).read_text())
    for name, m in report["messages"].items():
        assert m["ok"] and m["frames"] > 0.8 * m["expected_frames"], (name, m)


@pytest.mark.bus
@pytest.mark.parametrize("fault, message, expected", [
    ("--skip", "BRAKE_STATUS", r"missing"),
    ("--late", "BRAKE_STATUS", r"\(\+(49\.[5-9]|50\.[0-4]) %\)"),  # 50 % late, as measured over 2 s
    ("--corrupt", "RUDDER_CMD", r"CRC errors"),
])  # fmt: skip
def test_check_fails_on_a_faulty_bus_and_names_the_message(tmp_path, fault, message, expected):
    res = _in_netns("sender", str(tmp_path), fault, message)
    print(f"\n{res['stdout']}")
    assert res["rc"] == 1, f"hil check exit {res['rc']} (1 expected):\n{res['stdout']}\n{res['stderr']}"
    report = json.loads(Path(res["json"]).read_text())
    bad = [n for n, m in report["messages"].items() if not m["ok"]]
    assert bad == [message], res["stdout"]
    line = next(li for li in res["stdout"].splitlines() if li.startswith(message))
    assert re.search(expected, line), line


@pytest.mark.bus
def test_check_passes_on_a_supplier_bus_through_the_signal_map(tmp_path):
    res = _in_netns("sender", str(tmp_path), "--signal-map", str(MAP))
    print(f"\n{res['stdout']}")
    assert res["rc"] == 0, f"hil check exit {res['rc']}:\n{res['stdout']}\n{res['stderr']}"
    assert "BSCU_STAT" in res["stdout"] and "FCC_STAT" in res["stdout"]


# ---- roles for the processes started inside the namespace (python tests/test_check.py ROLE) ----

CHECK_S = 2.0


def _check(out: Path, *extra: str) -> dict:
    js = out / "check.json"
    p = subprocess.run([sys.executable, "-m", "hil.cli", "check", "--bus", "udp_multicast", "--duration", str(CHECK_S),
                        "--json", str(js), *extra], capture_output=True, text=True, timeout=120)  # fmt: skip
    return {"rc": p.returncode, "stdout": p.stdout, "stderr": p.stderr, "json": str(js)}


def _wait_for_traffic(timeout_s: float = 120.0) -> bool:
    with open_bus(parse_bus_spec("udp_multicast")) as bus:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if bus.recv(0.5) is not None:
                return True
    return False


def _send(args: list[str]) -> None:
    """The test sender: every message of the codec at its cycle time, one of them faulty."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=CHECK_S + 8)
    ap.add_argument("--signal-map", default=None)
    ap.add_argument("--skip", default=None)
    ap.add_argument("--late", default=None)  # sent at 1.5 times its cycle time
    ap.add_argument("--corrupt", default=None)  # every tenth frame's CRC byte flipped
    a = ap.parse_args(args)
    codec = load_codec(None, a.signal_map)
    names = [n for n in codec.message_names() if n != a.skip]
    period = {n: codec.cycle_time_s(n) * (1.5 if n == a.late else 1.0) for n in names}
    count = dict.fromkeys(names, 0)
    with open_bus(parse_bus_spec("udp_multicast")) as bus:
        print("READY", flush=True)
        t0 = time.monotonic()
        due = dict.fromkeys(names, t0)
        while (now := time.monotonic()) < t0 + a.seconds:
            for n in names:
                if now >= due[n]:
                    msg = codec.encode(n, neutral_values(codec, n), count[n] & 0xF)
                    if n == a.corrupt and count[n] % 10 == 5:
                        msg.data[codec.e2e(n).crc_byte] ^= 0x5A
                    bus.send(msg)
                    count[n] += 1
                    due[n] = t0 + count[n] * period[n]  # from the start: no drift
            time.sleep(max(0.0, min(due.values()) - time.monotonic()))


def _drive(role: str, out: Path, args: list[str]) -> dict:
    if role == "sender":
        sender = subprocess.Popen([sys.executable, __file__, "send", *args], stdout=subprocess.PIPE, text=True)
        sender.stdout.readline()  # READY: its bus is open
        extra = args[args.index("--signal-map") : args.index("--signal-map") + 2] if "--signal-map" in args else []
        res = _check(out, *extra)
        sender.wait(timeout=30)
        return res
    if role == "rig":
        # hil run already in a private namespace starts its nodes right here, beside hil check
        rig = subprocess.Popen([sys.executable, "-m", "hil.cli", "run", "--bus", "udp_multicast", "--mode", "realtime",
                                "--duration", "12", "--controller", "lqr", "--brakes", "ecu", "--out", str(out / "rig")],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
        if not _wait_for_traffic():
            rig.kill()
            return {"rc": -1, "stdout": "", "stderr": "the rig sent nothing", "json": "", "rig": rig.communicate()}
        time.sleep(1.0)  # past the start-up: every node sends at its rate
        res = _check(out)
        rig_out, rig_err = rig.communicate(timeout=120)
        return {**res, "rig": f"exit {rig.returncode}: {rig_err.strip().splitlines()[-1:] if rig_err.strip() else ''}"}
    raise SystemExit(f"unknown role {role!r}")


if __name__ == "__main__":
    if sys.argv[1] == "send":
        _send(sys.argv[2:])
    else:
        print(json.dumps(_drive(sys.argv[1], Path(sys.argv[2]), sys.argv[3:])), flush=True)
