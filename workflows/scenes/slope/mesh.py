"""The slope of docs/theory.md §6 as structured blocks of Q1 quadrilaterals.

Two blocks share the line y = ``foundation_depth``:

* the **foundation**, a rectangle ``0 <= x <= width``, ``0 <= y <= foundation_depth``;
* the **embankment**, the trapezoid (0, d), (toe_x, d), (crest_x, H), (0, H)
  (d = foundation depth, H = crest height) whose right edge is the slope face.

The crest (top edge of the embankment) is divided in four segments with the
break points 0, footing x0, load point, footing x1, crest_x, so the footing
edges and the load point are mesh nodes.  Embankment node columns run
straight from a crest node at x_t down to x_t * toe_x / crest_x on the
foundation top; the foundation continues with ``toe_nx`` uniform columns
under the toe.  Default divisions (3, 10, 5, 4) on the crest, 10 rows in the
embankment, 5 rows in the foundation and 10 toe columns give
22 * 10 + 32 * 5 = 380 elements.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from skfem import MeshQuad

from coupler.errors import InputError
from coupler.macro.mesh import quad_mesh


@dataclass(frozen=True)
class SlopeGeometry:
    """Slope dimensions [m] (docs/theory.md §6 defaults) and the footing position [m]."""

    width: float = 75.0
    foundation_depth: float = 10.0
    crest_height: float = 30.0
    crest_x: float = 35.0
    toe_x: float = 55.0
    footing_x0: float = 5.0
    footing_x1: float = 28.25
    load_x: float = 20.5


@dataclass(frozen=True)
class SlopeDivisions:
    """Element counts: crest segments (x0, load, x1, crest edge), rows and toe columns."""

    crest: tuple = (3, 10, 5, 4)
    embankment_rows: int = 10
    foundation_rows: int = 5
    toe_columns: int = 10

    @property
    def n_elements(self) -> int:
        nxu = sum(self.crest)
        return nxu * self.embankment_rows + (nxu + self.toe_columns) * self.foundation_rows


@dataclass(frozen=True)
class SlopeMesh:
    """A meshed slope: the skfem mesh and named node sets.

    ``boundary`` maps "bottom", "left", "right", "footing", "surface" to node
    indices; "surface" runs along the free top surface from (0, H) to (width, d).
    """

    mesh: MeshQuad
    boundary: dict
    geometry: SlopeGeometry

    @property
    def nodes(self) -> np.ndarray:
        """Reference coordinates (n, 2) [m]."""
        return self.mesh.p.T.copy()

    @property
    def cells(self) -> np.ndarray:
        """Connectivity (ne, 4), counter-clockwise."""
        return self.mesh.t.T.copy()


def check_geometry(g: SlopeGeometry) -> None:
    """One-line InputError unless the slope and footing positions are consistent."""
    chain = [0.0, g.footing_x0, g.load_x, g.footing_x1, g.crest_x]
    if not all(a < b for a, b in zip(chain, chain[1:], strict=False)):
        raise InputError(
            "geometry: need 0 < footing x0 < load_x < footing x1 < crest_x, got "
            f"{g.footing_x0}, {g.load_x}, {g.footing_x1}, {g.crest_x}"
        )
    if not g.crest_x < g.toe_x < g.width:
        raise InputError(
            f"geometry: need crest_x < toe_x < width, got {g.crest_x}, {g.toe_x}, {g.width}"
        )
    if not 0.0 < g.foundation_depth < g.crest_height:
        raise InputError(
            "geometry: need 0 < foundation_depth < crest_height, got "
            f"{g.foundation_depth}, {g.crest_height}"
        )


def _crest_nodes(g: SlopeGeometry, crest: tuple) -> np.ndarray:
    breaks = [0.0, g.footing_x0, g.load_x, g.footing_x1, g.crest_x]
    segments = zip(breaks[:-1], breaks[1:], crest, strict=True)
    parts = [np.linspace(a, b, n + 1)[:-1] for a, b, n in segments]
    return np.concatenate(parts + [np.array([g.crest_x])])


def slope_mesh(g: SlopeGeometry | None = None, div: SlopeDivisions | None = None) -> SlopeMesh:
    """Mesh the slope with structured Q1 blocks (see the module docstring)."""
    g = g or SlopeGeometry()
    div = div or SlopeDivisions()
    check_geometry(g)
    if (
        len(div.crest) != 4
        or min(div.crest) < 1
        or min(div.embankment_rows, div.foundation_rows, div.toe_columns) < 1
    ):
        raise InputError("mesh: every division count must be an integer >= 1 (crest: four)")
    d, H = g.foundation_depth, g.crest_height
    xt = _crest_nodes(g, div.crest)
    xb = xt * (g.toe_x / g.crest_x)
    xf = np.concatenate([xb, np.linspace(g.toe_x, g.width, div.toe_columns + 1)[1:]])
    nxu, nxf = len(xt) - 1, len(xf) - 1
    nyf, nyu = div.foundation_rows, div.embankment_rows
    # foundation nodes, row-major (j, i)
    yf = np.linspace(0.0, d, nyf + 1)
    pf = np.stack(np.broadcast_arrays(xf[None, :], yf[:, None]), axis=-1).reshape(-1, 2)
    fid = np.arange(pf.shape[0]).reshape(nyf + 1, nxf + 1)
    # embankment nodes above the foundation top row
    t = np.linspace(0.0, 1.0, nyu + 1)[1:, None]
    pu = np.stack(
        [(1 - t) * xb + t * xt, np.broadcast_to(d + t * (H - d), (nyu, nxu + 1))], axis=-1
    ).reshape(-1, 2)
    uid = np.vstack([fid[-1, : nxu + 1], pf.shape[0] + np.arange(pu.shape[0]).reshape(nyu, -1)])
    p = np.vstack([pf, pu])
    cells = np.vstack([_quads(fid), _quads(uid)])
    boundary = {
        "bottom": fid[0].copy(),
        "left": np.concatenate([fid[:, 0], uid[1:, 0]]),
        "right": fid[:, -1].copy(),
        "footing": uid[-1, div.crest[0] : div.crest[0] + div.crest[1] + div.crest[2] + 1].copy(),
        "surface": np.concatenate([uid[-1], uid[-2::-1, -1], fid[-1, nxu + 1 :]]),
    }
    return SlopeMesh(quad_mesh(p, cells), boundary, g)


def _quads(ids: np.ndarray) -> np.ndarray:
    """Counter-clockwise quads of a (rows, cols) grid of node ids."""
    a, b = ids[:-1, :-1], ids[:-1, 1:]
    c, e = ids[1:, 1:], ids[1:, :-1]
    return np.stack([a, b, c, e], axis=-1).reshape(-1, 4)
