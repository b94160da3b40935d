"""Energy, gradient and Hessians of the relaxed RVE (docs/theory.md (12)-(16)).

For contacts c = (i, j, n) with ``l_c = F L_c + w_j - w_i`` (13) and
``eps_c = r_i + r_j - |l_c| >= 0``:

    E      = sum_c kn eps_c^2 / 2                                   [J per unit thickness]
    f_c    = dE/dl_c = -kn eps_c n_c                                (7)
    g      = dE/dw:    g_j += f_c, g_i -= f_c                      (14)
    k_c    = d2E/dl_c2 = kn [n n - (eps/|l|)(I - n n)]             §7
    K_ww   : blocks +k_c on (i,i), (j,j); -k_c on (i,j), (j,i)      (14)
    B      = d2E/dw dF: rows of j: +(k_c)_mk L_L, rows of i: -       (16)
    A_w    = (1/V) sum_c (k_c)_ik L_J L_L                           (10), (16)

Self-image contacts (i == j) enter E, P and A_w but not g, K_ww or B.
Sums run over contacts in list order (canonical), so results are bitwise
reproducible for a given contact set.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from coupler.micro.contact import harmonic
from coupler.micro.contact.record import Contacts


def subset(c: Contacts, mask: np.ndarray) -> Contacts:
    """The contacts of ``c`` selected by ``mask`` (C,) bool, in the same order."""
    return c.subset(mask)


def touching(nb, F: np.ndarray, w: np.ndarray) -> Contacts:
    """Contacts (eps >= 0, docs/theory.md (4)) of the list ``nb`` at (F, w)."""
    return contact_model(0.0, nb, F, w, 0)[0]


def contact_model(kn: float, nb, F: np.ndarray, w: np.ndarray, n_particles: int, rows=None):
    """The contacts at (F, w) with E (8) and g = dE/dw (14), in one compiled pass.

    ``rows=None``: the touching rows of the list ``nb`` (eps >= 0); otherwise the
    rows ``rows`` of a held set, whatever the sign of eps.  Returns
    ``(contacts, E, g, res)``, ``res = max_p |g_p|``; E, g and res are computed
    only where ``n_particles > 0``.
    """
    held = rows is not None
    r = np.zeros(0, dtype=np.int64) if rows is None else np.ascontiguousarray(rows, np.int64)
    sel, i, j, image, L, l, dist, eps, E, g, res = _contact_model(
        nb.branch,
        nb.i,
        nb.j,
        nb.image,
        nb.radius_sum,
        np.ascontiguousarray(F, dtype=float),
        np.ascontiguousarray(w, dtype=float),
        r,
        held,
        float(kn),
        int(n_particles),
    )
    return Contacts(i, j, image, L, l, eps, dist, index=sel), E, g, res


#: a list row with |l|^2 above (r_i + r_j)^2 (1 + this) is apart for certain, and its sqrt
#: is skipped: the computed threshold is at least (r_i + r_j)^2 (1 + 1e-14 - 3 ulps), so
#: the rounded |l| exceeds r_i + r_j by about 20 ulps, and eps < 0 there as in the general
#: loops (a margin of 1e-15, tried first, left about one ulp)
APART = 1e-14


@njit(cache=True, nogil=True)
def _contact_model(branch, ci, cj, cimage, rsum, F, w, rows, held, kn, n_particles, general=False):
    """Compiled :func:`contact_model`: l = F L + w_j - w_i (13), |l|, eps, then E and g
    summed in list order.  d = 2 written out (:func:`_branches2`, :func:`_forces2`: the
    same operations in the same order, so the same bits; numba does not unroll the loops
    over d); ``general``: the general loops for every d (the reference of the tests)."""
    d = F.shape[0]
    m = len(rows) if held else len(ci)
    sel = np.empty(m, dtype=np.int64)
    l = np.empty((m, d))
    dist = np.empty(m)
    eps = np.empty(m)
    two = d == 2 and not general
    if two:
        cnt = _branches2(branch, ci, cj, rsum, F, w, rows, held, sel, l, dist, eps)
    else:
        cnt = _branches_nd(branch, ci, cj, rsum, F, w, rows, held, sel, l, dist, eps)
    g = np.zeros((n_particles, d))
    E = res = 0.0
    if n_particles > 0:
        if two:
            E, res = _forces2(ci, cj, sel, l, dist, eps, cnt, kn, g)
        else:
            E, res = _forces_nd(ci, cj, sel, l, dist, eps, cnt, kn, g)
    sel = sel[:cnt].copy()
    return (
        sel,
        ci[sel],
        cj[sel],
        cimage[sel],
        branch[sel],
        l[:cnt].copy(),
        dist[:cnt].copy(),
        eps[:cnt].copy(),
        E,
        g,
        res,
    )


@njit(cache=True, nogil=True)
def _branches_nd(branch, ci, cj, rsum, F, w, rows, held, sel, l, dist, eps):
    """The row loop of :func:`_contact_model` for any d; returns the count selected."""
    d = F.shape[0]
    m = len(rows) if held else len(ci)
    lc = np.empty(d)
    cnt = 0
    for t in range(m):
        r = rows[t] if held else t
        a, b = ci[r], cj[r]
        s = 0.0
        for x in range(d):
            v = w[b, x] - w[a, x]
            for y in range(d):
                v += F[x, y] * branch[r, y]
            lc[x] = v
            s += v * v
        dd = np.sqrt(s)
        e = harmonic.overlap(rsum[r], dd)
        if held or e >= 0.0:
            sel[cnt] = r
            for x in range(d):
                l[cnt, x] = lc[x]
            dist[cnt] = dd
            eps[cnt] = e
            cnt += 1
    return cnt


@njit(cache=True, nogil=True)
def _forces_nd(ci, cj, sel, l, dist, eps, cnt, kn, g):
    """E, g (into ``g``, zeros) and max_p |g_p| of the first ``cnt`` contacts, any d."""
    d = l.shape[1]
    E = 0.0
    for c in range(cnt):
        E += harmonic.energy(1.0, eps[c])
        a, b = ci[sel[c]], cj[sel[c]]
        if a != b:
            q = harmonic.force(kn, eps[c]) / dist[c]
            for x in range(d):
                f = q * l[c, x]
                g[b, x] += f
                g[a, x] -= f
    E *= kn
    res = 0.0
    for p in range(g.shape[0]):
        s = 0.0
        for x in range(d):
            s += g[p, x] * g[p, x]
        res = max(res, np.sqrt(s))
    return E, res


@njit(cache=True, nogil=True, inline="always")
def branch2(w, a, b, b0, b1, F00, F01, F10, F11):
    """``(l0, l1, |l|^2)`` of l = w_b - w_a + F L (13) for d = 2, in the operations and order
    of the general loops (``_branches_nd``): the same bits."""
    l0 = w[b, 0] - w[a, 0]
    l0 += F00 * b0
    l0 += F01 * b1
    l1 = w[b, 1] - w[a, 1]
    l1 += F10 * b0
    l1 += F11 * b1
    s = 0.0
    s += l0 * l0
    s += l1 * l1
    return l0, l1, s


@njit(cache=True, nogil=True)
def _branches2(branch, ci, cj, rsum, F, w, rows, held, sel, l, dist, eps):
    """The row loop of :func:`_contact_model` for d = 2; returns the count selected.  A row
    apart for certain (``APART``) is not selected without its sqrt."""
    F00, F01, F10, F11 = F[0, 0], F[0, 1], F[1, 0], F[1, 1]
    m = len(rows) if held else len(ci)
    cnt = 0
    for t in range(m):
        r = rows[t] if held else t
        a, b = ci[r], cj[r]
        v0, v1, s = branch2(w, a, b, branch[r, 0], branch[r, 1], F00, F01, F10, F11)
        rs = rsum[r]
        if not held and s > rs * rs * (1.0 + APART):
            continue
        dd = np.sqrt(s)
        e = harmonic.overlap(rs, dd)
        if held or e >= 0.0:
            sel[cnt] = r
            l[cnt, 0] = v0
            l[cnt, 1] = v1
            dist[cnt] = dd
            eps[cnt] = e
            cnt += 1
    return cnt


@njit(cache=True, nogil=True)
def _forces2(ci, cj, sel, l, dist, eps, cnt, kn, g):
    """E and g (into ``g``, zeros) of the first ``cnt`` contacts, and max_p |g_p|, for d = 2
    (the sums of :func:`_contact_model` in the same order)."""
    E = 0.0
    for c in range(cnt):
        E += harmonic.energy(1.0, eps[c])
        a, b = ci[sel[c]], cj[sel[c]]
        if a != b:
            q = harmonic.force(kn, eps[c]) / dist[c]
            f0 = q * l[c, 0]
            f1 = q * l[c, 1]
            g[b, 0] += f0
            g[a, 0] -= f0
            g[b, 1] += f1
            g[a, 1] -= f1
    E *= kn
    res = 0.0
    for p in range(g.shape[0]):
        s = 0.0
        s += g[p, 0] * g[p, 0]
        s += g[p, 1] * g[p, 1]
        res = max(res, np.sqrt(s))
    return E, res


def energy(kn: float, c: Contacts) -> float:
    """E = sum kn eps^2 / 2 (not divided by V): ``harmonic.energy(kn, 1)`` times sum eps^2."""
    return harmonic.energy(float(kn), 1.0) * float(np.dot(c.overlap, c.overlap))


def contact_forces(kn: float, c: Contacts) -> np.ndarray:
    """f_c = -kn eps n (C, d), force on i from j (docs/theory.md (7)), formed as
    ``force(kn, eps / |l|) l`` (the force is linear in eps)."""
    return harmonic.force(float(kn), c.overlap / c.distance)[:, None] * c.current_branch


def gradient(kn: float, c: Contacts, n_particles: int) -> np.ndarray:
    """g = dE/dw (N, d) (14): minus the net contact force on each particle."""
    d = c.current_branch.shape[1]
    f = contact_forces(kn, c)
    m = c.pair
    i, j, f = c.i[m], c.j[m], f[m]
    g = np.empty((n_particles, d))
    for a in range(d):
        g[:, a] = np.bincount(j, f[:, a], n_particles) - np.bincount(i, f[:, a], n_particles)
    return g


def contact_stiffness(kn: float, c: Contacts) -> np.ndarray:
    """k_c = kn (a l l - b I) (C, d, d) (§7; = the form of (10); ``harmonic.stiffness``)."""
    return _contact_stiffness(
        float(kn),
        np.ascontiguousarray(c.current_branch, dtype=float),
        np.ascontiguousarray(c.distance, dtype=float),
        np.ascontiguousarray(c.overlap, dtype=float),
    )


@njit(cache=True, nogil=True)
def _contact_stiffness(kn, l, dist, eps):
    C, d = l.shape
    k = np.empty((C, d, d))
    if d == 2:  # written out: the same operations in the same order
        for c in range(C):
            a_, b_ = harmonic.stiffness(eps[c], dist[c])
            l0, l1 = l[c, 0], l[c, 1]
            k[c, 0, 0] = kn * (a_ * l0 * l0 - b_)
            k[c, 0, 1] = kn * (a_ * l0 * l1)
            k[c, 1, 0] = kn * (a_ * l1 * l0)
            k[c, 1, 1] = kn * (a_ * l1 * l1 - b_)
        return k
    return _contact_stiffness_nd(kn, l, dist, eps)


@njit(cache=True, nogil=True)
def _contact_stiffness_nd(kn, l, dist, eps):
    """:func:`_contact_stiffness` for any d (general loops)."""
    C, d = l.shape
    k = np.empty((C, d, d))
    for c in range(C):
        a_, b_ = harmonic.stiffness(eps[c], dist[c])
        for a in range(d):
            for b in range(d):
                v = a_ * l[c, a] * l[c, b]
                if a == b:
                    v -= b_
                k[c, a, b] = kn * v
    return k


def mixed_b(k: np.ndarray, c: Contacts, dof: np.ndarray, n_dof: int) -> np.ndarray:
    """B = d2E/dw dF (16), dense (n_dof d, d*d): column (k, L) row-major."""
    return _mixed_b(
        np.ascontiguousarray(k, dtype=float),
        np.ascontiguousarray(c.branch, dtype=float),
        np.ascontiguousarray(c.i, dtype=np.int64),
        np.ascontiguousarray(c.j, dtype=np.int64),
        np.ascontiguousarray(dof, dtype=np.int64),
        int(n_dof),
    )


@njit(cache=True, nogil=True)
def _mixed_b(k, L, ci, cj, dof, n_dof):
    """Compiled :func:`mixed_b`: rows of j get +(k_c)_mk L_L, rows of i -, in contact order."""
    C, d = L.shape
    B = np.zeros((n_dof * d, d * d))
    for c in range(C):
        if ci[c] == cj[c]:
            continue
        bi, bj = dof[ci[c]], dof[cj[c]]
        for m in range(d):
            for kk in range(d):
                for ll in range(d):
                    v = k[c, m, kk] * L[c, ll]
                    if bj >= 0:
                        B[bj * d + m, kk * d + ll] += v
                    if bi >= 0:
                        B[bi * d + m, kk * d + ll] -= v
    return B


def first_piola(kn: float, c: Contacts, volume: float) -> np.ndarray:
    """P = (1/V) sum f_c (x) L_c (15)."""
    return np.einsum("ci,cJ->iJ", contact_forces(kn, c), c.branch) / volume


def tangent_fixed_w(k: np.ndarray, c: Contacts, volume: float) -> np.ndarray:
    """A_w[i,J,k,L] = (1/V) sum (k_c)_ik L_J L_L (16), at fixed w (compiled; summed in
    contact order)."""
    return _tangent_fixed_w(
        np.ascontiguousarray(k, dtype=float), np.ascontiguousarray(c.branch, dtype=float)
    ) / float(volume)


@njit(cache=True, nogil=True)
def _tangent_fixed_w(k, L):
    C, d = L.shape
    A = np.zeros((d, d, d, d))
    for c in range(C):
        for i in range(d):
            for kk in range(d):
                kc = k[c, i, kk]
                for J in range(d):
                    q = kc * L[c, J]
                    for LL in range(d):
                        A[i, J, kk, LL] += q * L[c, LL]
    return A
