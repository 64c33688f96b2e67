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
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from hil.bus.codec import load_codec
from hil.bus.health import BusCheck, CheckConfig, table
from hil.bus.netns import run_in_private_netns
from hil.bus.transport import open_bus, parse_bus_spec
from hil.errors import ConfigError

if __name__ == "__main__":  # run as a script (python tests/bus/test_check.py ROLE): the checkout on the path for tests.*
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from tests.conftest import HIL, REPO, hil, hil_start  # noqa: E402
from tests.rig_events import RunEvents  # noqa: E402

MAP = REPO / "dbc" / "examples" / "supplier_ecu.toml"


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
        # the restbus's on-change message: any number of frames is right, none here; no period to judge
        brk = by["ACP_BRK_TEST"]
        assert brk.ok and brk.frames == 0 and brk.cycle_ms is None and brk.expected_frames is None, brk
        assert any(line.startswith("ACP_BRK_TEST") and " event " in line for line in table(report).splitlines()), table(report)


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
    p = hil("check", *argv, timeout=60)
    assert p.returncode == 2 and where in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


# ---- against real processes on udp_multicast ------------------------------------------------
#
# hil check listens for CHECK_S seconds of its own clock, so the tests put that window where the
# thing it judges is running, from what that thing reports: the rig's PLANT_STATUS (ROLLING, then
# STOPPED or later) or the test sender's own first and last send. The drivers stamp hil check's
# process with the wall clock before it starts and after it exits (a window that holds its
# start-up too, so it is wider than the listening) and the tests assert that this lay inside the
# run before they judge a single frame count.

# hil check's figures that a loaded host moves (the frames read by its deadline, the period
# jitter) are printed and judged against these bounds:
COUNT_TOLERANCE = 0.10  # hil check's own tolerance: frames within 10 % (or 2) of duration / cycle;
# a window cuts each stream at both ends (+-1 frame), and a hil check descheduled at its deadline
# leaves the frames still queued unread (tens of ms on a loaded 2-core machine: a few frames)
JITTER_P99_CYCLES = 5  # p99 of abs(period - cycle) under 5 cycle times: the rig's own real-time
# time-out (peer_timeout_s: a receiver's supervision and the plant's command paths give up on a
# frame 5 cycles late), so a p99 inside it means no receiver would have gone to its safe state
# on account of the host; a busy core leaves the rig's p99 at a few ms (docs/testing.md)


def _in_netns(*role: str, timeout: float = 420) -> dict:
    p = run_in_private_netns([sys.executable, __file__, *role], capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, f"driver exit {p.returncode}\nstdout: {p.stdout}\nstderr: {p.stderr}"
    return json.loads(p.stdout.strip().splitlines()[-1])


def _window_text(res: dict) -> str:
    w, c = res["run"], res["check"]
    opened, closed = w.get("labels") or ("ROLLING", f"end of run ({w['end_phase']})")

    def rel(t):
        return "-" if t is None or w["rolling_s"] is None else f"{t - w['rolling_s']:+.3f} s"

    took = "" if None in (c["start_s"], c["stop_s"]) else f" ({c['stop_s'] - c['start_s']:.2f} s for a {CHECK_S:g} s window)"
    return f"{opened} at 0, {closed} at {rel(w['end_s'])}; hil check's process from {rel(c['start_s'])} to {rel(c['stop_s'])}{took}"


def _judge_healthy(report: dict, res: dict) -> None:
    """Every message inside hil check's own judgement, its count inside COUNT_TOLERANCE and its
    jitter inside JITTER_P99_CYCLES (the figures printed first, judged only once the window is
    known to lie inside the run)."""
    msgs = report["messages"]
    print("\n".join(f"  {name:18s} {m['frames']:4d} of {m['expected_frames']:5.0f} frames, period {m['period_ms'] or 0:.3f} ms, "
                    f"jitter p50/p99/max {m['jitter_p50_ms'] or 0:.2f}/{m['jitter_p99_ms'] or 0:.2f}/{m['jitter_max_ms'] or 0:.2f} ms"
                    for name, m in msgs.items()))  # fmt: skip
    for name, m in msgs.items():
        assert m["ok"], (name, m, _window_text(res))
        allowed = max(2.0, COUNT_TOLERANCE * m["expected_frames"])
        assert abs(m["frames"] - m["expected_frames"]) <= allowed, \
            f"{name}: {m['frames']} frames in the window, {m['expected_frames']:.0f} +- {allowed:.0f} expected; {_window_text(res)}"  # fmt: skip
        assert m["jitter_p99_ms"] < JITTER_P99_CYCLES * m["cycle_ms"], \
            f"{name}: period jitter p99 {m['jitter_p99_ms']:.2f} ms, at or past {JITTER_P99_CYCLES} cycles " \
            f"({JITTER_P99_CYCLES * m['cycle_ms']:g} ms)"  # fmt: skip


@pytest.mark.realtime
@pytest.mark.bus
@pytest.mark.slow
def test_check_passes_on_a_healthy_realtime_rig(tmp_path):
    res = _in_netns("rig", str(tmp_path))
    print(f"\n{res['stdout']}\n{_window_text(res) if res['run']['rolling_s'] else ''}; "
          f"the controller's first RUDDER_CMD {res['first_command_s']} s after ROLLING")
    assert res["run"]["rolling_s"] is not None, f"the rig never reported ROLLING: {res['rig']}\n{res['stderr']}"
    assert res["check"]["start_s"] is not None, f"hil check never started: {res['rig']}\n{res['stderr']}"
    # first where the window was: counts from a window partly outside the run judge the start-up
    # or the end of the run, not the rig
    outside = res["outside"]
    assert outside is None, f"hil check's window was not inside the rig's run: {outside}; {_window_text(res)}"
    assert res["rc"] == 0, f"hil check exit {res['rc']}:\n{res['stdout']}\n{res['stderr']}\n{_window_text(res)}\n" \
                           f"the controller's first RUDDER_CMD {res['first_command_s']} s after ROLLING; rig: {res['rig']}"  # fmt: skip
    _judge_healthy(json.loads(Path(res["json"]).read_text()), res)
    # the rig ran its whole duration and ended it itself
    assert res["run"]["end_phase"] == "TIME_UP" and res["rig_rc"] == 0, (res["run"], res["rig"])


def _sender_bound_pct(res: dict, m: dict) -> float:
    """How far the sender's own lateness can move a message's measured rate error, percent of
    its DBC cycle: (lateness at the window's last frame - at its first) / (frames - 1), the
    lateness being 0..max_late_s (the sender is a plain Python loop: a loaded host delays it)."""
    return 100 * res["sender"]["max_late_s"] / max(m["frames"] - 1, 1) / (m["cycle_ms"] * 1e-3)


# three faults at once, each on a message of its own: hil check must name each, with its reason,
# and no other (one sender's run for the three, where one each cost two more runs)
FAULTS = {
    "BRAKE_STATUS": ("--skip", r"missing"),
    "WHEEL_SPEEDS": ("--late", r"\(\+\d+\.\d %\)"),  # its figure is judged below: 50 % late
    "RUDDER_CMD": ("--corrupt", r"CRC errors"),
}


@pytest.mark.realtime
@pytest.mark.bus
def test_check_fails_on_a_faulty_bus_and_names_each_faulty_message(tmp_path):
    res = _in_netns("sender", str(tmp_path), *[a for message, (fault, _) in FAULTS.items() for a in (fault, message)])
    print(f"\n{res['stdout']}\n{_window_text(res)}; the sender at most {res['sender']['max_late_s'] * 1e3:.1f} ms late")
    assert res["outside"] is None, f"hil check's window was not inside the sender's sending: {res['outside']}; {_window_text(res)}"
    assert res["rc"] == 1, f"hil check exit {res['rc']} (1 expected):\n{res['stdout']}\n{res['stderr']}"
    report = json.loads(Path(res["json"]).read_text())
    bad = sorted(n for n, m in report["messages"].items() if not m["ok"])
    assert bad == sorted(FAULTS), f"{res['stdout']}\nthe sender at most {res['sender']['max_late_s'] * 1e3:.1f} ms late"
    for message, (fault, expected) in FAULTS.items():
        line = next(li for li in res["stdout"].splitlines() if li.startswith(message))
        assert re.search(expected, line), (fault, line)
    m = report["messages"]["WHEEL_SPEEDS"]
    # 50 % late as the sender sent it, within what the sender's own lateness can move it
    # (on an idle machine about 0.1 %), plus 0.5 % for the stamps
    allowed = 0.5 + _sender_bound_pct(res, m)
    print(f"WHEEL_SPEEDS: {m['rate_error_pct']:+.2f} % measured, 50 +- {allowed:.2f} % allowed")
    assert abs(m["rate_error_pct"] - 50.0) <= allowed, (m["rate_error_pct"], allowed, res["sender"])


@pytest.mark.realtime
@pytest.mark.bus
def test_check_passes_on_a_supplier_bus_through_the_signal_map(tmp_path):
    res = _in_netns("sender", str(tmp_path), "--signal-map", str(MAP))
    print(f"\n{res['stdout']}\n{_window_text(res)}; the sender at most {res['sender']['max_late_s'] * 1e3:.1f} ms late")
    assert res["outside"] is None, f"hil check's window was not inside the sender's sending: {res['outside']}; {_window_text(res)}"
    assert res["rc"] == 0, f"hil check exit {res['rc']}:\n{res['stdout']}\n{res['stderr']}"
    assert "BSCU_STAT" in res["stdout"] and "FCC_STAT" in res["stdout"]


# ---- roles for the processes started inside the namespace (python tests/bus/test_check.py ROLE) ----

CHECK_S = 2.0
# The rig's run, simulated seconds (= wall seconds in real time) from ROLLING: hil check's
# process, its start-up (it imports the whole CLI: 1.5 s idle) and its CHECK_S window and its
# exit, must lie inside it. Measured here 3.4-15.5 s in all with a core busy beside another
# engineer's work (docs/testing.md, "Real-time tests"), so twice the worst; the test asserts it did.
RIG_S = 30.0
SENDER_S = CHECK_S + 10.0  # the test sender's sending at most, from its READY: the same room (it stops once hil check exits)
STARTUP_S = 300.0  # the rig's own start-up limit (--startup-timeout's default)


def _check_cmd(out: Path, *extra: str) -> tuple[list[str], Path]:
    js = out / "check.json"
    return [*HIL, "check", "--bus", "udp_multicast", "--duration", str(CHECK_S),
            "--json", str(js), *extra], js  # fmt: skip


def _check(out: Path, *extra: str) -> dict:
    cmd, js = _check_cmd(out, *extra)
    start = time.time()
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    return {"rc": p.returncode, "stdout": p.stdout, "stderr": p.stderr, "json": str(js), "check": {"start_s": start, "stop_s": time.time()}}


def _send(args: list[str]) -> None:
    """The test sender: every message of the codec at its cycle time, some of them faulty. Its
    last line says when it sent its first and last frame (wall clock) and how late it ever was."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=SENDER_S)
    ap.add_argument("--signal-map", default=None)
    ap.add_argument("--skip", default=None)
    ap.add_argument("--late", default=None)  # sent at 1.5 times its cycle time
    ap.add_argument("--corrupt", default=None)  # every tenth frame's CRC byte flipped
    a = ap.parse_args(args)
    codec = load_codec(None, a.signal_map)
    names = [n for n in codec.message_names() if n != a.skip]
    period = {n: codec.cycle_time_s(n) * (1.5 if n == a.late else 1.0) for n in names}
    count = dict.fromkeys(names, 0)
    first = last = None
    max_late, ready = 0.0, False
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))  # the driver's word: hil check has exited
    with open_bus(parse_bus_spec("udp_multicast")) as bus:
        t0 = time.monotonic()
        due = dict.fromkeys(names, t0)
        while (now := time.monotonic()) < t0 + a.seconds and not stop:
            for n in names:
                if now >= due[n]:
                    msg = codec.encode(n, neutral_values(codec, n), count[n] & 0xF)
                    if n == a.corrupt and count[n] % 10 == 5:
                        msg.data[codec.e2e(n).crc_byte] ^= 0x5A
                    max_late = max(max_late, time.monotonic() - due[n])
                    bus.send(msg)
                    last = time.time()
                    first = first or last
                    count[n] += 1
                    due[n] = t0 + count[n] * period[n]  # from the start: no drift
            if not ready:
                print("READY", flush=True)  # its bus is open and its first frames are out
                ready = True
            time.sleep(max(0.0, min(due.values()) - time.monotonic()))
    print(json.dumps({"first_s": first, "last_s": last, "max_late_s": max_late, "period_s": period, "sent": count}), flush=True)


def _drive_sender(out: Path, args: list[str]) -> dict:
    sender = subprocess.Popen([sys.executable, __file__, "send", *args], stdout=subprocess.PIPE, text=True)
    sender.stdout.readline()  # READY: its bus is open, its first frames are out
    extra = args[args.index("--signal-map") : args.index("--signal-map") + 2] if "--signal-map" in args else []
    res = _check(out, *extra)
    time.sleep(0.5)  # hil check's exit is stamped: the sender's frames go on past the stamp
    sender.terminate()  # then it stops, its last frame after hil check's exit
    said = json.loads(sender.communicate(timeout=60)[0].strip().splitlines()[-1])
    c = res["check"]
    # the sender's sending is the run here: its first and last frame
    outside = (f"it began {said['first_s'] - c['start_s']:.3f} s before the sender's first frame" if c["start_s"] < said["first_s"]
               else f"it ended {c['stop_s'] - said['last_s']:.3f} s after the sender's last frame" if c["stop_s"] > said["last_s"]
               else None)  # fmt: skip
    return {**res, "sender": said, "outside": outside, "run": {"rolling_s": said["first_s"], "end_s": said["last_s"], "end_phase": None,
                                                           "labels": ("the sender's first frame", "its last")}}


def _drive_rig(out: Path) -> dict:
    """The rig beside hil check: hil check starts once the plant says ROLLING, and this keeps
    listening until the plant says the run has ended, to know where hil check's window lay."""
    from hil.bus.netns import in_private_netns

    assert in_private_netns(), "the rig driver runs inside a private namespace (the test starts it there)"
    events = RunEvents(load_codec())
    res = {"rc": None, "stdout": "", "stderr": "", "json": "", "check": {"start_s": None, "stop_s": None}, "outside": None,
           "first_command_s": None, "rig_rc": None}  # fmt: skip
    (out / "rig").mkdir(parents=True, exist_ok=True)
    rig_log = out / "rig-hil-run.log"
    with open_bus(parse_bus_spec("udp_multicast")) as bus, open(rig_log, "w") as log_fh:
        # hil run already in a private namespace starts its nodes right here, beside hil check;
        # this bus is open first, so the rig's first frame is heard
        rig = hil_start("run", "--bus", "udp_multicast", "--mode", "realtime", "--duration", str(RIG_S), "--controller", "lqr",
                        "--brakes", "ecu", "--out", str(out / "rig"), stdout=log_fh, stderr=subprocess.STDOUT)  # fmt: skip
        deadline = time.monotonic() + STARTUP_S + 60
        while not events.rolling and rig.poll() is None and time.monotonic() < deadline:
            msg = bus.recv(0.5)
            if msg is not None:
                events.observe(msg)
        check = None
        if events.rolling:
            cmd, js = _check_cmd(out)
            res["json"] = str(js)
            res["check"]["start_s"] = time.time()
            check = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            # until the run has ended and hil check has exited (its stamp taken when this loop
            # sees the exit: later than the exit, never earlier)
            next_poll = 0.0
            deadline = time.monotonic() + RIG_S + 120
            while (not events.ended or check.returncode is None) and time.monotonic() < deadline:
                msg = bus.recv(0.05)
                if msg is not None:
                    events.observe(msg)
                if check.returncode is None and time.monotonic() >= next_poll:
                    next_poll = time.monotonic() + 0.01
                    if check.poll() is not None:
                        res["check"]["stop_s"] = time.time()
                if rig.poll() is not None and msg is None and not events.ended:
                    break  # hil run is gone and its bus is quiet: no end of run will come
        if check is not None:
            if check.returncode is None:
                check.kill()
            res["stdout"], res["stderr"] = check.communicate(timeout=60)
            res["rc"] = check.returncode
            res["check"]["stop_s"] = res["check"]["stop_s"] or time.time()
        try:
            rig.wait(timeout=120)
        except subprocess.TimeoutExpired:
            rig.kill()
            rig.wait()
    res["rig_rc"] = rig.returncode
    tail = rig_log.read_text().strip().splitlines()[-3:]
    res["rig"] = f"exit {rig.returncode}: {tail}"
    res["run"] = events.window()
    if events.rolling and "RUDDER_CMD" in events.first_after_rolling:
        res["first_command_s"] = round(events.first_after_rolling["RUDDER_CMD"] - events.rolling_s, 4)
    if res["check"]["start_s"] is not None:
        res["outside"] = events.inside(res["check"]["start_s"], res["check"]["stop_s"])
    return res


def _drive(role: str, out: Path, args: list[str]) -> dict:
    if role == "sender":
        return _drive_sender(out, args)
    if role == "rig":
        return _drive_rig(out)
    raise SystemExit(f"unknown role {role!r}")


if __name__ == "__main__":
    if sys.argv[1] == "send":
        _send(sys.argv[2:])
    else:
        print(json.dumps(_drive(sys.argv[1], Path(sys.argv[2]), sys.argv[3:])), flush=True)
