"""Derived fields of a run (any scene): Cauchy and von Mises stress, Gauss-point
displacements, the L2 projection of Gauss-point values onto the nodes.

Pure numpy on the :mod:`workflows.run.data` contract; no plotting, no I/O.
"""

from __future__ import annotations

import numpy as np

from coupler.tensors import cauchy_from_first_piola, von_mises

# Q1 corners in the reference square, counter-clockwise (matches Run.cells).
_CORNERS = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])


def cauchy(step) -> np.ndarray:
    """Cauchy stress ``sigma = P F^T / det F`` (docs/theory.md (11)), (ne, 4, 2, 2) [Pa]."""
    return cauchy_from_first_piola(np.asarray(step.F), np.asarray(step.P))


def von_mises_gauss(step) -> np.ndarray:
    """von Mises Cauchy stress per Gauss point, (ne, 4) [Pa] (plane, sigma_33 = 0)."""
    return von_mises(cauchy(step))


def min_principal(sigma: np.ndarray) -> np.ndarray:
    """Smallest (most compressive) principal value of symmetric 2x2 stresses [Pa]."""
    sym = 0.5 * (sigma + np.swapaxes(sigma, -1, -2))
    return np.linalg.eigvalsh(sym)[..., 0]


def shape_functions(xi: np.ndarray) -> np.ndarray:
    """Bilinear Q1 shape functions N_a(xi), (..., 4), corners counter-clockwise."""
    xi = np.asarray(xi, dtype=float)
    return 0.25 * (1 + xi[..., None, 0] * _CORNERS[:, 0]) * (1 + xi[..., None, 1] * _CORNERS[:, 1])


def _shape_gradients(xi: np.ndarray) -> np.ndarray:
    """dN_a/dxi_k, shape (..., 4, 2)."""
    a, b = xi[..., None, 0], xi[..., None, 1]
    dxi = 0.25 * _CORNERS[:, 0] * (1 + b * _CORNERS[:, 1])
    deta = 0.25 * _CORNERS[:, 1] * (1 + a * _CORNERS[:, 0])
    return np.stack([dxi, deta], axis=-1)


def local_coordinates(corners: np.ndarray, points: np.ndarray, *, iterations: int = 30):
    """Invert the bilinear map of each element: xi with X(xi) = point.

    Parameters
    ----------
    corners : ndarray (m, 4, 2)
        Element corner coordinates [m], counter-clockwise.
    points : ndarray (m, k, 2)
        Points inside each element [m].

    Returns
    -------
    ndarray (m, k, 2)
        Local coordinates in [-1, 1]^2 (Newton iteration, converged to round-off).
    """
    xi = np.zeros(points.shape)
    for _ in range(iterations):
        N = shape_functions(xi)
        X = np.einsum("mka,mai->mki", N, corners)
        J = np.einsum("mkaj,mai->mkij", _shape_gradients(xi), corners)
        step = np.linalg.solve(J, (points - X)[..., None])[..., 0]
        xi = xi + step
        if np.max(np.abs(step)) < 1e-14:
            break
    return xi


def gauss_displacement(run, displacement: np.ndarray) -> np.ndarray:
    """Displacement interpolated (Q1) to the Gauss points, (ne, 4, 2) [m]."""
    corners = run.nodes[run.cells]
    xi = local_coordinates(corners, np.asarray(run.gauss_points, dtype=float))
    N = shape_functions(xi)
    return np.einsum("mka,mai->mki", N, np.asarray(displacement)[run.cells])


def nodal_projection(run, values: np.ndarray) -> np.ndarray:
    """L2 projection of Gauss-point values onto the Q1 nodal space (docs/theory.md (29)).

    Solves ``M v = b`` with the consistent mass matrix ``M_ab = int N_a N_b dV``
    and ``b_a = int N_a values dV``, both integrated over the reference mesh with
    the run's 2x2 Gauss points (weight 1 each, times det J).

    Parameters
    ----------
    values : ndarray (ne, 4)
        A scalar per Gauss point (e.g. von Mises stress [Pa]).

    Returns
    -------
    ndarray (n,)
        Nodal values, in the unit of ``values``.
    """
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    corners = run.nodes[run.cells]
    xi = local_coordinates(corners, np.asarray(run.gauss_points, dtype=float))
    N = shape_functions(xi)  # (ne, 4 gauss, 4 nodes)
    J = np.einsum("mkaj,mai->mkij", _shape_gradients(xi), corners)
    w = np.abs(np.linalg.det(J))  # Gauss weights are 1 for the 2x2 rule
    Me = np.einsum("mk,mka,mkb->mab", w, N, N)
    be = np.einsum("mk,mka,mk->ma", w, N, np.asarray(values, dtype=float))
    cells = np.asarray(run.cells)
    n = len(run.nodes)
    rows = np.repeat(cells, 4, axis=1).ravel()
    cols = np.tile(cells, (1, 4)).ravel()
    M = sp.csr_matrix((Me.ravel(), (rows, cols)), shape=(n, n))
    b = np.zeros(n)
    np.add.at(b, cells, be)
    return spla.spsolve(M.tocsc(), b)
