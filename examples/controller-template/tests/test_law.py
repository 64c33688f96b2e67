"""The template's own tests, run where the rig is installed: ``pytest`` in this folder (or the
rig's suite, tests/test_plugins.py, runs them)."""

from __future__ import annotations

import math

import pytest

from controllers.types import Measurement, Mode
from hil.config.scenario import load_scenario
from hil.sil.loop import controller_context, run_sil
from template_pd.law import PdLaw


def _meas(y_m=0.0, heading_rad=0.0, valid=True) -> Measurement:
    v = 60.0
    return Measurement(v / 0.6, v / 0.6, v / 0.6, 0.0, -2.0, 0.0, y_m, heading_rad, v, valid)


def test_it_steers_back_toward_the_centre_line():
    law = PdLaw(controller_context(load_scenario("paper-0.9-0.3")))
    left = law.step(0.0, _meas(y_m=2.0))
    right = PdLaw(law_ctx := controller_context(load_scenario("paper-0.9-0.3"))).step(0.0, _meas(y_m=-2.0))
    assert left.rudder_cmd_rad < 0 < right.rudder_cmd_rad and left.yaw_moment_cmd_Nm <= 0 <= right.yaw_moment_cmd_Nm
    assert abs(left.rudder_cmd_rad) <= law_ctx.aircraft.rudder.angle_limit_rad


def test_invalid_inputs_give_the_safe_state():
    law = PdLaw(controller_context(load_scenario("paper-0.9-0.3")))
    cmd = law.step(0.0, _meas(valid=False))
    assert cmd.mode == Mode.SAFE and cmd.rudder_cmd_rad == 0.0 and cmd.brake_left_Nm == cmd.brake_right_Nm


@pytest.mark.parametrize("scenario, limit_m", [("paper-0.9-0.3", 1.0), ("paper-0.9-0.7", 0.5)])
def test_it_keeps_the_studys_runways(scenario, limit_m):
    m = run_sil(load_scenario(scenario), "template-pd" if _installed() else PdLaw).metrics
    msg = f"{scenario}: max |y| {m['max_abs_lateral_m']:.3f} m, stop {m['stop_distance_m']} m"
    assert m["status"] == "completed" and not m["left_runway"] and m["max_abs_lateral_m"] < limit_m, msg
    assert math.isclose(m["mean_decel_mps2"], 2.0, rel_tol=0.1), msg


def _installed() -> bool:
    from hil.plugins import registered

    return "template-pd" in registered()
