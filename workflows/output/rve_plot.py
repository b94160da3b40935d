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
#: frictional contacts that slide (on the Coulomb cone, docs/theory.md (35))
SLIDING_COLOUR = "#e08a00"
#: the discs' shade by rotation (frictional RVEs): a diverging map, grey at zero
ROTATION_MAP = "coolwarm"


def rotation_colours(theta: np.ndarray, reference: float) -> np.ndarray:
    """RGBA (n, 4) of discs rotated by ``theta`` [rad]: ``ROTATION_MAP`` from -reference
    (blue, clockwise) to +reference (red, counter-clockwise), paled towards white so that
    the force network stays legible."""
    from matplotlib import colormaps

    x = 0.5 + 0.5 * np.clip(np.asarray(theta, dtype=float) / reference, -1.0, 1.0)
    rgba = colormaps[ROTATION_MAP](x)
    rgba[:, :3] = 0.45 * rgba[:, :3] + 0.55  # pale: the chains are drawn on top
    return rgba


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


def force_segments(rve, F: np.ndarray, contact_set, *, sliding: bool = False):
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
    sliding : ndarray (K,) bool
        Only with ``sliding=True``: whether each segment's contact slides (all False
        where the record has no sliding flags).
    """
    FH = F @ rve.cell
    x = np.asarray(rve.positions) @ F.T
    start = x[contact_set.i]
    end = start + contact_set.current_branch
    mag = np.linalg.norm(contact_set.force, axis=1)
    segs = np.concatenate([np.stack([start + s, end + s], axis=1) for s in _shifts(FH)])
    frac = segs @ np.linalg.inv(FH).T
    keep = _in_cell(FH, frac.min(axis=1), frac.max(axis=1))
    if not sliding:
        return segs[keep], np.tile(mag, 9)[keep]
    flags = contact_set.sliding
    flags = np.zeros(len(mag), dtype=bool) if flags is None else np.asarray(flags, dtype=bool)
    return segs[keep], np.tile(mag, 9)[keep], np.tile(flags, 9)[keep]


def disc_copies(rve, F: np.ndarray, owners: bool = False):
    """Centres [m] and radii [m] of the particle copies that overlap the deformed cell
    (and, with ``owners``, the particle each copy is of)."""
    FH = F @ rve.cell
    inv = np.linalg.inv(FH)
    x = np.asarray(rve.positions) @ F.T
    centres = np.concatenate([x + s for s in _shifts(FH)])
    radii = np.tile(np.asarray(rve.radii), 9)
    frac = centres @ inv.T
    reach = radii[:, None] * np.linalg.norm(inv, axis=1)[None, :]  # ellipse half-extents
    keep = _in_cell(FH, frac - reach, frac + reach)
    if owners:
        return centres[keep], radii[keep], np.tile(np.arange(len(x)), 9)[keep]
    return centres[keep], radii[keep]


def draw_rve(ax, rve, F, contact_set, *, force_ref: float, max_width: float = 3.0,
             rotation=None, rotation_ref: float | None = None) -> None:  # fmt: skip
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
    rotation : ndarray (N,), optional
        Frictional RVEs: the discs' rotations theta [rad] since the start, drawn as the
        discs' shade (``ROTATION_MAP``: blue clockwise, red counter-clockwise, full shade
        at ``rotation_ref``, the same value for every panel; default: the largest |theta|
        of this RVE).  Sliding contacts (``contact_set.sliding``) are drawn in
        ``SLIDING_COLOUR``, sticking ones in ``FORCE_COLOUR``.
    """
    F = np.asarray(F, dtype=float)
    FH = F @ rve.cell
    clip = Polygon(cell_polygon(FH), closed=True, transform=ax.transData)
    centres, radii, owner = disc_copies(rve, F, owners=True)
    d = 2.0 * radii
    face = PARTICLE_FACE
    if rotation is not None:
        theta = np.asarray(rotation, dtype=float)[owner]
        ref = rotation_ref or float(np.max(np.abs(rotation), initial=0.0)) or 1.0
        face = rotation_colours(theta, ref)
    discs = EllipseCollection(
        d,
        d,
        np.zeros_like(d),
        units="xy",
        offsets=centres,
        offset_transform=ax.transData,
        facecolors=face,
        edgecolors=PARTICLE_EDGE,
        linewidths=min(0.3, 0.1 * max_width),
    )
    discs.set_clip_path(clip)
    ax.add_collection(discs)
    segs, mag, slides = force_segments(rve, F, contact_set, sliding=True)
    if len(segs):
        colours = np.where(slides, SLIDING_COLOUR, FORCE_COLOUR)
        lines = LineCollection(
            segs, linewidths=max_width * mag / force_ref, colors=colours, capstyle="round"
        )
        lines.set_clip_path(clip)
        ax.add_collection(lines)
    ax.add_patch(Polygon(cell_polygon(FH), closed=True, fill=False, lw=0.8, ec="black"))
    ax.set_aspect("equal")
