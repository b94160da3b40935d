"""Draw a deformed periodic RVE with its contact force network (Fig. 7 panels).

Particles keep their radii and sit at ``x_i = F X_i`` (THEORY (1)) inside
the deformed cell ``F H``; each contact is a segment from ``x_i`` to
``x_i + l_ij`` (THEORY (3)) whose line width is proportional to the contact
force ``|f_ij| = kn eps_ij`` (THEORY (7)).  Particles and segments are drawn
with their periodic images and clipped to the cell, so the picture is the
periodic system seen through one cell.
"""

from __future__ import annotations

import itertools

import numpy as np
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.patches import Polygon

FORCE_COLOUR = "#8b0000"
PARTICLE_FACE = "#d9d9d9"
PARTICLE_EDGE = "#7f7f7f"


def cell_polygon(cell: np.ndarray) -> np.ndarray:
    """Corners (4, 2) of the parallelogram spanned by the columns of ``cell`` [m]."""
    a, b = cell[:, 0], cell[:, 1]
    return np.array([[0.0, 0.0], a, a + b, b])


def _shifts(cell: np.ndarray) -> np.ndarray:
    """Cell translations ``cell @ n`` for n in {-1, 0, 1}^2, shape (9, 2) [m]."""
    n = np.array(list(itertools.product((-1, 0, 1), repeat=2)), dtype=float)
    return n @ cell.T


def force_segments(rve, F: np.ndarray, contact_set) -> tuple[np.ndarray, np.ndarray]:
    """Contact segments in the deformed cell with their periodic images.

    Returns
    -------
    segments : ndarray (9 C, 2, 2)
        Start and end points [m], one copy per cell translation.
    magnitude : ndarray (9 C,)
        Contact force ``|f|`` of each segment [N/m].
    """
    x = np.asarray(rve.positions) @ F.T
    start = x[contact_set.i]
    end = start + contact_set.current_branch
    mag = np.linalg.norm(contact_set.force, axis=1)
    shifts = _shifts(F @ rve.cell)
    segs = np.concatenate([np.stack([start + s, end + s], axis=1) for s in shifts])
    return segs, np.tile(mag, len(shifts))


def draw_rve(ax, rve, F, contact_set, *, force_ref: float, max_width: float = 3.0) -> None:
    """Draw one deformed RVE and its force network into ``ax``.

    Parameters
    ----------
    rve : coupler.rve.RVE
        The RVE in its reference configuration.
    F : ndarray (2, 2)
        Deformation gradient of the Gauss point (dimensionless).
    contact_set : coupler.micro.engine.ContactSet
        Contacts of ``rve`` under ``F`` (``engine.contacts(F)``).
    force_ref : float
        Force [N/m] drawn with ``max_width`` points; the SAME value for every
        panel of a figure, so line widths compare across panels.
    """
    F = np.asarray(F, dtype=float)
    FH = F @ rve.cell
    clip = Polygon(cell_polygon(FH), closed=True, transform=ax.transData)
    x = np.asarray(rve.positions) @ F.T
    centres = np.concatenate([x + s for s in _shifts(FH)])
    d = np.tile(2.0 * rve.radii, 9)
    discs = EllipseCollection(
        d,
        d,
        np.zeros_like(d),
        units="xy",
        offsets=centres,
        offset_transform=ax.transData,
        facecolors=PARTICLE_FACE,
        edgecolors=PARTICLE_EDGE,
        linewidths=min(0.3, 0.1 * max_width),
    )
    discs.set_clip_path(clip)
    ax.add_collection(discs)
    segs, mag = force_segments(rve, F, contact_set)
    if len(segs):
        lines = LineCollection(
            segs, linewidths=max_width * mag / force_ref, colors=FORCE_COLOUR, capstyle="round"
        )
        lines.set_clip_path(clip)
        ax.add_collection(lines)
    ax.add_patch(Polygon(cell_polygon(FH), closed=True, fill=False, lw=0.8, ec="black"))
    ax.set_aspect("equal")
