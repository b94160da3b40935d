"""Internal forces and the consistent tangent from Gauss-point P and A (docs/theory.md §5).

    f_int[a, i] = sum_gp P_iJ dN_a/dX_J w                    (residual, docs/theory.md (20))
    K[(a,i), (b,k)] = sum_gp dN_a/dX_J A_iJkL dN_b/dX_L w    (tangent, docs/theory.md (21))

Degrees of freedom are interleaved: dof ``d a + i`` is component i of node a (d = 2, or
3 on a hexahedral mesh).

With B-bar (:attr:`~coupler.macro.kinematics.GaussGradients.mean_grad`) dN_a/dX_J
delta_ik is replaced by ``B[m, J, a, k] = delta_mk dN_a/dX_J + delta_mJ c_ak``, c the
dilatation correction, in both sums (2D only).

In 3D (hexahedra, no B-bar) the element tangent (21) is contracted in two steps
(:func:`hexahedral_element_stiffness`: first ``dN_a/dX_J A_iJkL w`` per Gauss point, then
the sum over Gauss points and L with ``dN_b/dX_L``, both as batched matrix products), about
10x faster than the one ``np.einsum`` of the 2D path on 64-512 hexahedra and equal to it to
round-off (docs/3d.md, "What it costs"); the 2D path keeps its ``np.einsum`` (bitwise).  With F-bar
(:attr:`~coupler.macro.kinematics.GaussGradients.fbar_grad`, 2D only) B depends on u and the
tangent has a geometric part (coupler/macro/fbar.py): both take the nodal displacements.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from coupler.macro.fbar import fbar_element_stiffness, fbar_internal_force
from coupler.macro.kinematics import GaussGradients


def internal_force(gg: GaussGradients, P: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
    """Nodal internal forces (n, d) [N/m; 3D: N] from P (ne, nq, d, d) [Pa] (F-bar: at the
    nodal displacements ``u`` (n, 2) [m])."""
    if gg.fbar_grad is not None:
        fe = fbar_internal_force(gg, P, u)
    else:
        fe = np.einsum("eqiJ,eqaJ,eq->eai", P, gg.grad, gg.weight)
    if gg.mean_grad is not None:  # B-bar: + tr(P) c_ak
        trace = P[..., 0, 0] + P[..., 1, 1]
        fe += np.einsum("eq,eqak,eq->eak", trace, gg.dilatation_correction(), gg.weight)
    f = np.zeros((gg.n_nodes, gg.dimension))
    np.add.at(f, gg.cells, fe)
    return f


def element_dofs(gg: GaussGradients) -> np.ndarray:
    """(ne, nb d) interleaved dof indices of each element."""
    d = gg.dimension
    return (d * gg.cells[:, :, None] + np.arange(d)).reshape(len(gg.cells), -1)


def stiffness(
    gg: GaussGradients, A: np.ndarray, u: np.ndarray | None = None, P: np.ndarray | None = None
) -> sp.csr_matrix:
    """Global tangent (d n, d n) [N/m (3D: N) per m of displacement] from A
    (ne, nq, d, d, d, d) [Pa] (F-bar: at the nodal displacements ``u`` (n, 2) [m] and with
    P (ne, nq, 2, 2) [Pa])."""
    if gg.fbar_grad is not None:
        Ke = fbar_element_stiffness(gg, A, P, u)
    elif gg.mean_grad is None and gg.dimension == 3:
        Ke = hexahedral_element_stiffness(gg.grad, A, gg.weight)
    elif gg.mean_grad is None:
        Ke = np.einsum("eqaJ,eqiJkL,eqbL,eq->eaibk", gg.grad, A, gg.grad, gg.weight)
    else:
        B = bbar_operator(gg)
        Ke = np.einsum("eqiJam,eqiJkL,eqkLbn,eq->eambn", B, A, B, gg.weight)
    ne, nd = len(gg.cells), gg.cells.shape[1] * gg.dimension
    Ke = Ke.reshape(ne, nd, nd)
    dofs = element_dofs(gg)
    rows = np.broadcast_to(dofs[:, :, None], Ke.shape).ravel()
    cols = np.broadcast_to(dofs[:, None, :], Ke.shape).ravel()
    n = gg.dimension * gg.n_nodes
    return sp.csr_matrix((Ke.ravel(), (rows, cols)), shape=(n, n))


def hexahedral_element_stiffness(grad: np.ndarray, A: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Element tangents (21) ``Ke[e, a, i, b, k] = sum_q dN_a/dX_J A_iJkL dN_b/dX_L w``
    (ne, nb, d, nb, d) [N/m] in two batched matrix products.

    Parameters
    ----------
    grad : (ne, nq, nb, d) shape-function gradients dN_a/dX_J [1/m]
    A : (ne, nq, d, d, d, d) first elasticity tensor A_iJkL [Pa]
    weight : (ne, nq) Gauss weights times det J [m^3]

    Step one, per Gauss point, ``GA[a, (i, k, L)] = sum_J dN_a/dX_J (w A)_iJkL``; step two,
    per element, ``Ke[(a, i, k), b] = sum_(q, L) GA[q, a, (i, k), L] dN_b/dX_L``.  The sums
    are those of the one ``np.einsum`` in another order: equal to it to round-off
    (tests/test_macro_3d.py states the bound).
    """
    ne, nq, nb, d = grad.shape
    Aw = (A * weight[:, :, None, None, None, None]).transpose(0, 1, 3, 2, 4, 5)  # e q J i k L
    GA = np.matmul(grad, Aw.reshape(ne, nq, d, d**3)).reshape(ne, nq, nb, d, d, d)
    GA = GA.transpose(0, 2, 3, 4, 1, 5).reshape(ne, nb * d * d, nq * d)  # e (a i k) (q L)
    Gt = grad.transpose(0, 1, 3, 2).reshape(ne, nq * d, nb)  # e (q L) b
    Ke = np.matmul(GA, Gt).reshape(ne, nb, d, d, nb)  # e a i k b
    return Ke.transpose(0, 1, 2, 4, 3)


def bbar_operator(gg: GaussGradients) -> np.ndarray:
    """``B[e, q, i, J, a, k] = dF_bar_iJ / du_ak`` (ne, nq, 2, 2, 4, 2) [1/m] (module
    docstring)."""
    I2 = np.eye(2)
    B = np.einsum("ik,eqaJ->eqiJak", I2, gg.grad)
    B += np.einsum("iJ,eqak->eqiJak", I2, gg.dilatation_correction())
    return B
