"""Compiled loops of the relaxed LAMMPS engine (numba, cached, no fast-math).

Relaxed kinematics place particle k at ``x_k = F' X_k + w'_k`` (docs/theory.md
(12), LAMMPS frame ``F' = Q^T F``, ``w' = Q^T w``).  These loops run on the
arrays LAMMPS owns, by atom id, so that no per-atom or per-contact work is left
to Python:

* :func:`place_relaxed_at` writes ``h wrap(M^-1 S_k) + w'_k`` into LAMMPS's
  position array (the affine placement of ``affine.lammps_kernels.place_affine`` plus
  the fluctuation);
* :func:`fluctuations_at` reads the positions back and returns w' (each
  particle's displacement from its affine place, reduced to the nearest
  lattice image);
* :func:`neighbour_overlaps` reads the pair style's neighbour list and returns
  the touching entries (``eps = r_i + r_j - |x_j - x_i| >= 0`` from LAMMPS's
  positions, ghosts included) with their branch vectors and overlaps;
* :func:`forces_at` copies LAMMPS's per-atom forces into RVE order.

Each performs the same IEEE operations in the same order on the same inputs,
so an evaluation stays a pure function of (F, w_n), bitwise.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from coupler.lammps.neighbours import _read_list, ids_view, positions_view
from coupler.micro.contact import harmonic, keys


@njit(cache=True)
def _affine(fractional, cell_map_inverse, h, k, out, s):
    """``out = h wrap(M^-1 S_k)`` (as ``affine.lammps_kernels.place_affine``, same operations;
    ``s``: scratch of length d)."""
    d = h.shape[0]
    row = fractional[k]
    for a in range(d):
        v = 0.0
        for b in range(d):
            v += cell_map_inverse[a, b] * row[b]
        s[a] = v - np.floor(v)
    for a in range(d):
        v = 0.0
        for b in range(a, d):
            v += h[a, b] * s[b]
        out[a] = v


@njit(cache=True)
def place_relaxed_at(fractional, cell_map_inverse, h, w, n, x_address, id_address):
    """``x[k] = h wrap(M^-1 S[id_k]) + w'[id_k]`` for the n local atoms (docs/theory.md (12)).

    Parameters
    ----------
    fractional : ndarray (N, d)
        Reference fractional coordinates ``S = H^-1 X`` of the LAMMPS cell.
    cell_map_inverse : ndarray (d, d)
        ``M^-1`` (integer values) of the box.
    h : ndarray (d, d)
        Upper-triangular LAMMPS box [m].
    w : ndarray (N, d)
        Fluctuations in the LAMMPS frame [m], RVE order.
    n : int
        Local atoms.
    x_address, id_address : int
        LAMMPS's ``x`` and ``id`` arrays.
    """
    x = positions_view(x_address, n)
    ids = ids_view(id_address, n)
    d = h.shape[0]
    xa = np.empty(d)
    s = np.empty(d)
    for k in range(n):
        p = ids[k] - 1
        _affine(fractional, cell_map_inverse, h, p, xa, s)
        for a in range(d):
            x[k, a] = xa[a] + w[p, a]


@njit(cache=True)
def fluctuations_at(fractional, cell_map_inverse, h, h_inverse, n, x_address, id_address):
    """w' (N, d) from LAMMPS's positions: ``x - h wrap(M^-1 S)`` minus the nearest lattice vector.

    Valid while every ``|w'|`` is below half the shortest lattice vector (the
    relaxation moves particles by a fraction of a radius).
    """
    x = positions_view(x_address, n)
    ids = ids_view(id_address, n)
    d = h.shape[0]
    w = np.zeros((n, d))
    xa = np.empty(d)
    u = np.empty(d)
    s = np.empty(d)
    scratch = np.empty(d)
    for k in range(n):
        p = ids[k] - 1
        _affine(fractional, cell_map_inverse, h, p, xa, scratch)
        for a in range(d):
            u[a] = x[k, a] - xa[a]
        for a in range(d):
            v = 0.0
            for b in range(d):
                v += h_inverse[a, b] * u[b]
            s[a] = np.rint(v)
        for a in range(d):
            v = u[a]
            for b in range(d):
                v -= h[a, b] * s[b]
            w[p, a] = v
    return w


@njit(cache=True)
def forces_at(n, d, f_address, id_address):
    """LAMMPS's per-atom forces (n, d), RVE order [N; 2D: N/m]."""
    f = positions_view(f_address, n)
    ids = ids_view(id_address, n)
    out = np.zeros((n, d))
    for k in range(n):
        p = ids[k] - 1
        for a in range(d):
            out[p, a] = f[k, a]
    return out


@njit(cache=True)
def _pair(x, ids, radii, a, b, l):
    """Branch ``l = x_b - x_a`` (written into ``l``), ``|l|`` and the overlap
    ``r_a + r_b - |l|`` of the list entry (a, b) (local atom indices, ids 1-based)."""
    s = 0.0
    for r in range(len(l)):
        l[r] = x[b, r] - x[a, r]
        s += l[r] * l[r]
    dd = np.sqrt(s)
    return dd, harmonic.overlap(radii[ids[a] - 1] + radii[ids[b] - 1], dd)


@njit(cache=True)
def _overlaps(ii, jj, ids, x, radii, d, eps_min):
    K = len(ii)
    p = np.empty(K, dtype=np.int64)
    q = np.empty(K, dtype=np.int64)
    ls = np.empty((K, d))
    dist = np.empty(K)
    eps = np.empty(K)
    l = np.empty(d)
    count = 0
    for k in range(K):
        a = ii[k]
        b = jj[k]
        dd, e = _pair(x, ids, radii, a, b, l)
        if e < eps_min:
            continue
        p[count] = ids[a] - 1
        q[count] = ids[b] - 1
        for r in range(d):
            ls[count, r] = l[r]
        dist[count] = dd
        eps[count] = e
        count += 1
    return p[:count], q[:count], ls[:count], dist[:count], eps[:count]


@njit(cache=True)
def neighbour_overlaps(
    fn, handle, list_index, n_elements, x_address, id_address, n_all, radii, d, eps_min=0.0
):
    """The touching entries of the pair style's neighbour list (docs/theory.md (4), (13)):
    ``eps >= eps_min`` (0: contacts; -inf: every entry, for a held contact set).

    Returns
    -------
    p, q : ndarray (K,) int64
        RVE indices (atom id - 1) of the branch's start and end particle.
    l : ndarray (K, d)
        ``x_q - x_p`` from LAMMPS's positions (ghost images included), LAMMPS frame [m].
    distance, overlap : ndarray (K,)
        ``|l|`` and ``eps = r_p + r_q - |l| >= 0`` [m].
    """
    ii, jj = _read_list(fn, handle, list_index, n_elements)
    x = positions_view(x_address, n_all)
    ids = ids_view(id_address, n_all)
    return _overlaps(ii, jj, ids, x, radii, d, eps_min)


@njit(cache=True)
def canonical_entries(p, q, l, wp, Fp_inverse, H, H_inverse, X, S):
    """Image, canonical orientation and exact reference branch of each touching entry.

    The image n is the one LAMMPS's branch implies,
    ``rint(H^-1 F'^-1 (l - w'_q + w'_p) - (S_q - S_p))``; an entry is flipped,
    ``(p, q, n, l) -> (q, p, -n, -l)``, unless n is lexicographically positive
    or n = 0 and p < q (``contact.keys``).  ``L = (X_j - X_i) + sum_c n_c H[:, c]``
    element-wise as ``geometry.candidates.branch_vectors``.

    Returns ``(i, j, image, L, l)`` in entry order (``l`` possibly flipped).
    """
    K, d = l.shape
    i = np.empty(K, dtype=np.int64)
    j = np.empty(K, dtype=np.int64)
    image = np.empty((K, d), dtype=np.int64)
    L = np.empty((K, d))
    lo = np.empty((K, d))
    u = np.empty(d)
    for k in range(K):
        i[k], j[k], s = _entry(
            p[k], q[k], l[k], wp, Fp_inverse, H, H_inverse, X, S, image[k], L[k], u
        )
        for r in range(d):
            lo[k, r] = s * l[k, r]
    return i, j, image, L, lo


@njit(cache=True)
def _entry(a, b, l, wp, Fp_inverse, H, H_inverse, X, S, image, L, u):
    """Canonical orientation, image and exact reference branch of one list entry p -> q
    with branch ``l`` (for :func:`canonical_entries` and :func:`list_contacts`): fills
    ``image`` and ``L`` (``u``: scratch), returns ``(i, j, sign of l)``."""
    d = len(l)
    for r in range(d):
        v = 0.0
        for c in range(d):
            v += Fp_inverse[r, c] * (l[c] - (wp[b, c] - wp[a, c]))
        u[r] = v
    lead = 0
    for r in range(d):
        v = 0.0
        for c in range(d):
            v += H_inverse[r, c] * u[c]
        n = np.int64(np.rint(v - (S[b, r] - S[a, r])))
        image[r] = n
        if lead == 0 and n != 0:
            lead = 1 if n > 0 else -1
    flip = keys.flips(lead, a, b)
    if flip:
        a, b = b, a
        for r in range(d):
            image[r] = -image[r]
    for r in range(d):
        v = X[b, r] - X[a, r]
        for c in range(d):
            v = v + image[c] * H[r, c]
        L[r] = v
    return a, b, -1.0 if flip else 1.0


@njit(cache=True)
def list_contacts(
    fn, handle, list_index, n_elements, x_address, id_address, n_all, radii,
    wp, Fp_inverse, H, H_inverse, X, S, held,
):  # fmt: skip
    """The contacts of LAMMPS's neighbour list in the canonical order, in one pass:
    :func:`neighbour_overlaps`, :func:`canonical_entries` and the sort by (i, j, n) of
    ``contact.keys.packed_order`` (the same operations, so the same numbers, bitwise).

    ``held`` (K, 2 + d) int64 (the key rows ``Contacts.key``), or an empty
    (0, 2 + d) array.  Returns ``(touching, held_rows, found)``: ``touching`` the
    contacts (eps >= 0) and, for a held set, ``held_rows`` exactly the entries of those
    rows whatever the sign of eps (a held set, the smooth model E_S), both in the
    canonical order, each as ``(i, j, image, L, l, distance, overlap)``; ``found`` the
    number of held rows met, less than K where a held row is not in the list, and -1
    where the packed codes do not fit or a row is listed twice (the caller then takes
    the general path).
    """
    ii, jj = _read_list(fn, handle, list_index, n_elements)
    x = positions_view(x_address, n_all)
    ids = ids_view(id_address, n_all)
    N, d = X.shape
    K = len(ii)
    H_n = len(held)
    hcode = np.empty(H_n, dtype=np.int64)
    image_t = np.empty(d, dtype=np.int64)
    ok = keys.fits(N, d)
    for t in range(H_n):
        for r in range(d):
            image_t[r] = held[t, 2 + r]
        hcode[t] = keys.code(held[t, 0], held[t, 1], image_t, N)
        if hcode[t] < 0:
            ok = False
    if not ok:
        return _rows(0, d), _rows(0, d), -1
    ascending = True
    for t in range(1, H_n):
        if hcode[t] <= hcode[t - 1]:
            ascending = False
            break
    hsorted = hcode if ascending else np.sort(hcode)
    # the held rows of particle i are hsorted[first[i]:first[i + 1]] (codes grow with i)
    span = np.int64(N)
    for _ in range(d):
        span *= 2 * keys.IMAGE_HALF
    first = np.zeros(N + 1, dtype=np.int64)
    for t in range(H_n):
        first[hsorted[t] // span + 1] += 1
    for p in range(N):
        first[p + 1] += first[p]
    touch = _rows(K, d)
    rows = _rows(H_n, d)
    tcode = np.empty(K, dtype=np.int64)
    filled = np.zeros(H_n, dtype=np.bool_)
    l = np.empty(d)
    image = np.empty(d, dtype=np.int64)
    L = np.empty(d)
    u = np.empty(d)
    count = 0
    found = 0
    for k in range(K):
        a0 = ii[k]
        b0 = jj[k]
        dd, e = _pair(x, ids, radii, a0, b0, l)
        if H_n == 0 and e < 0.0:
            continue
        a, b, sign = _entry(ids[a0] - 1, ids[b0] - 1, l, wp, Fp_inverse, H, H_inverse, X, S,
                            image, L, u)  # fmt: skip
        code = keys.code(a, b, image, N)
        if code < 0:
            return _rows(0, d), _rows(0, d), -1
        if e >= 0.0:
            _put(touch, count, a, b, image, L, l, sign, dd, e)
            tcode[count] = code
            count += 1
        if H_n > 0:
            lo = first[a]  # among the few held rows of particle a
            while lo < first[a + 1] and hsorted[lo] < code:
                lo += 1
            if lo < first[a + 1] and hsorted[lo] == code:
                if filled[lo]:  # the same row twice in the list: the general path decides
                    return _rows(0, d), _rows(0, d), -1
                filled[lo] = True
                _put(rows, lo, a, b, image, L, l, sign, dd, e)
                found += 1
    order = np.argsort(tcode[:count])
    ti, tj, timage, tL, tl, tdist, teps = touch
    touching = (ti[order], tj[order], timage[order], tL[order], tl[order], tdist[order],
                teps[order])  # fmt: skip
    return touching, rows, found


@njit(cache=True)
def _rows(M, d):
    """Empty contact columns ``(i, j, image, L, l, distance, overlap)`` for M rows."""
    return (
        np.empty(M, dtype=np.int64),
        np.empty(M, dtype=np.int64),
        np.empty((M, d), dtype=np.int64),
        np.empty((M, d)),
        np.empty((M, d)),
        np.empty(M),
        np.empty(M),
    )


@njit(cache=True)
def _put(out, slot, a, b, image, L, l, sign, dd, e):
    oi, oj, oimage, oL, ol, odist, oeps = out
    oi[slot] = a
    oj[slot] = b
    for r in range(len(l)):
        oimage[slot, r] = image[r]
        oL[slot, r] = L[r]
        ol[slot, r] = sign * l[r]
    odist[slot] = dd
    oeps[slot] = e


@njit(cache=True)
def held_gradient(kn, i, j, l, dist, eps, n_particles):
    """g = dE_S/dw (N, d) of a held set (docs/theory.md (14)): ``relaxed.model.gradient``
    in one compiled loop, the same sums in the same order (``np.bincount`` of the
    contact forces ``f_c = force(kn, eps_c / |l_c|) l_c`` over j minus that over i, pairs
    only), so bitwise the same."""
    C, d = l.shape
    gj = np.zeros((n_particles, d))
    gi = np.zeros((n_particles, d))
    for c in range(C):
        a, b = i[c], j[c]
        if a == b:
            continue
        q = harmonic.force(kn, eps[c] / dist[c])
        for r in range(d):
            f = q * l[c, r]
            gj[b, r] += f
            gi[a, r] += f
    g = np.empty((n_particles, d))
    for p in range(n_particles):
        for r in range(d):
            g[p, r] = gj[p, r] - gi[p, r]
    return g
