"""Magic Formula tyre forces, eq. (8)-(13) of Dai et al. 2019.

Pure functions of slip, load and adhesion. Signs: a positive slip ratio is braking and gives a
positive braking force (the caller turns it against the direction of travel); a positive slip
angle gives a positive side force magnitude that the caller turns against the slip.

The kernels (``pure``, ``combined``) take a curve as its four numbers (B, C, E, mu0) so that
the compiled plant step can call them; ``pure_force`` and ``combined_forces`` are the same on
``TyreCurve``s, for everything else.
"""

from __future__ import annotations

import math

from plant.jit import njit
from plant.params import TyreCurve

# Eq. (12) divides by 1 - sigma; sigma reaches 1 only at 45 deg of slip angle with a locked
# wheel, far outside what the runs reach before they end. The clip keeps it finite.
_SIGMA_MAX = 0.95


@njit
def pure(b: float, c: float, e: float, mu0: float, x: float, fz_N: float, mu: float) -> float:
    """Eq. (8) with eq. (13): force of one pure-slip curve on a surface of adhesion ``mu``.

    Eq. (13) stretches the slip axis by mu0/mu and scales the force by mu/mu0: the initial
    stiffness stays, the peak falls with mu and moves to a smaller slip.
    """
    ratio = mu0 / mu
    bx = b * x * ratio
    return fz_N * mu * math.sin(c * math.atan(bx - e * (bx - math.atan(bx))))


@njit
def combined(lon_b, lon_c, lon_e, lon_mu0, lat_b, lat_c, lat_e, lat_mu0, slip, alpha_rad, fz_N, mu):
    """Eq. (11)-(12): (braking force, side force) under combined slip, each signed like its slip.

    Both pure curves are read at the combined slip magnitude sigma and each force takes its
    share sigma_x/sigma, sigma_y/sigma of the result, so a tyre that brakes hard loses side
    force and vice versa.
    """
    if fz_N <= 0.0:
        return 0.0, 0.0
    inv = 1.0 / (1.0 + slip)
    sx = slip * inv
    sy = math.tan(alpha_rad) * inv
    sigma = math.sqrt(sx * sx + sy * sy)
    if sigma < 1e-9:
        return 0.0, 0.0
    sigma_c = _SIGMA_MAX if sigma > _SIGMA_MAX else sigma
    lam = sigma_c / (1.0 - sigma_c)  # inverse of sigma_x = s / (1 + s)
    fx = pure(lon_b, lon_c, lon_e, lon_mu0, lam, fz_N, mu) * (sx / sigma)
    fy = pure(lat_b, lat_c, lat_e, lat_mu0, math.atan(sigma_c), fz_N, mu) * (sy / sigma)
    return fx, fy


def curve_numbers(curve: TyreCurve) -> tuple[float, float, float, float]:
    """(B, C, E, mu0): a curve as the kernels take it."""
    return curve.stiffness_b, curve.shape_c, curve.curvature_e, curve.mu0


def pure_force(curve: TyreCurve, x: float, fz_N: float, mu: float) -> float:
    return pure(*curve_numbers(curve), x, fz_N, mu)


def combined_forces(
    long: TyreCurve, lat: TyreCurve, slip: float, alpha_rad: float, fz_N: float, mu: float
) -> tuple[float, float]:
    return combined(*curve_numbers(long), *curve_numbers(lat), slip, alpha_rad, fz_N, mu)
