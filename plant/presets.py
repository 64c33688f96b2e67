"""Aircraft presets, each value with its source.

Sources, cited by tag next to each value:
  [JSB-A320]  JSBSim aircraft/A320/A320.xml (shipped in the ``jsbsim`` PyPI wheel)
  [JSB-737]   JSBSim aircraft/737/737.xml (same wheel)
  [RANKIN]    Rankin, Krauskopf, Lowenberg, Coetzee, "Nonlinear analysis of lateral loading
              during taxiway turns", J. Comput. Nonlinear Dyn. 5(2) 2009 (A320-class model;
              public MATLAB port goghino/aw_model, parameters.m)
  [APD-A320]  Airbus, A320 Aircraft Characteristics, Airport and Maintenance Planning
  [APD-737]   Boeing, 737 Airplane Characteristics for Airport Planning
  [PAC89]     Bakker, Nyborg, Pacejka, SAE 870421 (1987) / Pacejka '89 car coefficient set
  [QUICK]     the project's own feasibility model, shared/design/REFERENCES.md
  guess       engineering estimate; the reason stands beside it
"""

from __future__ import annotations

import math

from plant.params import (
    AircraftParams,
    BrakeActuatorParams,
    GearParams,
    RudderServoParams,
    TyreCurve,
)


def curve_with_peak(mu0: float, shape_c: float, curvature_e: float, peak_slip: float) -> TyreCurve:
    """A Magic Formula curve whose force peaks at ``peak_slip`` on the reference surface."""
    unit = TyreCurve(mu0=mu0, shape_c=shape_c, stiffness_per_load=shape_c * mu0, curvature_e=curvature_e)
    # with B = 1 the peak sits at unit.peak_slip; scale B so it sits at peak_slip
    b = unit.peak_slip / peak_slip
    return TyreCurve(mu0=mu0, shape_c=shape_c, stiffness_per_load=b * shape_c * mu0, curvature_e=curvature_e)


# Longitudinal: C = 1.65 is b0 of [PAC89]; E = 0; peak slip 0.12 is a guess inside the
# 0.10-0.15 usually quoted for aircraft radials (REFERENCES.md). mu0 = 0.9: the curve is the
# dry runway of the paper's left side, so eq. (13) scales it down for the wet/icy side.
LONGITUDINAL = curve_with_peak(mu0=0.9, shape_c=1.65, curvature_e=0.0, peak_slip=0.12)

# Lateral: the initial slope is [JSB-737]'s FGLGear side-force curve (B 0.06/deg, C 2.8, D = mu)
# at D = 0.9: 0.06 * 2.8 * 0.9 = 0.1512 per degree. JSBSim's own shape (C 2.8, E 1.03) reverses
# the side force past about 45 deg of slip, which eq. (13)'s stretch reaches at 15 deg on
# mu 0.3; C = 2, E = 0 keeps the slope, peaks at 11.9 deg (JSBSim: about 10.5 deg) and never
# changes sign (F/Fz = D 2Bx / (1 + (Bx)^2)).
LATERAL = TyreCurve(mu0=0.9, shape_c=2.0, stiffness_per_load=0.06 * 2.8 * 0.9 * 180.0 / math.pi, curvature_e=0.0)

# Rudder servo (Fig. 4a). The paper gives no figures. guess: closed loop about 20 rad/s,
# damping 0.8 (J s^2 + (d + Kd) s + Kp with J 5, d + Kd 160, Kp 2000), integral slow
# (Ki/Kp = 2 /s); rate 40 deg/s is a typical transport rudder rate.
RUDDER_SERVO = RudderServoParams(
    surface_inertia_kgm2=5.0,
    hinge_damping_Nms=100.0,
    kp_Nm_per_rad=2000.0,
    ki_Nm_per_rad_s=4000.0,
    kd_Nms_per_rad=60.0,
    torque_limit_Nm=2000.0,
    rate_limit_radps=math.radians(40.0),
    angle_limit_rad=math.radians(20.0),  # the paper's +/-20 deg, Section 4.5
)

# Brake hydraulics (Fig. 4b). guess: 60 ms lag and 300 kN m/s, typical of carbon brakes
# with electro-hydraulic servo valves; full torque in about 0.3 s.
BRAKES = BrakeActuatorParams(time_constant_s=0.06, rate_limit_Nmps=300e3)


def _main_gear() -> GearParams:
    return GearParams(
        rolling_radius_m=0.56,  # guess: 46x17R20 (0.584 m free radius [APD-A320]) with 4 % deflection
        spin_inertia_kgm2=60.0,  # guess: 2 wheels x 30 kg m^2 (REFERENCES: 20-40 per wheel)
        rolling_resistance=0.02,  # guess: radial aircraft tyre on dry concrete, 0.01-0.02
        max_brake_torque_Nm=90e3,  # guess: 2 brakes x 45 kN m (REFERENCES: 30-60 kN m a wheel)
        longitudinal=LONGITUDINAL,
        lateral=LATERAL,
    )


def _nose_gear() -> GearParams:
    return GearParams(
        rolling_radius_m=0.37,  # guess: 30x8.8R15 nose tyre (0.38 m free) [APD-A320]
        spin_inertia_kgm2=10.0,  # guess: 2 small wheels x 5 kg m^2
        rolling_resistance=0.02,  # guess, as the main gear
        max_brake_torque_Nm=0.0,  # nose wheels are unbraked
        longitudinal=LONGITUDINAL,
        lateral=LATERAL,
    )


def _rudder_coefficient(cn_dr_per_rad: float, wing_area: float, span: float, fin_area: float, arm: float) -> float:
    """C_dr of eq. (14) from a yaw-moment derivative: C_dr S_r b_r = |Cn_dr| S_w span."""
    return abs(cn_dr_per_rad) * wing_area * span / (fin_area * arm)


A320 = AircraftParams(
    name="a320",
    mass_kg=64000.0,  # [JSB-A320] landing configuration; A320 MLW 64.5 t [APD-A320]
    yaw_inertia_kgm2=3.34e6,  # [RANKIN]; [JSB-A320] has 4.88e6, [QUICK] used 4.0e6
    nose_to_cg_m=11.5,  # [RANKIN] range 11.2-11.7
    main_to_cg_m=1.0,  # [RANKIN] range 0.8-1.45
    half_track_m=3.795,  # track 7.59 m [APD-A320]
    cg_height_m=2.7,  # [RANKIN] range 2.6-2.9
    wing_area_m2=122.4,  # [JSB-A320]
    wingspan_m=34.1,  # [APD-A320]
    drag_coefficient=0.067,  # [RANKIN] ground roll
    rudder_area_m2=21.5,  # vertical tail area [JSB-A320]
    rudder_arm_m=16.0,  # guess: CG to fin aerodynamic centre, scaled from the 737's 13.6 m by fuselage length
    rudder_coefficient_per_rad=_rudder_coefficient(0.09, 122.4, 34.1, 21.5, 16.0),  # guess Cn_dr 0.09 /rad, mid of 0.07-0.11
    fin_sideforce_per_rad=-0.6,  # guess: C_Y_beta of a transport, fin-dominated, -0.5 to -1.0 /rad
    weathercock_cn_per_rad=0.26,  # [JSB-737] Cn_beta, taken for the A320 class too
    nose_gear=_nose_gear(),
    main_gear=_main_gear(),
    rudder=RUDDER_SERVO,
    brakes=BRAKES,
)

B737_800 = AircraftParams(
    name="b737-800",
    mass_kg=66360.0,  # 737-800 maximum landing weight [APD-737]
    yaw_inertia_kgm2=2.69e6,  # [JSB-737] loaded
    nose_to_cg_m=11.5,  # [JSB-737]
    main_to_cg_m=0.95,  # [JSB-737]
    half_track_m=2.86,  # track 5.72 m [APD-737]
    cg_height_m=1.1,  # [JSB-737]; low for the type, kept to stay comparable with JSBSim
    wing_area_m2=108.8,  # [JSB-737]
    wingspan_m=34.3,  # [JSB-737]
    drag_coefficient=0.135,  # [JSB-737] flaps, gear and spoilers out
    rudder_area_m2=27.6,  # [JSB-737] vertical tail
    rudder_arm_m=13.6,  # [JSB-737]
    rudder_coefficient_per_rad=_rudder_coefficient(0.20, 108.8, 34.3, 27.6, 13.6),  # [JSB-737] Cn_dr -0.20 /rad
    fin_sideforce_per_rad=-0.6,  # guess, as for the A320
    weathercock_cn_per_rad=0.26,  # [JSB-737]
    nose_gear=_nose_gear(),
    main_gear=_main_gear(),
    rudder=RUDDER_SERVO,
    brakes=BRAKES,
)

PRESETS: dict[str, AircraftParams] = {"a320": A320, "b737-800": B737_800}
