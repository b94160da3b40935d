"""The critical slip circle of a slope and its limit gravity factor (deterministic search).

A circle is parametrised by its centre (xc, yc) and the elevation of its lowest point
yb = yc - r.  The search evaluates a grid of centres x radii, then refines the best
``REFINE_STARTS`` grid circles (distinct centres) with Nelder-Mead in (xc, yc, yb) and
keeps the lowest value.  The grid spans, with H the slope's height and L the horizontal
length of its face (toe to crest edge, oriented toe left):

* xc in [toe - (L + H)/2, crest + (L + H)/2], yc in [toe level + H/4, crest level + 2 (L + H)];
* yb from the base (or the toe level - H without one) up to the crest level - H/20.

Everything is deterministic (no random starts).  A circle on which Bishop's fixed-point
iteration does not converge (seen near the footing of a steep c-phi slope: the iterates
cycle through F where m_alpha <= 0 on a slice) is skipped and counted
(``Circle.skipped``), not an abort of the whole search.  The value searched for is Bishop's F
(:func:`critical_circle`) or the circle's gravity factor (:func:`limit_gravity_factor`):
each circle's F decreases with the factor on gamma, so the smallest circle factor is the
factor at which the critical F is 1 -- the definition, which the tests check by computing
the critical F there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from coupler.validation.limit_analysis.bishop import Soil, bishop, fellenius, gravity_factor
from coupler.validation.limit_analysis.ground import N_SLICES, Ground, slices

__all__ = ["Circle", "circle_factor", "critical_circle", "limit_gravity_factor"]

#: grid: centre columns, centre rows, radii per centre
GRID = (24, 24, 16)
#: grid circles (distinct centres) refined by Nelder-Mead
REFINE_STARTS = 3
#: value of a circle that is not admissible, for Nelder-Mead
_INADMISSIBLE = 1e30


@dataclass(frozen=True)
class Circle:
    """A slip circle in the input's coordinates and the value found on it.

    Attributes
    ----------
    xc, yc, radius : float
        Centre and radius [m].
    value : float
        Bishop's F [-] (:func:`critical_circle`) or the gravity factor [-]
        (:func:`limit_gravity_factor`).
    fellenius : float
        Fellenius' F on the same circle at the same gravity factor [-].
    skipped : int
        Circles the search skipped because Bishop's iteration did not converge on them
        (:func:`critical_circle`: grid circles and refinement trials; module docstring).
    """

    xc: float
    yc: float
    radius: float
    value: float
    fellenius: float
    skipped: int = 0


def circle_factor(
    g: Ground, soil: Soil, circle: Circle, gravity: float = 1.0, n: int = N_SLICES
) -> float:
    """Bishop's F of one circle given in the input's coordinates (``gravity`` on gamma)."""
    xc = float(g.to_input_x(circle.xc))  # the mirror is its own inverse
    return float(bishop(slices(g, xc, circle.yc, circle.radius, n), soil, gravity)[0])


def _grid(g: Ground, grid: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    h = g.height
    span = (g.crest - g.toe) + h
    xs = np.linspace(g.toe - 0.5 * span, g.crest + 0.5 * span, grid[0])
    ys = np.linspace(g.y[0] + 0.25 * h, g.y[-1] + 2.0 * span, grid[1])
    low = g.base if g.base is not None else g.y[0] - h
    ybs = np.linspace(low, g.y[-1] - 0.05 * h, grid[2])
    xc, yc, yb = np.meshgrid(xs, ys, ybs, indexing="ij")
    keep = yb < yc
    return xc[keep], yc[keep], yb[keep]


def _search(g: Ground, value, grid: tuple, n: int, skipped=None) -> np.ndarray:
    """(xc, yc, yb) of the lowest ``value(slices)`` found (oriented coordinates).

    A NaN value (Bishop not converged on that circle) is skipped; ``skipped`` (a
    one-element list) counts them."""
    skipped = [0] if skipped is None else skipped
    xc, yc, yb = _grid(g, grid)
    v = value(slices(g, xc, yc, yc - yb, n))
    skipped[0] += int(np.isnan(v).sum())
    order = np.argsort(v, kind="stable")
    starts, seen = [], set()
    for i in order:
        if not np.isfinite(v[i]) or len(starts) == REFINE_STARTS:
            break
        if (xc[i], yc[i]) not in seen:
            seen.add((xc[i], yc[i]))
            starts.append(np.array([xc[i], yc[i], yb[i]]))
    if not starts:
        return np.full(3, np.nan)

    def scalar(p):
        out = value(slices(g, p[0], p[1], p[1] - p[2], n))[0]
        skipped[0] += int(np.isnan(out))
        return out if np.isfinite(out) else _INADMISSIBLE

    step = 2.0 * np.ptp(xc) / max(grid[0] - 1, 1)  # two grid columns
    best, best_v = starts[0], scalar(starts[0])
    for p in starts:
        simplex = np.vstack([p, p + [step, 0, 0], p + [0, step, 0], p + [0, 0, step / 2]])
        res = minimize(
            scalar,
            p,
            method="Nelder-Mead",
            options={
                "initial_simplex": simplex,
                "xatol": 1e-6 * g.height,
                "fatol": 1e-10,
                "maxiter": 2000,
            },
        )
        if res.fun < best_v:
            best, best_v = res.x, res.fun
    return np.asarray(best)


def _circle(
    g: Ground, p: np.ndarray, soil: Soil, lam: float, value: float, n: int, skipped: int = 0
) -> Circle:
    s = slices(g, p[0], p[1], p[1] - p[2], n)
    return Circle(
        float(g.to_input_x(p[0])),
        float(p[1]),
        float(p[1] - p[2]),
        float(value),
        float(fellenius(s, soil, lam)[0]),
        int(skipped),
    )


def critical_circle(
    g: Ground, soil: Soil, gravity: float = 1.0, grid: tuple = GRID, n: int = N_SLICES
) -> Circle:
    """The circle of least Bishop factor of safety (``gravity`` multiplies gamma).

    Circles on which Bishop's iteration does not converge are skipped (they have no
    admissible F near the iterates, bishop.py); ``skipped`` of the result counts them."""

    def value(s):
        return bishop(s, soil, gravity, unconverged="nan")

    skipped = [0]
    p = _search(g, value, grid, n, skipped)
    f = value(slices(g, p[0], p[1], p[1] - p[2], n))[0] if np.isfinite(p).all() else np.inf
    return (
        _circle(g, p, soil, gravity, f, n, skipped[0])
        if np.isfinite(f)
        else Circle(*[np.nan] * 3, np.inf, np.inf, skipped[0])
    )


def limit_gravity_factor(g: Ground, soil: Soil, grid: tuple = GRID, n: int = N_SLICES) -> Circle:
    """The least gravity factor over circles: the factor on gamma at which the critical F is 1.

    ``value`` of the result is the factor (inf if the weight fails no circle, 0 if the
    loads alone fail one); the circle is the one that fails first.
    """

    def value(s):
        return gravity_factor(s, soil)

    p = _search(g, value, grid, n)
    lam = value(slices(g, p[0], p[1], p[1] - p[2], n))[0] if np.isfinite(p).all() else np.inf
    if not np.isfinite(lam):
        return Circle(*[np.nan] * 3, np.inf, np.inf)
    return _circle(g, p, soil, lam, lam, n)
