"""The aircraft on the runway: eq. (1)-(7) and (14) of Dai et al. 2019, plus actuators.

Frames: runway frame x along the runway, y to the left, heading psi counter-clockwise seen from
above; body frame x forward, y to the left (ISO 8855). Eq. (4)'s c(-Fx_rl + Fx_rr) fixes this:
the left main gear sits at +c.

The physics step itself, and how it integrates, is ``plant.kernel.advance`` (compiled); the
named states, inputs and outputs are ``plant.records``; this module is the plant around them.
"""

from __future__ import annotations

from dataclasses import astuple

import numpy as np

from plant import kernel as K
from plant.params import PlantConfig
from plant.records import AircraftState, PlantInputs, PlantOutputs, Sensors


class AircraftPlant:
    """The aircraft-on-ground plant. ``step(t, inputs)`` advances one control period."""

    def __init__(self, config: PlantConfig, steps_per_call: int = 1):
        self.config = config
        self.steps_per_call = int(steps_per_call)
        ac = config.aircraft
        v0 = config.initial_speed_mps
        initial = AircraftState(
            x_m=0.0,
            y_m=config.initial_lateral_m,
            heading_rad=config.initial_heading_rad,
            vx_mps=v0,
            vy_mps=0.0,
            yaw_rate_radps=0.0,
            nose_wheel_radps=v0 / ac.nose_gear.rolling_radius_m,  # spun up at touchdown
            left_wheel_radps=v0 / ac.main_gear.rolling_radius_m,
            right_wheel_radps=v0 / ac.main_gear.rolling_radius_m,
            rudder_rad=0.0,
            rudder_rate_radps=0.0,
            rudder_error_integral_rad_s=0.0,
            brake_left_Nm=0.0,
            brake_right_Nm=0.0,
            ax_mps2=0.0,
            ay_mps2=0.0,
            distance_m=0.0,
        )
        self._p = K.pack_parameters(config)
        self._patches = K.pack_patches(config)
        self._s = np.array(astuple(initial), dtype=float)
        self._u = np.zeros(K.N_INPUTS)
        self._o = np.zeros(K.N_OUTPUTS)
        fz_n, fz_main = ac.static_loads_N()
        self._o[[K.O_FZ_N, K.O_FZ_L, K.O_FZ_R, K.O_MU_L, K.O_MU_R]] = fz_n, fz_main, fz_main, config.runway.mu_left, config.runway.mu_right
        K.derive(self._p, self._s, self._o)

    @property
    def state(self) -> AircraftState:
        """A copy of the state now."""
        return AircraftState(*self._s.tolist())

    def state_array(self) -> np.ndarray:
        """A copy of the state now as the kernel's numbers (``plant.kernel``'s ``S_*`` order)."""
        return self._s.copy()

    def restart_from(self, state: np.ndarray) -> None:
        """Put the plant in ``state`` (the kernel's ``N_STATE`` numbers): the next step starts
        there. The loads of that step come from the state's own last accelerations, so the
        state alone decides it (an optimiser's trajectory is checked period by period so)."""
        self._s[:] = state
        K.derive(self._p, self._s, self._o)

    # ------------------------------------------------------------------ public
    def step(self, t_s: float, inputs: PlantInputs) -> PlantOutputs:
        """Advance from ``t_s`` by ``steps_per_call`` physics steps; return the outputs at the end."""
        u = self._u
        u[0], u[1], u[2] = inputs.rudder_cmd_rad, inputs.brake_cmd_left_Nm, inputs.brake_cmd_right_Nm
        if inputs.brake_applied_left_Nm is None:
            u[3] = 0.0
        else:
            u[3], u[4], u[5] = 1.0, inputs.brake_applied_left_Nm, inputs.brake_applied_right_Nm
        K.advance(self._p, self._s, u, self._patches, self.steps_per_call, self._o)
        return self.outputs(t_s + self.steps_per_call * self.config.physics_dt_s)

    def outputs(self, t_s: float) -> PlantOutputs:
        s = self._s.tolist()
        state = AircraftState(*s)
        # the sensors read the state directly (ideal sensors): wheels, yaw rate, accelerations,
        # lateral position, heading, and the ground speed of the outputs
        o = self._o.tolist()
        sensors = Sensors(s[K.S_WN], s[K.S_WL], s[K.S_WR], s[K.S_R], s[K.S_AX], s[K.S_AY], s[K.S_Y], s[K.S_PSI], o[K.O_SPEED])
        return PlantOutputs(t_s, state, sensors, *o)
