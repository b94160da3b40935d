"""Factors of safety of circular slip surfaces: Bishop's simplified and Fellenius' methods.

For a slip mass cut into slices (:func:`.ground.slices`) with weights W = gamma h b plus
the external vertical loads on them, base inclinations alpha, widths b, a homogeneous
soil of cohesion c and friction angle phi and no pore pressure:

* Bishop (1955), simplified (moment equilibrium about the centre, interslice shear
  neglected):  F = sum[(c b + W tan phi) / m_alpha] / sum W sin alpha,
  m_alpha = cos alpha + sin alpha tan phi / F, solved by fixed-point iteration;
* Fellenius (1936), ordinary:  F = sum[c b / cos alpha + W cos alpha tan phi] /
  sum W sin alpha.

The **gravity factor** of a circle is the factor lambda on gamma at which its F is 1:
at F = 1, m_alpha = cos alpha + sin alpha tan phi is fixed and the equation is linear in
lambda,

    lambda = [sum (c b + P tan phi) / m1 - sum P sin alpha] / sum gamma A (sin alpha - tan phi / m1)

(A = h b the slice's area, P its external load, m1 = m_alpha at F = 1).  With c > 0 or
loads, F falls as lambda grows; the circle fails at every lambda above this one.

A circle whose driving moment is not positive, or with m_alpha <= ``M_FLOOR`` on a slice
at its F (Bishop's normal force unbounded), has F = inf (it cannot be the critical one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from coupler.errors import ConvergenceError, InputError
from coupler.validation.limit_analysis.bearing import check_friction_angle, check_nonnegative
from coupler.validation.limit_analysis.ground import Slices

__all__ = ["Soil", "bishop", "fellenius", "gravity_factor"]

#: fixed-point iterations allowed; relative tolerance on F
MAX_ITERATIONS = 200
TOLERANCE = 1e-12
#: m_alpha below this on a slice at the converged F: the circle is not admissible.  During
#: the iteration m_alpha is floored at it, so a start below the converged F (Fellenius')
#: that makes m_alpha <= 0 on a toe slice does not reject a circle that is admissible
M_FLOOR = 1e-6


@dataclass(frozen=True)
class Soil:
    """A homogeneous Mohr-Coulomb soil: cohesion [Pa], friction angle [deg], unit weight [N/m^3]."""

    cohesion: float
    phi_deg: float
    unit_weight: float

    def __post_init__(self):
        check_nonnegative("cohesion c", self.cohesion, "Pa")
        check_friction_angle(self.phi_deg)
        check_nonnegative("unit weight gamma", self.unit_weight, "N/m^3")

    @property
    def tan_phi(self) -> float:
        return math.tan(math.radians(self.phi_deg))


def _weights(s: Slices, soil: Soil, gravity_factor: float) -> np.ndarray:
    return gravity_factor * soil.unit_weight * s.area + s.load


def fellenius(s: Slices, soil: Soil, gravity_factor: float = 1.0) -> np.ndarray:
    """Fellenius' (ordinary) factor of safety of each circle [-] (inf: not admissible)."""
    w = _weights(s, soil, gravity_factor)
    drive = (w * s.sin).sum(axis=1)
    base = np.divide(s.width, s.cos, out=np.zeros_like(s.width), where=s.width > 0)
    resist = (soil.cohesion * base + w * s.cos * soil.tan_phi).sum(axis=1)
    ok = s.ok & (drive > 0)
    return np.where(ok, resist / np.where(ok, drive, 1.0), np.inf)


def bishop(
    s: Slices, soil: Soil, gravity_factor: float = 1.0, unconverged: str = "raise"
) -> np.ndarray:
    """Bishop's simplified factor of safety of each circle [-] (inf: not admissible).

    Fixed-point iteration from Fellenius' F to a relative change below ``TOLERANCE``
    (m_alpha floored at ``M_FLOOR`` on the way).  A circle still changing after
    ``MAX_ITERATIONS`` (seen: a 3-cycle through F where m_alpha <= 0 on a slice, i.e.
    no admissible F near it) raises a ConvergenceError (``unconverged="raise"``) or is
    NaN (``"nan"``: the searches skip and count it, search.py).
    """
    if unconverged not in ("raise", "nan"):
        raise InputError(f"bishop: unconverged must be 'raise' or 'nan', got {unconverged!r}")
    w = _weights(s, soil, gravity_factor)
    drive = (w * s.sin).sum(axis=1)
    ok = s.ok & (drive > 0)
    drive = np.where(ok, drive, 1.0)
    num = soil.cohesion * s.width + w * soil.tan_phi
    f = np.where(ok, fellenius(s, soil, gravity_factor), 1.0)
    f = np.where(f > 0, f, 1.0)
    for _ in range(MAX_ITERATIONS):
        m = s.cos + s.sin * soil.tan_phi / f[:, None]
        new = np.where(ok, (num / np.maximum(m, M_FLOOR)).sum(axis=1) / drive, 1.0)
        done = np.abs(new - f) <= TOLERANCE * np.abs(new)
        f = new
        if done.all():
            break
    else:
        if unconverged == "raise":
            raise ConvergenceError(f"Bishop: F not converged in {MAX_ITERATIONS} iterations")
    ok &= (s.cos + s.sin * soil.tan_phi / f[:, None] > M_FLOOR).all(axis=1)
    return np.where(done, np.where(ok, f, np.inf), np.nan)


def gravity_factor(s: Slices, soil: Soil) -> np.ndarray:
    """The factor lambda on gamma at which each circle's Bishop F is 1 [-] (module docstring).

    inf where the weight never fails the circle (or it is not admissible); 0 where the
    external loads alone fail it.
    """
    if soil.unit_weight == 0.0:
        raise InputError("gravity factor: needs a unit weight gamma > 0 N/m^3, got 0")
    m1 = s.cos + s.sin * soil.tan_phi
    ok = s.ok & (m1 > M_FLOOR).all(axis=1)
    m1 = np.where(m1 > M_FLOOR, m1, 1.0)
    per_weight = (soil.unit_weight * s.area * (s.sin - soil.tan_phi / m1)).sum(axis=1)
    held = ((soil.cohesion * s.width + s.load * soil.tan_phi) / m1 - s.load * s.sin).sum(axis=1)
    ok &= per_weight > 0
    lam = np.where(ok, held / np.where(ok, per_weight, 1.0), np.inf)
    return np.where(lam < 0, 0.0, lam)
