"""The emulated brake ECU's failed hydraulics (plant.ecu_model: ``capacity``) and its monitor:
the brake follows its command only up to what is left, the ECU tells it from its model of a
sound brake, and a sound brake is never reported, whatever its commands and its anti-skid do."""

from __future__ import annotations

import math

import pytest

from plant.ecu_model import BrakeEcu, EcuFault
from plant.presets import A320

PERIOD_S = 0.01
T_MAX = A320.main_gear.max_brake_torque_Nm
ROLLING = (190.0, 125.0, 125.0)  # nose, left, right (rad/s): no slip to speak of


def _run(ecu: BrakeEcu, periods: range, cmd, wheels=ROLLING, capacity=(1.0, 1.0)):
    return [ecu.step(k * PERIOD_S, PERIOD_S, cmd(k) if callable(cmd) else cmd, wheels, capacity) for k in periods]


def test_a_lost_brake_gives_nothing_and_is_hydraulic_within_the_tolerance_over_the_rate_limit():
    ecu = BrakeEcu(A320)
    before = _run(ecu, range(100), (40000.0, 30000.0))
    assert {s.fault for s in before} == {EcuFault.NONE}
    after = _run(ecu, range(100, 200), (40000.0, 30000.0), capacity=(0.0, 1.0))
    first = next(i for i, s in enumerate(after) if s.fault == EcuFault.HYDRAULIC)
    # 10 % of 90 kN m short at the 300 kN m/s rate limit: 30 ms, the third period after the failure
    expected = math.ceil(0.1 * T_MAX / A320.brakes.rate_limit_Nmps / PERIOD_S) - 1
    assert first == expected, [(round(s.left_applied_Nm), s.fault.name) for s in after[:6]]
    assert after[-1].left_applied_Nm < 1.0 and after[-1].right_applied_Nm == pytest.approx(30000.0, rel=1e-6), after[-1]
    assert all(s.fault == EcuFault.HYDRAULIC and not s.command_lost for s in after[first:])


def test_a_brake_at_half_capacity_gives_half_its_maximum_and_is_reported_only_when_asked_for_more():
    ecu = BrakeEcu(A320)
    low = _run(ecu, range(200), (0.4 * T_MAX, 0.4 * T_MAX), capacity=(1.0, 0.5))
    assert {s.fault for s in low} == {EcuFault.NONE}, "below what is left the brake follows: nothing to see"
    high = _run(ecu, range(200, 400), (T_MAX, T_MAX), capacity=(1.0, 0.5))
    assert high[-1].right_applied_Nm == pytest.approx(0.5 * T_MAX, rel=1e-6) and high[-1].fault == EcuFault.HYDRAULIC


def test_a_sound_brake_is_never_hydraulic_under_steps_antiskid_and_time_outs():
    ecu = BrakeEcu(A320)

    def cmd(k):  # full steps both ways, then a command time-out
        return None if k >= 300 else ((T_MAX, 0.0) if (k // 25) % 2 else (0.0, T_MAX))

    skid = (190.0, 60.0, 125.0)  # the left wheel at slip 0.55: its anti-skid releases
    states = _run(ecu, range(150), cmd) + _run(ecu, range(150, 400), cmd, wheels=skid)
    assert not [s for s in states if s.fault == EcuFault.HYDRAULIC]
    assert any(s.antiskid_left for s in states) and states[-1].fault == EcuFault.CMD_TIMEOUT and states[-1].command_lost


def test_commands_lost_under_a_hydraulic_fault_still_say_so():
    ecu = BrakeEcu(A320)
    _run(ecu, range(50), (40000.0, 40000.0))
    st = _run(ecu, range(50, 100), lambda k: None, capacity=(0.0, 1.0))[-1]
    assert st.fault == EcuFault.HYDRAULIC and st.command_lost, st
