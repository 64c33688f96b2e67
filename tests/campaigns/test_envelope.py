"""The controllers beyond the study's two runways: off-centre on one surface, a split the
rudder cannot hold, the trade between direction and deceleration, Mt* as the gears give it,
and a seeded slice of the envelope campaign (hil/config/campaigns/envelope.toml)."""

from __future__ import annotations

import copy
import tomllib
from importlib import resources

import numpy as np
import pytest

from controllers.mpc import MpcTuning
from hil.campaigns.grid import dominance, run_campaign
from hil.config.campaign import parse_campaign
from hil.config.scenario import load_scenario
from hil.sil.loop import run_sil
from tests.conftest import scenario


HARD_SPLIT = {"surface.mu_left": 0.6, "surface.mu_right": 0.08, "initial.speed_mps": 68.0,
              "braking.target_decel_mps2": 1.8, "sim.max_time_s": 240.0, "runway.length_m": 4000.0}  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["lqr", "mpc"])
def test_back_from_the_dry_side_and_held_there(controller):
    """5 m left on 0.9/0.3: both main gears on the dry half (the right one 1.2 m left of the
    split), so the split no longer lies between them. Within 1 m of the centre line by 15 s,
    and within it to the stop."""
    r = run_sil(scenario(**{"initial.lateral_offset_m": 5.0}), controller)
    s = r.series
    assert s["right_main_y_m"][0] > 0.0, "the case must start with both main gears on the dry side"
    inside = np.abs(s["y_m"]) < 1.0
    first = int(np.argmax(inside)) if inside.any() else None
    msg = (f"{controller}: first within 1 m at {None if first is None else s['t_s'][first]} s, "
           f"then worst {np.abs(s['y_m'][first:]).max() if first is not None else None} m, end {r.end_reason}")
    assert first is not None and s["t_s"][first] <= 15.0, msg
    assert inside[first:].all(), msg
    assert r.end_reason == "stopped", msg


@pytest.mark.slow
def test_mpc_keeps_a_split_the_rudder_cannot_hold_and_says_what_it_gave_up():
    """0.6/0.08 at 68 m/s, 1.8 m/s^2: the study's brakes and a neutral rudder yaw the aircraft
    off (none). mpc keeps the runway, and reports the braking it gave up for direction and what
    that cost in stop distance."""
    mpc = run_sil(scenario(**HARD_SPLIT), "mpc").metrics
    none = run_sil(scenario(**HARD_SPLIT), "none").metrics
    keys = ("left_runway", "max_abs_lateral_m", "decel_given_up_mps2", "mean_decel_mps2", "stop_distance_cost_m")
    msg = "; ".join(f"{name}: " + ", ".join(f"{k}={m[k]}" for k in keys) for name, m in (("mpc", mpc), ("none", none)))
    assert none["left_runway"], msg
    assert not mpc["left_runway"], msg
    assert mpc["decel_given_up_mps2"] > 0.1, msg
    assert mpc["stop_distance_cost_m"] > 0.0, msg


# point 25, draw 8 of the envelope campaign: 1.5 m toward the 0.05 half and heading 1.5 deg
# toward it, the right main gear (the only one on 0.5) 2.4 m from the split
GRIPPY_GEAR_ONLY = {"surface.mu_left": 0.05, "surface.mu_right": 0.5, "initial.speed_mps": 74.94,
                    "braking.target_decel_mps2": 1.881, "wind.crosswind_mps": 2.996, "model.weathercock": True,
                    "initial.lateral_offset_m": 1.461, "initial.heading_deg": 1.49, "aircraft.mass_kg": 61751.0,
                    "sim.max_time_s": 240.0, "runway.length_m": 4000.0}  # fmt: skip


@pytest.mark.slow
def test_mpc_keeps_the_main_gears_within_their_grip_where_only_one_gear_has_any():
    """Without the grip rows, mpc brakes the right gear at its most against the rudder (in the
    linear model a side force toward the centre); a tyre braked to its limit has no side force
    left, and the aircraft slides over the split onto 0.05 and off, its main gears at 10 deg
    of slip angle. With them the plan keeps the side force it asks of the main gears within
    what friction leaves after braking: the slip angle stays within a few degrees, the aircraft
    crosses the split only briefly, and it keeps the runway."""
    sc = scenario(**GRIPPY_GEAR_ONLY)
    on = run_sil(sc, "mpc")
    off = run_sil(sc, "mpc", controller_options={"tuning": MpcTuning(grip_share=0.0)})

    def alpha(r):  # the main gears' largest slip angle over the first 10 s, deg
        return float(np.abs(r.series["alpha_main_deg"][r.series["t_s"] <= 10.0]).max())

    msg = "; ".join(f"grip rows {k}: left {r.metrics['left_runway']}, max |y| {r.metrics['max_abs_lateral_m']:.2f} m, "
                    f"main gears' slip angle over 0-10 s at most {alpha(r):.2f} deg" for k, r in (("on", on), ("off", off)))
    assert off.metrics["left_runway"], msg
    assert not on.metrics["left_runway"], msg
    assert alpha(on) < 4.0 and alpha(off) > 2.0 * alpha(on), msg


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["lqr", "mpc-paper", "mpc"])
def test_the_gears_give_the_commanded_yaw_moment(controller):
    """paper-0.9-0.3: the plant's braking yaw moment against Mt*, every period above 3 m/s
    (below it the slip loops hold): within 10 % of the command or 10 kN m."""
    s = run_sil(load_scenario("paper-0.9-0.3"), controller).series
    rolling = s["speed_mps"] > 3.0
    cmd, got = s["yaw_moment_cmd_Nm"][rolling], s["brake_yaw_moment_Nm"][rolling]
    err, tol = np.abs(got - cmd), np.maximum(0.1 * np.abs(cmd), 1e4)
    worst = int(np.argmax(err - tol))
    assert (err <= tol).all(), (f"{controller}: {int((err > tol).sum())} of {err.size} periods outside; worst "
                                f"commanded {cmd[worst]:.0f}, delivered {got[worst]:.0f} N m")  # fmt: skip


@pytest.mark.slow
def test_the_study_brakes_still_give_the_split_its_moment():
    """The pilot flies the study's brakes: at Mt* = 0 a 0.9/0.3 split still yaws the aircraft
    (what the study's pilot fights), while the rig's brakes at Mt* = 0 do not."""
    pilot = run_sil(load_scenario("paper-0.9-0.3"), "pilot").series
    assert np.abs(pilot["brake_yaw_moment_Nm"] - pilot["yaw_moment_cmd_Nm"]).max() > 1e4


def _envelope_slice(pairs: list[list[float]], samples: int):
    src = resources.files("hil.config").joinpath("campaigns/envelope.toml")
    data = tomllib.loads(src.read_text())
    data = copy.deepcopy(data)
    data["grid"] = {"surface.mu_left,surface.mu_right": pairs}
    data["montecarlo"]["samples"] = samples
    return parse_campaign(data, str(src))


@pytest.mark.slow
def test_a_seeded_slice_of_the_envelope(tmp_path):
    """Six mu pairs (both orientations of three splits, among them the hardest), two draws each
    of speed, deceleration, wind, offset, heading and mass, all five controllers: mpc keeps the
    runway wherever another does, and no point breaks the envelope's rules."""
    camp = _envelope_slice([[0.9, 0.05], [0.05, 0.9], [0.7, 0.2], [0.2, 0.7], [0.5, 0.5], [0.9, 0.9]], samples=2)
    report = run_campaign(camp, tmp_path, dask="local:2", quiet=True)
    assert report.errors == 0, [r["error"] for r in report.rows if r["status"] != "ok"]
    d = dominance(report.rows)
    assert d is not None and d.points == 12, d
    keys = camp.grid_keys + camp.mc_keys
    lost = [({k: g["mpc"][k] for k in keys}, {c: r["max_abs_lateral_m"] for c, r in g.items()}) for g in d.lost]
    assert d.broken == 0, f"{d.broken} points break a rule; lost: {lost}; worse: {len(d.worse)} of {d.all_kept}"
