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
(40).  Unknowns held out of a sub-step's condensation (the pinned translation, rattlers,
rotations whose contacts all slide) get a zero rate: a translation of all particles
changes no branch, and a rotation enters only through Delta theta, so its rate is a gauge
that the next sub-step's free rotation takes up.  Not followed: a particle without a
network contact in one sub-step (its predictor position, turned with the increment) that
touches in the next.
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
    Q = np.zeros((3 * problem.N, 4))
    if len(net.free):
        rhs = weight * net.dgdF + _residual_rate(h, Z, a, b, problem.N, rref)
        Q[net.free] = -net.lu.solve(rhs[net.free])
    dl, dth = _branch_rate(Q, weight, a, b, L, rref)
    Xi = np.einsum("cm,cmk->ck", X[:, :2], dl) + np.einsum("cm,cmk->ck", X[:, 2:], dth) + Z
    A = None
    if last:
        p = (h[:, :2, None] * L[:, None, :]).reshape(-1, 4) / problem.rve.volume
        A = (weight * net.dPdF + net.dPdq @ Q + p.T @ Z).reshape(2, 2, 2, 2)
    return Rate(Q, Xi, key, weight), A, net.P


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
