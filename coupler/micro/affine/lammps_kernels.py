"""Compiled per-evaluation loops of the LAMMPS engine (numba, cached, no fast-math).

Both run once per deformation gradient on arrays that LAMMPS owns or fills,
so that no per-atom or per-contact work is left to Python:

* :func:`place_affine` writes the affine positions (docs/theory.md (1)) of the
  reference particles into the LAMMPS position array, by atom id;
* :func:`contact_sums` turns the neighbour list and ghost positions into the
  sums of docs/theory.md (8)-(10).

Every evaluation performs the same IEEE operations in the same order on the
same inputs, so results are a pure function of F, bitwise.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from coupler.lammps.neighbours import _read_list, ids_view, positions_view
from coupler.micro.contact import harmonic


@njit(cache=True)
def place_affine(fractional, cell_map_inverse, h, ids, x):
    """``x[k] = h wrap(M^-1 S[id_k])`` for the local atoms (docs/theory.md (1), §4).

    Parameters
    ----------
    fractional : ndarray (N, d)
        Reference fractional coordinates ``S = H^-1 X``.
    cell_map_inverse : ndarray (d, d)
        ``M^-1`` (integer values) of the box.
    h : ndarray (d, d)
        Upper-triangular LAMMPS box [m].
    ids : ndarray (n,) int
        LAMMPS atom ids (1-based) of the local atoms.
    x : ndarray (n, 3)
        LAMMPS positions, overwritten in their first d columns [m].
    """
    d = h.shape[0]
    s = np.empty(d)
    for k in range(len(ids)):
        row = fractional[ids[k] - 1]
        for a in range(d):
            v = 0.0
            for b in range(d):
                v += cell_map_inverse[a, b] * row[b]
            s[a] = v - np.floor(v)
        for a in range(d):
            v = 0.0
            for b in range(a, d):
                v += h[a, b] * s[b]
            x[k, a] = v


@njit(cache=True)
def touches(p, q, L, rule, rs):
    """The contact rule shared with the native engine: ``eps >= 0`` from ``F L_c`` (issue 9).

    ``L`` (d,) is the reference branch from particle p to q as LAMMPS's positions
    give it (``F'^-1 l``, round-off of absolute coordinates included).  The image
    ``n = rint(H^-1 L - (S_q - S_p))`` it implies gives the exact reference branch
    ``L_c = (X_q - X_p) + sum_c n_c H[:, c]``, and ``eps = rs - |F L_c|`` is
    computed with the IEEE operations, in the order, of the native engine
    (``geometry.candidates.branch_vectors``, ``native._contact_2d``), so both engines
    decide an exactly touching pair (eps = 0, docs/theory.md (4)) alike.

    ``rule`` is ``(F, H, H^-1, X, S)``: F in the frame of the RVE (not the
    LAMMPS frame), the RVE's cell, its inverse, reference positions and their
    fractional coordinates.

    Callers ask only inside the rule's band (``eps <= band``: beyond it both rules
    agree) and spell that test inline: a shared njit helper for it, even with
    ``inline="always"``, made the neighbour sums 2.2x slower (700 discs).
    """
    F, H, Hinv, X, S = rule
    d = H.shape[0]
    n = np.empty(d)
    for a in range(d):
        v = 0.0
        for b in range(d):
            v += Hinv[a, b] * L[b]
        n[a] = np.rint(v - (S[q, a] - S[p, a]))
    s = 0.0
    for a in range(d):
        la = 0.0
        for b in range(d):
            Lb = X[q, b] - X[p, b]
            for c in range(d):
                Lb = Lb + n[c] * H[b, c]
            la += F[a, b] * Lb
        s += la * la
    return harmonic.overlap(rs, np.sqrt(s)) >= 0.0


@njit(cache=True)
def contact_sums(ii, jj, ids, x, radii, Fp_inverse, tangent, P, A, rule, band):
    """Unscaled sums of docs/theory.md (8)-(10) over the touching entries of a neighbour list.

    For each entry (i, j) with ``l = x_j - x_i`` (LAMMPS frame, ghosts
    included), ``eps = r_i + r_j - |l|``.  Entries with ``eps >= -band`` are
    contacts if :func:`touches` says so (docs/theory.md (4), the rule shared
    with the native engine), with reference branch ``L = F'^-1 l`` and normal
    ``n = l / |l|``; the sums use these LAMMPS-frame quantities.  Accumulates
    into ``P`` (d, d) and, if ``tangent``, ``A`` (d, d, d, d) (both zeroed first)::

        P_iJ   += f_c n_i L_J,  f_c = -eps                      (9)
        A_iJkL += a l_i l_k L_J L_L - delta_ik b L_J L_L       (10)

    with the law's terms at ``kn = 1`` (:mod:`coupler.micro.contact.harmonic`).

    Returns ``(sum eps^2 / 2, number of contacts)``; multiply by kn/V.
    """
    d = P.shape[0]
    P[:] = 0.0
    if tangent:
        A[:] = 0.0
    l = np.empty(d)
    L = np.empty(d)
    n = np.empty(d)
    W = 0.0
    count = 0
    for k in range(len(ii)):
        a = ii[k]
        b = jj[k]
        s = 0.0
        for q in range(d):
            l[q] = x[b, q] - x[a, q]
            s += l[q] * l[q]
        dist = np.sqrt(s)
        rsum = radii[ids[a] - 1] + radii[ids[b] - 1]
        eps = harmonic.overlap(rsum, dist)
        if eps < -band:
            continue
        for q in range(d):
            v = 0.0
            for r in range(d):
                v += Fp_inverse[q, r] * l[r]
            L[q] = v
            n[q] = l[q] / dist
        # beyond the band both rules agree: the shared rule decides near eps = 0 only
        if eps <= band and not touches(ids[a] - 1, ids[b] - 1, L, rule, rsum):
            continue
        count += 1
        W += harmonic.energy(1.0, eps)
        fn = harmonic.force(1.0, eps)
        for i in range(d):
            for J in range(d):
                P[i, J] += fn * n[i] * L[J]
        if tangent:
            c, g = harmonic.stiffness(eps, dist)
            for i in range(d):
                for J in range(d):
                    for kk in range(d):
                        cn = c * l[i] * l[kk]
                        for Lc in range(d):
                            A[i, J, kk, Lc] += cn * L[J] * L[Lc]
                    for Lc in range(d):
                        A[i, J, i, Lc] -= g * L[J] * L[Lc]
    return W, count


@njit(cache=True)
def contact_sums_2d(ii, jj, ids, x, radii, Fp_inverse, tangent, P, A, rule, band):
    """:func:`contact_sums` for d = 2 with scalar accumulators (same sums, same results).

    Accumulates ``G_JL = -sum b L_J L_L`` and the ten distinct entries of
    ``sum a v v^T`` (``v = l (x) L`` flattened iJ; ``a, b`` of ``harmonic.stiffness``),
    then assembles A.
    """
    f00, f01 = Fp_inverse[0, 0], Fp_inverse[0, 1]
    f10, f11 = Fp_inverse[1, 0], Fp_inverse[1, 1]
    W = 0.0
    count = 0
    p = np.zeros(4)
    g = np.zeros(3)
    m = np.zeros((4, 4))
    Lr = np.empty(2)
    for k in range(len(ii)):
        a = ii[k]
        b = jj[k]
        lx = x[b, 0] - x[a, 0]
        ly = x[b, 1] - x[a, 1]
        dist = np.sqrt(lx * lx + ly * ly)
        rsum = radii[ids[a] - 1] + radii[ids[b] - 1]
        eps = harmonic.overlap(rsum, dist)
        if eps < -band:
            continue
        X = f00 * lx + f01 * ly
        Y = f10 * lx + f11 * ly
        Lr[0] = X
        Lr[1] = Y
        if eps <= band and not touches(ids[a] - 1, ids[b] - 1, Lr, rule, rsum):
            continue
        count += 1
        nx = lx / dist
        ny = ly / dist
        W += harmonic.energy(1.0, eps)
        u0 = nx * X
        u1 = nx * Y
        u2 = ny * X
        u3 = ny * Y
        fn = harmonic.force(1.0, eps)
        p[0] += fn * u0
        p[1] += fn * u1
        p[2] += fn * u2
        p[3] += fn * u3
        if tangent:
            c, e = harmonic.stiffness(eps, dist)
            g[0] -= e * X * X
            g[1] -= e * X * Y
            g[2] -= e * Y * Y
            v0 = lx * X
            v1 = lx * Y
            v2 = ly * X
            v3 = ly * Y
            cv0 = c * v0
            cv1 = c * v1
            cv2 = c * v2
            m[0, 0] += cv0 * v0
            m[0, 1] += cv0 * v1
            m[0, 2] += cv0 * v2
            m[0, 3] += cv0 * v3
            m[1, 1] += cv1 * v1
            m[1, 2] += cv1 * v2
            m[1, 3] += cv1 * v3
            m[2, 2] += cv2 * v2
            m[2, 3] += cv2 * v3
            m[3, 3] += c * v3 * v3
    for q in range(4):
        P[q // 2, q % 2] = p[q]
    if tangent:
        for q in range(4):
            for r in range(q):
                m[q, r] = m[r, q]
        G = ((g[0], g[1]), (g[1], g[2]))
        for q in range(4):
            i, J = q // 2, q % 2
            for r in range(4):
                kk, Lc = r // 2, r % 2
                A[i, J, kk, Lc] = m[q, r] + (G[J][Lc] if i == kk else 0.0)
    return W, count


@njit(cache=True, nogil=True)
def place_affine_at(fractional, cell_map_inverse, h, n, x_address, id_address):
    """:func:`place_affine` on LAMMPS's own arrays, given their addresses."""
    place_affine(
        fractional, cell_map_inverse, h, ids_view(id_address, n), positions_view(x_address, n)
    )


@njit(cache=True, nogil=True)
def neighbour_contact_sums(
    fn,
    handle,
    list_index,
    n_elements,
    x_address,
    id_address,
    n_all,
    radii,
    Fp_inverse,
    tangent,
    P,
    A,
    rule,
    band,
):
    """Read the neighbour list and sum over its contacts (:func:`contact_sums`), in one call."""
    ii, jj = _read_list(fn, handle, list_index, n_elements)
    x = positions_view(x_address, n_all)
    ids = ids_view(id_address, n_all)
    if P.shape[0] == 2:
        return contact_sums_2d(ii, jj, ids, x, radii, Fp_inverse, tangent, P, A, rule, band)
    return contact_sums(ii, jj, ids, x, radii, Fp_inverse, tangent, P, A, rule, band)


@njit(cache=True)
def touching_entries(ii, jj, ids, x, radii, Fp_inverse, rule, band):
    """The neighbour-list entries that are contacts by the shared rule (:func:`touches`).

    The same selection as :func:`contact_sums` (``eps >= -band`` from LAMMPS's
    positions, then ``touches`` with ``L = F'^-1 l``), for ``contacts()``.

    Returns
    -------
    p, q : ndarray (K,) int64
        RVE indices (atom id - 1) of the branch's start and end particle.
    L : ndarray (K, d)
        Reference branch ``F'^-1 l`` from LAMMPS's positions (the image follows
        from it as in ``touches``).
    """
    d = Fp_inverse.shape[0]
    K = len(ii)
    p = np.empty(K, dtype=np.int64)
    q = np.empty(K, dtype=np.int64)
    Ls = np.empty((K, d))
    l = np.empty(d)
    L = np.empty(d)
    count = 0
    for k in range(K):
        a = ii[k]
        b = jj[k]
        s = 0.0
        for r in range(d):
            l[r] = x[b, r] - x[a, r]
            s += l[r] * l[r]
        rsum = radii[ids[a] - 1] + radii[ids[b] - 1]
        eps = harmonic.overlap(rsum, np.sqrt(s))
        if eps < -band:
            continue
        for r in range(d):
            v = 0.0
            for c in range(d):
                v += Fp_inverse[r, c] * l[c]
            L[r] = v
        if eps <= band and not touches(ids[a] - 1, ids[b] - 1, L, rule, rsum):
            continue
        p[count] = ids[a] - 1
        q[count] = ids[b] - 1
        Ls[count] = L
        count += 1
    return p[:count], q[:count], Ls[:count]


def neighbour_touching_entries(fn, handle, list_index, n_elements, x_address, id_address,
                               n_all, radii, Fp_inverse, rule, band):  # fmt: skip
    """Read the neighbour list and select its contacts (:func:`touching_entries`)."""
    ii, jj = _read_list(fn, handle, list_index, n_elements)
    x = positions_view(x_address, n_all)
    ids = ids_view(id_address, n_all)
    return touching_entries(ii, jj, ids, x, radii, Fp_inverse, rule, band)
