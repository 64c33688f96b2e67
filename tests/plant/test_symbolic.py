"""The symbolic plant (``plant.symbolic``, CasADi) against the compiled kernel it mirrors: one
physics step at random states equal to 1e-12, relative (the issue asks 1e-9; they agree to 1e-15), and 10 s trajectories under the same
inputs equal to 1e-6, at the envelope's corners (mu pairs, speeds, masses, crosswind with the
fin's weathercock force) and on a runway with a patch."""

from __future__ import annotations

import numpy as np
import pytest

from plant import kernel as K
from plant.symbolic import step_function
from tests.conftest import scenario


CORNERS = {  # the envelope's (hil/config/campaigns/envelope.toml) extremes
    "0.9/0.05, 80 m/s, 64.5 t, +10 m/s wind": {"surface.mu_left": 0.9, "surface.mu_right": 0.05, "initial.speed_mps": 80.0,
                                                "aircraft.mass_kg": 64500.0, "wind.crosswind_mps": 10.0},
    "0.05/0.9, 55 m/s, 50 t, -10 m/s wind": {"surface.mu_left": 0.05, "surface.mu_right": 0.9, "initial.speed_mps": 55.0,
                                              "aircraft.mass_kg": 50000.0, "wind.crosswind_mps": -10.0},
    "0.5/0.05, 80 m/s, 50 t": {"surface.mu_left": 0.5, "surface.mu_right": 0.05, "initial.speed_mps": 80.0, "aircraft.mass_kg": 50000.0},
    "0.9/0.9, 55 m/s, 64.5 t": {"surface.mu_left": 0.9, "surface.mu_right": 0.9, "initial.speed_mps": 55.0, "aircraft.mass_kg": 64500.0},
    "0.5/0.5, 67 m/s": {"surface.mu_left": 0.5, "surface.mu_right": 0.5, "initial.speed_mps": 67.0},
}  # fmt: skip


def _config(name: str):
    return scenario("paper-0.9-0.3", **{"model.weathercock": True, **CORNERS[name]}).plant


def _random_state(rng, cfg) -> np.ndarray:
    """A state such a run passes through: rolling at 5-80 m/s, wheels at -5..40 % slip, the
    rudder anywhere in its travel, brakes anywhere in their range, last accelerations braking."""
    ac = cfg.aircraft
    s = np.zeros(K.N_STATE)
    vx = rng.uniform(5.0, 80.0)
    s[[K.S_X, K.S_Y, K.S_PSI]] = rng.uniform(0, 2500), rng.uniform(-15, 15), rng.uniform(-0.15, 0.15)
    s[[K.S_VX, K.S_VY, K.S_R]] = vx, rng.uniform(-2, 2), rng.uniform(-0.2, 0.2)
    slips = rng.uniform(-0.05, 0.4, 3)
    s[K.S_WN] = vx * (1 - slips[0]) / ac.nose_gear.rolling_radius_m
    s[[K.S_WL, K.S_WR]] = vx * (1 - slips[1:]) / ac.main_gear.rolling_radius_m
    lim = ac.rudder.angle_limit_rad
    s[[K.S_DR, K.S_DR_RATE, K.S_DR_INT]] = rng.uniform(-lim, lim), rng.uniform(-0.5, 0.5), rng.uniform(-0.01, 0.01)
    s[[K.S_TB_L, K.S_TB_R]] = rng.uniform(0, ac.main_gear.max_brake_torque_Nm, 2)
    s[[K.S_AX, K.S_AY, K.S_DIST]] = rng.uniform(-4, 0), rng.uniform(-1.5, 1.5), rng.uniform(0, 2500)
    return s


def _kernel_step(p, patches, s, u, n=1) -> np.ndarray:
    s = s.copy()
    full = np.zeros(K.N_INPUTS)
    full[:3] = u
    K.advance(p, s, full, patches, n, np.zeros(K.N_OUTPUTS))
    return s


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))


@pytest.mark.parametrize("corner", list(CORNERS))
def test_one_step_equals_the_kernels_at_random_states(corner):
    cfg = _config(corner)
    p, patches = K.pack_parameters(cfg), K.pack_patches(cfg)
    f = step_function(p, patches)
    rng = np.random.default_rng(21)
    t_max, lim = cfg.aircraft.main_gear.max_brake_torque_Nm, cfg.aircraft.rudder.angle_limit_rad
    worst = (0.0, None)
    for _ in range(300):
        s = _random_state(rng, cfg)
        u = np.array([rng.uniform(-1.5 * lim, 1.5 * lim), *rng.uniform(-0.1 * t_max, 1.2 * t_max, 2)])  # beyond the limits too
        got, want = np.asarray(f(s, u)).ravel(), _kernel_step(p, patches, s, u)
        worst = max(worst, (_rel(got, want), (s, u)), key=lambda w: w[0])
    assert worst[0] <= 1e-12, f"{corner}: symbolic step differs from the kernel by {worst[0]:.3g} (relative) at {worst[1]}"


@pytest.mark.parametrize("corner", [next(iter(CORNERS)), "0.5/0.5, 67 m/s"])
def test_a_10_s_trajectory_equals_the_kernels(corner):
    cfg = _config(corner)
    p, patches = K.pack_parameters(cfg), K.pack_patches(cfg)
    f = step_function(p, patches)
    t_max, lim = cfg.aircraft.main_gear.max_brake_torque_Nm, cfg.aircraft.rudder.angle_limit_rad
    ac = cfg.aircraft
    s = np.zeros(K.N_STATE)
    s[K.S_VX] = cfg.initial_speed_mps
    s[K.S_WN] = s[K.S_VX] / ac.nose_gear.rolling_radius_m
    s[K.S_WL] = s[K.S_WR] = s[K.S_VX] / ac.main_gear.rolling_radius_m
    kern, sym = s.copy(), s.copy()
    worst = 0.0
    for i in range(10_000):  # 10 s of 1 ms steps: rudder swept through its travel, brakes stepped and split
        t = i * 1e-3
        u = np.array([lim * np.sin(0.9 * t), 0.35 * t_max * (t > 0.5), 0.2 * t_max * (t > 1.0) + 0.3 * t_max * (t > 6.0)])
        kern = _kernel_step(p, patches, kern, u)
        sym = np.asarray(f(sym, u)).ravel()
        worst = max(worst, _rel(sym, kern))
    assert worst <= 1e-6, f"{corner}: over 10 s the symbolic plant drifts from the kernel by {worst:.3g} (relative)"
    assert kern[K.S_VX] < cfg.initial_speed_mps - 5.0, "the trajectory did not brake: it tests nothing"


def test_a_runway_patch_is_where_the_kernel_has_it():
    cfg = scenario("paper-0.9-0.3", **{"surface.patch": [{"x_start_m": 100.0, "x_end_m": 200.0, "mu_left": 0.1, "mu_right": 0.8}]}).plant
    p, patches = K.pack_parameters(cfg), K.pack_patches(cfg)
    assert len(patches) == 1
    f = step_function(p, patches)
    rng = np.random.default_rng(5)
    for x in (50.0, 99.99, 150.0, 199.9, 230.0):  # the gears straddle the patch's ends at some of these
        s = _random_state(rng, cfg)
        s[K.S_X] = x
        u = np.array([0.0, 1e4, 2e4])
        assert _rel(np.asarray(f(s, u)).ravel(), _kernel_step(p, patches, s, u)) <= 1e-9, x
