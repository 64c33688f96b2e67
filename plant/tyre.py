"""Magic Formula tyre forces, eq. (8)-(13) of Dai et al. 2019.

Pure functions of slip, load and adhesion. Signs: a positive slip ratio is braking and gives a
positive braking force (the caller turns it against the direction of travel); a positive slip
angle gives a positive side force magnitude that the caller turns against the slip.
"""

from __future__ import annotations

import math

from plant.params import TyreCurve

_atan = math.atan
_sin = math.sin

# Eq. (12) divides by 1 - sigma; sigma reaches 1 only at 45 deg of slip angle with a locked
# wheel, far outside what the runs reach before they end. The clip keeps it finite.
_SIGMA_MAX = 0.95


def pure_force(curve: TyreCurve, x: float, fz_N: float, mu: float) -> float:
    """Eq. (8) with eq. (13): force of one pure-slip curve on a surface of adhesion ``mu``.

    Eq. (13) stretches the slip axis by mu0/mu and scales the force by mu/mu0: the initial
    stiffness stays, the peak falls with mu and moves to a smaller slip.
    """
    ratio = curve.mu0 / mu
    bx = curve.stiffness_b * x * ratio
    e = curve.curvature_e
    return fz_N * mu * _sin(curve.shape_c * _atan(bx - e * (bx - _atan(bx))))


def combined_forces(
    long: TyreCurve, lat: TyreCurve, slip: float, alpha_rad: float, fz_N: float, mu: float
) -> tuple[float, float]:
    """Eq. (11)-(12): longitudinal and lateral force under combined slip.

    Returns (braking force, side force), each signed like its slip. Both pure curves are read
    at the combined slip magnitude sigma and each force takes its share sigma_x/sigma,
    sigma_y/sigma of the result, so a tyre that brakes hard loses side force and vice versa.
    """
    if fz_N <= 0.0:
        return 0.0, 0.0
    inv = 1.0 / (1.0 + slip)
    sx = slip * inv
    sy = math.tan(alpha_rad) * inv
    sigma = math.sqrt(sx * sx + sy * sy)
    if sigma < 1e-9:
        return 0.0, 0.0
    if sigma > _SIGMA_MAX:
        sigma_c = _SIGMA_MAX
    else:
        sigma_c = sigma
    lam = sigma_c / (1.0 - sigma_c)  # inverse of sigma_x = s / (1 + s)
    fx = pure_force(long, lam, fz_N, mu) * (sx / sigma)
    fy = pure_force(lat, _atan(sigma_c), fz_N, mu) * (sy / sigma)
    return fx, fy
