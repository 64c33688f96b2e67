"""Reaction predicates (a spec's ``react``): read against the DBC, and timed on a bus.log made of
real frames through python-can's logger, where the answer is known to the millisecond."""

from __future__ import annotations

import can
import pytest

from hil.acceptance.judge import judge_reactions, run_frames
from hil.bus.codec import RigCodec
from hil.config.reaction import parse_reaction
from hil.errors import ConfigError

CODEC = RigCodec()
SAFE_AFTER_STOP = "CTRL_STATUS.Mode == SAFE within 50 ms of WHEEL_SPEEDS stopping"


def react(text: str):
    return parse_reaction(text, "spec.toml", "R.check[1].react", CODEC)


def test_value_names_come_from_the_dbc():
    r = react(SAFE_AFTER_STOP)
    assert (r.response.message, r.response.signal, r.response.value, r.limit_s) == ("CTRL_STATUS", "Mode", 2.0, 0.05), r
    assert r.trigger.stopping and r.trigger.message == "WHEEL_SPEEDS", r
    t = react("BRAKE_STATUS.Fault == CMD_TIMEOUT within 0.2 s of PLANT_STATUS.CommandTimeout != NONE")
    assert (t.trigger.signal, t.trigger.op, t.trigger.value, t.limit_s, t.unit) == ("CommandTimeout", "!=", 0.0, 0.2, "s"), t


@pytest.mark.parametrize("text, said", [
    ("CTRL_STATUS.Mode == SAFE after WHEEL_SPEEDS stopping", "expected 'MESSAGE.Signal OP VALUE within N ms"),
    ("CTRL_STATUS.Mood == SAFE within 50 ms of WHEEL_SPEEDS stopping", "expected a signal of CTRL_STATUS (Mode, "),
    ("CTRL_STATUS.Mode == SAVE within 50 ms of WHEEL_SPEEDS stopping", "CTRL_STATUS.Mode (INIT, ACTIVE, SAFE, FINISHED), got 'SAVE'"),
    ("CTRL_STATUS.Mode == SAFE within 50 ms of WHEEL_SPEED stopping", "expected a message of the DBC (WHEEL_SPEEDS, "),
    ("CTRL_STATUS.Mode == SAFE within 0 ms of WHEEL_SPEEDS stopping", "expected a positive time limit"),
    ("WHEEL_SPEEDS stopping within 50 ms of CTRL_STATUS.Mode == 2", "expected a response 'MESSAGE.Signal OP VALUE'"),
    ("RUDDER_CMD.RudderAngleCmd > LEFT within 50 ms of WHEEL_SPEEDS stopping", "RUDDER_CMD.RudderAngleCmd (it has none)"),
])  # fmt: skip
def test_a_bad_reaction_is_one_error_naming_it(text, said):
    with pytest.raises(ConfigError, match=r"^spec.toml: R.check\[1\].react: ") as e:
        react(text)
    assert said in str(e.value), str(e.value)


def _log(tmp_path, sensors_until_s: float, safe_at_s: float | None, end_s: float = 1.5):
    """A bus.log of a real-time run: WHEEL_SPEEDS and RUDDER_CMD every 10 ms (the sensors up to
    ``sensors_until_s``), CTRL_STATUS every 100 ms, ACTIVE then SAFE from ``safe_at_s``."""
    frames = []
    wheels = {"NoseWheelSpeed": 80.0, "LeftMainWheelSpeed": 60.0, "RightMainWheelSpeed": 60.0}
    for k in range(int(round(end_s / 0.01)) + 1):
        t = k * 0.01
        if t <= sensors_until_s + 1e-9:
            frames.append((t, CODEC.encode("WHEEL_SPEEDS", wheels, k)))
        frames.append((t + 0.002, CODEC.encode("RUDDER_CMD", {"RudderAngleCmd": 1.0}, k)))
        if k % 10 == 0:
            mode = 2 if safe_at_s is not None and t >= safe_at_s else 1
            frames.append((t + 0.003, CODEC.encode("CTRL_STATUS", {"Mode": mode, "FaultFlags": 0, "SolveTimeUs": 100,
                                                                   "YawMomentCmd": 0.0}, k // 10)))  # fmt: skip
    if safe_at_s is not None:  # the mode change is sent at once, not at the next cycle
        frames.append((safe_at_s, CODEC.encode("CTRL_STATUS", {"Mode": 2, "FaultFlags": 1, "SolveTimeUs": 0, "YawMomentCmd": 0.0}, 15)))
    path = tmp_path / "bus.log"
    with can.Logger(str(path)) as log:
        for t, msg in sorted(frames, key=lambda f: f[0]):
            msg.timestamp = 1000.0 + t
            log(msg)
    return path


def test_a_reaction_is_timed_from_the_last_sensor_frame_to_the_first_safe_status(tmp_path):
    log = _log(tmp_path, sensors_until_s=1.0, safe_at_s=1.045)
    fast, slow = judge_reactions((react(SAFE_AFTER_STOP), react(SAFE_AFTER_STOP.replace("50 ms", "40 ms"))), run_frames(log, CODEC), CODEC)
    assert fast.passed and fast.measured == pytest.approx(45.0, abs=1e-3) and fast.unit == "ms", fast
    assert not slow.passed and slow.line() == "CTRL_STATUS.Mode == SAFE after WHEEL_SPEEDS stopping = 45 ms, limit <= 40 ms", slow.line()


def test_a_reaction_whose_trigger_or_response_never_came_fails_saying_so(tmp_path):
    running = _log(tmp_path, sensors_until_s=1.5, safe_at_s=None)
    (no_stop,) = judge_reactions((react(SAFE_AFTER_STOP),), run_frames(running, CODEC), CODEC)
    assert not no_stop.passed and "WHEEL_SPEEDS did not stop" in no_stop.why, no_stop
    (tmp_path / "b").mkdir()
    silent = _log(tmp_path / "b", sensors_until_s=1.0, safe_at_s=None)
    (never,) = judge_reactions((react(SAFE_AFTER_STOP),), run_frames(silent, CODEC), CODEC)
    assert not never.passed and never.why == "no CTRL_STATUS.Mode == SAFE on the bus after WHEEL_SPEEDS stopping", never
    (signal,) = judge_reactions((react("CTRL_STATUS.Mode == SAFE within 50 ms of PLANT_STATUS.Phase == STOPPED"),), run_frames(silent, CODEC),
                                CODEC)
    assert not signal.passed and signal.why == "PLANT_STATUS.Phase == STOPPED never on the bus in this run", signal
