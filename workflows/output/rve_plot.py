"""Draw a deformed periodic RVE with its contact force network (Fig. 7 panels).

Particles keep their radii and sit at ``x_i = F X_i`` (docs/theory.md (1)) inside
the deformed cell ``F H``; each contact is a segment from ``x_i`` to
``x_i + l_ij`` (docs/theory.md (3)) whose line width is proportional to the contact
force ``|f_ij| = kn eps_ij`` (docs/theory.md (7)).  Particles and segments are drawn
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


def _in_cell(FH: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """True where the box [lo, hi] in fractional coordinates of FH meets the unit cell."""
    return np.all((lo <= 1.0 + 1e-12) & (hi >= -1e-12), axis=-1)


def force_segments(rve, F: np.ndarray, contact_set) -> tuple[np.ndarray, np.ndarray]:
    """Contact segments in the deformed cell with the periodic images that reach into it.

    Each contact is the segment ``x_i -> x_i + l_ij``; of its nine copies
    shifted by ``F H n`` (n in {-1, 0, 1}^2) those that meet the cell are kept
    (an affine map keeps segments straight, so a copy whose fractional
    bounding box misses the unit square cannot touch the cell).

    Returns
    -------
    segments : ndarray (K, 2, 2)
        Start and end points [m].
    magnitude : ndarray (K,)
        Contact force ``|f|`` of each segment [N/m].
    """
    FH = F @ rve.cell
    x = np.asarray(rve.positions) @ F.T
    start = x[contact_set.i]
    end = start + contact_set.current_branch
    mag = np.linalg.norm(contact_set.force, axis=1)
    segs = np.concatenate([np.stack([start + s, end + s], axis=1) for s in _shifts(FH)])
    frac = segs @ np.linalg.inv(FH).T
    keep = _in_cell(FH, frac.min(axis=1), frac.max(axis=1))
    return segs[keep], np.tile(mag, 9)[keep]


def disc_copies(rve, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres [m] and radii [m] of the particle copies that overlap the deformed cell."""
    FH = F @ rve.cell
    inv = np.linalg.inv(FH)
    x = np.asarray(rve.positions) @ F.T
    centres = np.concatenate([x + s for s in _shifts(FH)])
    radii = np.tile(np.asarray(rve.radii), 9)
    frac = centres @ inv.T
    reach = radii[:, None] * np.linalg.norm(inv, axis=1)[None, :]  # ellipse half-extents
    keep = _in_cell(FH, frac - reach, frac + reach)
    return centres[keep], radii[keep]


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
    centres, radii = disc_copies(rve, F)
    d = 2.0 * radii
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
