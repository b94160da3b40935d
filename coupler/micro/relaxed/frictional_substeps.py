"""The exact tangent of a sub-stepped frictional increment (docs/theory.md (41)).

An increment from the committed F_n to F in S sub-steps solves, for k = 1..S, the
incremental problem at ``F_k = F_n + (k/S)(F - F_n)`` from the state of sub-step k - 1
(sub-step 0: the committed state).  The residual of sub-step k depends on its unknowns
q_k, on F_k, and on the state it starts from: q_{k-1}, F_{k-1} (through l_n (30)) and the
history xi_{k-1} (35).  With ``s_k = (q_k, xi_k)`` and the weights ``dF_k/dF = (k/S) I``:

    K_k dq_k/dF = -(dg/dF_k (k/S) + dg/ds_{k-1} ds_{k-1}/dF)
    dxi_k/dF = d xi/d(l, theta) d(l, theta)/dF + d xi/ds_{k-1} ds_{k-1}/dF
    A = dP/dq dq_S/dF + dP/dF_S + dP/ds_{S-1} ds_{S-1}/dF

One LU factorisation per sub-step (the one of (40)); the derivatives in the previous state
are rank one per contact (``frictional_model.history_derivatives``).  At S = 1 this is
(40).  Unknowns outside a sub-step's condensation (the pinned translation, particles off
the network, the rotations of rattlers and of discs whose contacts all slide) get the rate
of the predictor that they start from (the state before, turned with the increment); the
network's translations are solved relative to the pinned particle, and the trial's mean
translation is removed as in the trial.  A rotation held out enters the next sub-step only
through Delta theta, so its rate is a gauge that the next free rotation takes up.  Not
followed: where a particle off the network sits (a rattler pushed out of its contacts, a
disc that lost them) depends on the relaxation's path, not on an equilibrium; where such a
particle joins the network in a later sub-step, A is not the exact derivative (measured:
1.4e-4 of |A| on the 700-disc RVE at shear 1e-3 in 4 sub-steps, one such particle;
docs/friction.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coupler.micro.contact import keys
from coupler.micro.relaxed.frictional import FrictionalRelaxation, Problem, network_condensation
from coupler.micro.relaxed.frictional_model import history_derivatives


@dataclass(frozen=True)
class Rate:
    """The derivative in the macro F (flat, ``2 k + L``) of one sub-step's state.

    ``q`` (3N, 4): of the unknowns (w_p0, w_p1, r_ref theta_p) at ``3 p + k``; ``xi``
    (C, 4): of the history of the sub-step's contacts ``key`` (C, 4); ``weight``:
    dF_k/dF = ``weight`` I.
    """

    q: np.ndarray
    xi: np.ndarray
    key: np.ndarray
    weight: float


def _branch_rate(Q, weight, a, b, L, rref):
    """d(l0, l1)/dF (C, 2, 4) and d(theta_i, theta_j)/dF (C, 2, 4) of the contacts (a, b)
    with reference branches L (C, 2), from the unknowns' rate Q (3N, 4): l = F_k L +
    w_b - w_a (30), dF_k/dF = weight I."""
    Qp = Q.reshape(-1, 3, 4)
    dl = Qp[b, :2] - Qp[a, :2]
    dl[:, 0, 0:2] += weight * L
    dl[:, 1, 2:4] += weight * L
    dth = np.stack([Qp[a, 2], Qp[b, 2]], axis=1) / rref
    return dl, dth


def substep_rate(problem: Problem, rel: FrictionalRelaxation, before: Rate | None,
                 weight: float, *, last: bool = False):  # fmt: skip
    """The rate of sub-step k (:class:`Rate`) from that of sub-step k - 1 (``before``;
    None: the committed state, which does not depend on F), ``weight`` = k/S; ``last``:
    also A (2, 2, 2, 2).  Returns ``(rate, A or None, P)``."""
    it, law, c = rel.iterate, problem.law, problem.c
    nb, sel = it.nb, it.sel
    a, b = nb.i[sel], nb.j[sel]
    L = nb.branch[sel]
    X, Y, h = history_derivatives(
        nb.branch, nb.i, nb.j, nb.radius_sum, problem.radii, problem.F,
        np.ascontiguousarray(it.w), np.ascontiguousarray(it.theta), c.F, c.w, c.theta,
        problem._history(nb), sel, it.rattler, law.kn, law.kt, law.mu,
    )  # fmt: skip
    key = keys.rows(a, b, nb.image[sel])
    rref = problem.rref
    Z = np.zeros((len(sel), 4))  # d xi / d(the state before) d(that state)/dF
    if before is not None:
        dm, dthn = _branch_rate(before.q, before.weight, a, b, L, rref)
        Z = np.einsum("cm,cmk->ck", Y[:, :2], dm) + np.einsum("cm,cmk->ck", Y[:, 2:4], dthn)
        Z += Y[:, 4:5] * keys.carry(before.key, before.xi, key)
    net = network_condensation(problem, rel)
    Q = _predictor_rate(problem, before, weight).reshape(-1, 3, 4)
    if len(net.free):
        rhs = weight * net.dgdF + _residual_rate(h, Z, a, b, problem.N, rref)
        solved = np.zeros_like(Q)
        solved.reshape(-1, 4)[net.free] = -net.lu.solve(rhs[net.free])
        solved[:, :2] += Q[net.pinned, :2]  # relative to the pinned particle's predictor
        Q.reshape(-1, 4)[net.free] = solved.reshape(-1, 4)[net.free]
    Q[:, :2] -= Q[:, :2].mean(axis=0)  # the trial's w has zero mean
    Q = Q.reshape(-1, 4)
    dl, dth = _branch_rate(Q, weight, a, b, L, rref)
    Xi = np.einsum("cm,cmk->ck", X[:, :2], dl) + np.einsum("cm,cmk->ck", X[:, 2:], dth) + Z
    A = None
    if last:
        p = (h[:, :2, None] * L[:, None, :]).reshape(-1, 4) / problem.rve.volume
        A = (weight * net.dPdF + net.dPdq @ Q + p.T @ Z).reshape(2, 2, 2, 2)
    return Rate(Q, Xi, key, weight), A, net.P


def _predictor_rate(problem: Problem, before: Rate | None, weight: float) -> np.ndarray:
    """The rate (3N, 4) of the predictor (``frictional.predictor``): the state before (w,
    theta) turned by the rotation alpha of M = F_k F_{k-1}^-1, alpha = atan2(M_10 - M_01,
    M_00 + M_11); dM = (dF_k - M dF_{k-1}) F_{k-1}^-1.  It is the rate of the unknowns held
    at the predictor (the pinned translation, particles without contacts)."""
    c = problem.c
    N = problem.N
    inv = np.linalg.inv(c.F)
    M = problem.F @ inv
    before_weight = 0.0 if before is None else before.weight
    E = np.eye(4).reshape(4, 2, 2)  # dF/dF_kL, flat kL
    dM = np.einsum("xab,bc->xac", weight * E - before_weight * np.einsum("ab,xbc->xac", M, E), inv)
    cs, sn = M[0, 0] + M[1, 1], M[1, 0] - M[0, 1]
    alpha = np.arctan2(sn, cs)
    dalpha = (cs * (dM[:, 1, 0] - dM[:, 0, 1]) - sn * (dM[:, 0, 0] + dM[:, 1, 1])) / (cs**2 + sn**2)
    co, si = np.cos(alpha), np.sin(alpha)
    R = np.array([[co, -si], [si, co]])
    dR = dalpha[:, None, None] * np.array([[-si, -co], [co, -si]])
    out = np.zeros((N, 3, 4))
    if before is not None:
        Qb = before.q.reshape(N, 3, 4)
        out[:, :2] = np.einsum("pbx,ab->pax", Qb[:, :2], R)
        out[:, 2] = Qb[:, 2]
    out[:, :2] += np.einsum("pb,xab->pax", c.w, dR)
    out[:, 2] += problem.rref * dalpha
    return out.reshape(3 * N, 4)


def _residual_rate(h, Z, a, b, N, rref):
    """dg/d(the state before) d(that state)/dF (3N, 4): each contact's force and torques
    change by ``h`` (C, 4) times its history's rate ``Z`` (C, 4), into g as in (37)."""
    out = np.zeros((N, 3, 4))
    pair = (a != b)[:, None]
    for k, sign, who in ((0, 1.0, b), (1, 1.0, b), (0, -1.0, a), (1, -1.0, a)):
        np.add.at(out[:, k], who, sign * np.where(pair, h[:, k : k + 1] * Z, 0.0))
    np.add.at(out[:, 2], a, -h[:, 2:3] * Z / rref)
    np.add.at(out[:, 2], b, -h[:, 3:4] * Z / rref)
    return out.reshape(3 * N, 4)
