"""The footing scene's ground: a rectangle of Q1 elements, finer under the footing.

Level ground ``0 <= x <= width``, ``-depth <= y <= 0`` with the footing centred
on the surface, ``|x - width/2| <= footing_width/2``.  Columns are uniform
under the footing and grow geometrically towards the sides (the outermost
element ``grading`` times the size of the one beside the footing); rows grow
the same way downwards.  The footing edges are mesh nodes.

Node sets: "bottom", "left", "right", "surface" (the whole top edge) and
"footing" (the surface nodes under the footing, its edges included).
"""

from __future__ import annotations

import numpy as np

from coupler.errors import InputError
from coupler.macro.mesh import MacroMesh, grid_quads, quad_mesh


def graded(length: float, n: int, ratio: float) -> np.ndarray:
    """n + 1 points on [0, length], sizes growing geometrically from the first
    to the last element by ``ratio`` in all (1: uniform)."""
    if n == 1:
        return np.array([0.0, length])
    r = ratio ** (1.0 / (n - 1))
    sizes = r ** np.arange(n)
    x = np.concatenate([[0.0], np.cumsum(sizes)])
    return length * x / x[-1]


def ground_mesh(
    width: float,
    depth: float,
    footing_width: float,
    *,
    footing_columns: int,
    side_columns: int,
    rows: int,
    grading: float = 1.0,
) -> MacroMesh:
    """The ground of the module docstring as a :class:`MacroMesh` [m]."""
    if not (0.0 < footing_width < width and depth > 0.0):
        raise InputError(
            f"footing mesh: need 0 < footing width < width and depth > 0, got "
            f"{footing_width}, {width}, {depth}"
        )
    if min(footing_columns, side_columns, rows) < 1 or not grading >= 1.0:
        raise InputError("footing mesh: every division count must be >= 1 and grading >= 1")
    side = 0.5 * (width - footing_width)
    right = graded(side, side_columns, grading)
    x0 = side
    x = np.concatenate(
        [
            x0 - right[::-1],
            x0 + np.linspace(0.0, footing_width, footing_columns + 1)[1:],
            x0 + footing_width + right[1:],
        ]
    )
    x[0], x[-1] = 0.0, width
    y = -graded(depth, rows, grading)[::-1]
    y[-1] = 0.0
    p = np.stack(np.broadcast_arrays(x[None, :], y[:, None]), axis=-1).reshape(-1, 2)
    ids = np.arange(len(p)).reshape(len(y), len(x))
    top = ids[-1]
    first = side_columns
    sets = {
        "bottom": ids[0].copy(),
        "left": ids[:, 0].copy(),
        "right": ids[:, -1].copy(),
        "surface": top.copy(),
        "footing": top[first : first + footing_columns + 1].copy(),
    }
    return MacroMesh(quad_mesh(p, grid_quads(ids)), sets)
