"""The slope's own derived numbers: the footing's motion and settlement, the toe,
and the four Gauss points of interest of Fig. 7.

Pure numpy on the :mod:`workflows.run.data` contract; no plotting, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workflows.output.fields import cauchy, min_principal

FOOTING = "footing"
"""The slope's rigid body (workflows/scenes/slope/problem.py)."""


def footing_numbers(run, step) -> dict:
    """Footing motion and settlement of one step.

    Returns a dict with ``u_x``, ``u_y`` [m], ``rotation`` [rad], ``tilt_deg``
    (positive = counter-clockwise) and ``max_settlement`` (largest downward
    nodal displacement of the whole mesh [m], with its node).
    """
    ux, uy, theta = (float(v) + 0.0 for v in step.bodies[FOOTING])  # + 0.0: no "-0"
    u = np.asarray(step.displacement)
    node = int(np.argmin(u[:, 1]))
    return {
        "u_x": ux,
        "u_y": uy,
        "rotation": theta,
        "tilt_deg": float(np.degrees(theta)),
        "max_settlement": float(-u[node, 1]),
        "max_settlement_node": node,
    }


def toe_point(run) -> np.ndarray:
    """The slope toe: the left-most surface node at the lowest surface level [m]."""
    surf = run.nodes[np.asarray(run.boundary["surface"], dtype=int)]
    low = surf[np.isclose(surf[:, 1], surf[:, 1].min(), atol=1e-9 * np.ptp(run.nodes))]
    return low[np.argmin(low[:, 0])]


@dataclass(frozen=True)
class PointOfInterest:
    """One Gauss point picked for an RVE panel (Fig. 7).

    Attributes
    ----------
    label : str
        Panel letter "A".."D".
    element, gauss : int
        Element and Gauss-point index into ``StepData.F`` etc.
    X : ndarray (2,)
        Reference coordinates [m].
    reason : str
        Why it was chosen, for captions.
    """

    label: str
    element: int
    gauss: int
    X: np.ndarray
    reason: str


def _ranked_footing_compression(run, sigma) -> np.ndarray:
    """Gauss points of elements touching the footing, most compressive first."""
    foot = np.isin(run.cells, np.asarray(run.boundary["footing"], dtype=int)).any(axis=1)
    s_min = min_principal(sigma)
    flat = [(s_min[e, g], e * 4 + g) for e in np.flatnonzero(foot) for g in range(4)]
    return np.array([k for _, k in sorted(flat)], dtype=int)


def _ranked_nearest(run, point) -> np.ndarray:
    d = np.linalg.norm(run.gauss_points.reshape(-1, 2) - np.asarray(point), axis=1)
    return np.argsort(d, kind="stable")


def _ranked_fewest_contacts(step, sigma) -> np.ndarray:
    """Fewest contacts first; ties broken by the least compressive mean stress,
    then (e.g. among RVEs without contacts, all stress-free) by the largest det F."""
    mean = np.trace(sigma, axis1=-2, axis2=-1).reshape(-1) / 2.0
    J = np.linalg.det(np.asarray(step.F)).reshape(-1)
    return np.lexsort((-J, -mean, np.asarray(step.contacts).reshape(-1)))


def points_of_interest(run, step) -> list[PointOfInterest]:
    """Four distinct Gauss points for the RVE panels of Fig. 7.

    A: the most compressive (smallest principal Cauchy stress) Gauss point of
    the elements under the footing, which sits under the loaded footing edge;
    B: the Gauss point nearest to the load point; C: the one nearest to the
    slope toe, where a slip surface would surface; D: the one with the fewest
    contacts (the tension zone behind the footing), ties broken by the least
    compressive mean stress, then the largest det F.  A point already taken
    goes to the next in rank.
    """
    sigma = cauchy(step)
    top = run.nodes[np.asarray(run.boundary["footing"], dtype=int), 1].max()
    rankings = [
        ("A", _ranked_footing_compression(run, sigma), "highest compression under the footing"),
        ("B", _ranked_nearest(run, (run.footing["load_x"], top)), "below the load point"),
        ("C", _ranked_nearest(run, toe_point(run)), "at the slope toe"),
        ("D", _ranked_fewest_contacts(step, sigma), "fewest contacts"),
    ]
    taken: list[int] = []
    out = []
    for label, ranked, reason in rankings:
        k = int(next(k for k in ranked if k not in taken))
        taken.append(k)
        e, g = divmod(k, 4)
        out.append(PointOfInterest(label, e, g, np.asarray(run.gauss_points[e, g]), reason))
    return out
