"""A frozen copy of the d = 2 kernels of coupler/micro/relaxed/ldl.py as they were on main
at b983d49 (scalar inner loops), the reference of tests/test_relaxed_ldl_bitwise.py: the
kernels there must give the same bits for every input.  Do not edit (a change here would
hide a change of results there).  ``_elimination_tree``, ``_ldl`` (any d) and ``_ldl_solve``
are the same code today as at b983d49 and are imported rather than copied: the d = 3 cases
compare the new assembly and solve wrappers over that one general factorisation."""

import numpy as np
from numba import njit

from coupler.micro.relaxed.ldl import _elimination_tree, _ldl, _ldl_solve


def factorise(k, i, j, held, pos, kn, mu=0.0, pivot_floor=1e-12):
    """``relaxed.ldl.factorise`` of b983d49: (Ap, Ai, Ax, Lp, Li, Lx, Lk, D, pd)."""
    return _factorise(
        np.ascontiguousarray(k, dtype=float),
        np.ascontiguousarray(i, dtype=np.int64),
        np.ascontiguousarray(j, dtype=np.int64),
        np.ascontiguousarray(held, dtype=np.bool_),
        np.ascontiguousarray(pos, dtype=np.int64),
        float(kn),
        float(mu),
        pivot_floor,
    )


def solve(Lp, Li, Lx, Lk, D, pos, held, rhs):
    """``relaxed.ldl.Factor.solve`` of b983d49."""
    d = Lk.shape[1]
    rhs = np.asarray(rhs, dtype=float)
    one = rhs.ndim == 1
    b = rhs.reshape(len(rhs), -1)
    perm = (pos[:, None] * d + np.arange(d)[None, :]).ravel()
    x = np.zeros_like(b)
    x[perm] = b
    (_ldl_solve2 if d == 2 else _ldl_solve)(Lp, Li, Lx, Lk, D, x)
    out = x[perm]
    out.reshape(len(pos), d, -1)[held] = 0.0
    return out[:, 0] if one else out


@njit(cache=True, nogil=True)
def _factorise(k, i, j, held, pos, kn, mu, pivot_floor):
    """Compiled :func:`factorise`: the permuted blocks (self-images skipped, held
    particles ``kn I``), the assembly and the LDL^T; pd as :attr:`Factor.positive_definite`."""
    d = k.shape[1]
    N = len(pos)
    C = 0
    for c in range(len(i)):
        if i[c] != j[c]:
            C += 1
    kk = np.empty((C, d, d))
    bi = np.empty(C, dtype=np.int64)
    bj = np.empty(C, dtype=np.int64)
    e = 0
    for c in range(len(i)):
        if i[c] != j[c]:
            kk[e] = k[c]
            bi[e] = -1 if held[i[c]] else pos[i[c]]
            bj[e] = -1 if held[j[c]] else pos[j[c]]
            e += 1
    diag = np.empty(N * d)
    for p in range(N):
        v = kn if held[p] else mu
        for a in range(d):
            diag[pos[p] * d + a] = v
    Ap, Ai, Ax = _assemble_blocks(kk, bi, bj, N, d, diag)
    if d == 2:
        Lp, Li, Lx, Lk, D, ok = _ldl2(Ap, Ai, Ax)
    else:
        Lp, Li, Lx, Lk, D, ok = _ldl(Ap, Ai, Ax)
    top = 0.0
    for q in range(len(D)):
        top = max(top, abs(D[q]))
    pd = ok and top > 0.0
    if pd:
        for q in range(len(D)):
            if not D[q] > pivot_floor * top:
                pd = False
                break
    return Ap, Ai, Ax, Lp, Li, Lx, Lk, D, pd


@njit(cache=True, nogil=True)
def _assemble_blocks(k, bi, bj, n_blocks, d, diag):
    """Upper block triangle (block row <= block column) of K in block CSC, rows sorted.

    Block (p, p) gets +k_c, (q, q) +k_c, (p, q) and (q, p) -k_c for each contact
    (p, q) = (bi, bj) (a -1 drops the terms of that side); ``diag`` (n_blocks d)
    is added to the diagonal.  Every diagonal block is stored, last in its
    column.  Returns (Ap, Ai, Ax): Ax[t] is the (d, d) block (row Ai[t], column).
    Contacts are summed in contact order (bitwise reproducible).
    """
    C = len(bi)
    count = np.ones(n_blocks, dtype=np.int64)
    for c in range(C):
        p, q = bi[c], bj[c]
        if p >= 0 and q >= 0 and p != q:
            count[max(p, q)] += 1  # block (min, max) lives in block column max
    start = np.zeros(n_blocks + 1, dtype=np.int64)
    for q in range(n_blocks):
        start[q + 1] = start[q] + count[q]
    rows = np.empty(start[n_blocks], dtype=np.int64)
    fill = start[:-1].copy()
    for c in range(C):
        p, q = bi[c], bj[c]
        if p >= 0 and q >= 0 and p != q:
            hi = max(p, q)
            rows[fill[hi]] = min(p, q)
            fill[hi] += 1
    Ap = np.zeros(n_blocks + 1, dtype=np.int64)
    Ai = np.empty(start[n_blocks], dtype=np.int64)
    for q in range(n_blocks):
        # insertion sort of the (few) rows of column q, duplicates dropped, diagonal last
        a, b = start[q], fill[q]
        for t in range(a + 1, b):
            v = rows[t]
            s = t - 1
            while s >= a and rows[s] > v:
                rows[s + 1] = rows[s]
                s -= 1
            rows[s + 1] = v
        u = Ap[q]
        for t in range(a, b):
            if t == a or rows[t] != rows[t - 1]:
                Ai[u] = rows[t]
                u += 1
        Ai[u] = q
        Ap[q + 1] = u + 1
    Ax = np.zeros((Ap[n_blocks], d, d))
    for c in range(C):
        p, q = bi[c], bj[c]
        for side in range(3):
            if side == 0:
                r, col, s = p, p, 1.0
            elif side == 1:
                r, col, s = q, q, 1.0
            else:
                r, col, s = min(p, q), max(p, q), -1.0
                if p == q:
                    continue
            if r < 0 or col < 0:
                continue
            t = Ap[col]
            while Ai[t] != r:
                t += 1
            for a in range(d):
                for b in range(d):
                    Ax[t, a, b] += s * k[c, a, b]
    for q in range(n_blocks):
        t = Ap[q + 1] - 1
        for a in range(d):
            Ax[t, a, a] += diag[q * d + a]
    return Ap, Ai, Ax[: Ap[n_blocks]]


@njit(cache=True, nogil=True)
def _ldl2(Ap, Ai, Ax):
    """:func:`_ldl` for d = 2, written out (numba does not unroll the general loops over
    the blocks, which were then slower than a scalar LDL^T)."""
    n = len(Ap) - 1
    parent, Lp = _elimination_tree(Ap, Ai)
    flag = np.full(n, -1, dtype=np.int64)
    lnz = np.zeros(n, dtype=np.int64)
    Li = np.empty(Lp[n], dtype=np.int64)
    Lx = np.empty((Lp[n], 2, 2))
    Lk = np.zeros((n, 2, 2))
    piv = np.zeros(2 * n)
    A = Ax.reshape(-1, 4)
    L = Lx.reshape(-1, 4)
    Y = np.zeros((n, 4))
    pattern = np.empty(n, dtype=np.int64)
    for k in range(n):
        top = n
        flag[k] = k
        lnz[k] = 0
        d00 = d01 = d10 = d11 = 0.0
        for p in range(Ap[k], Ap[k + 1]):
            i = Ai[p]
            if i == k:
                d00 += A[p, 0]
                d01 += A[p, 1]
                d10 += A[p, 2]
                d11 += A[p, 3]
                continue
            Y[i, 0] += A[p, 0]
            Y[i, 1] += A[p, 1]
            Y[i, 2] += A[p, 2]
            Y[i, 3] += A[p, 3]
            length = 0
            while flag[i] != k:
                pattern[length] = i
                length += 1
                flag[i] = k
                i = parent[i]
            while length > 0:
                top -= 1
                length -= 1
                pattern[top] = pattern[length]
        while top < n:
            i = pattern[top]
            l10 = Lk[i, 1, 0]
            y0, y1 = Y[i, 0], Y[i, 1]
            y2 = Y[i, 2] - l10 * y0
            y3 = Y[i, 3] - l10 * y1
            Y[i, 0] = Y[i, 1] = Y[i, 2] = Y[i, 3] = 0.0
            p2 = Lp[i] + lnz[i]
            for p in range(Lp[i], p2):
                r = Li[p]
                l0, l1, l2, l3 = L[p, 0], L[p, 1], L[p, 2], L[p, 3]
                Y[r, 0] -= l0 * y0 + l1 * y2
                Y[r, 1] -= l0 * y1 + l1 * y3
                Y[r, 2] -= l2 * y0 + l3 * y2
                Y[r, 3] -= l2 * y1 + l3 * y3
            k0 = y0 / piv[2 * i]
            k1 = y2 / piv[2 * i + 1]
            k2 = y1 / piv[2 * i]
            k3 = y3 / piv[2 * i + 1]
            d00 -= k0 * y0 + k1 * y2
            d01 -= k0 * y1 + k1 * y3
            d10 -= k2 * y0 + k3 * y2
            d11 -= k2 * y1 + k3 * y3
            Li[p2] = k
            L[p2, 0], L[p2, 1], L[p2, 2], L[p2, 3] = k0, k1, k2, k3
            lnz[i] += 1
            top += 1
        Lk[k, 0, 0] = Lk[k, 1, 1] = 1.0
        piv[2 * k] = d00
        if not d00 > 0.0:
            return Lp, Li, Lx, Lk, piv, False
        l10 = d10 / d00
        Lk[k, 1, 0] = l10
        p1 = d11 - l10 * d10
        piv[2 * k + 1] = p1
        if not p1 > 0.0:
            return Lp, Li, Lx, Lk, piv, False
    return Lp, Li, Lx, Lk, piv, True


@njit(cache=True, nogil=True)
def _ldl_solve2(Lp, Li, Lx, Lk, piv, X):
    """:func:`_ldl_solve` for d = 2, written out."""
    n = len(Lp) - 1
    m = X.shape[1]
    L = Lx.reshape(-1, 4)
    for j in range(n):
        l10 = Lk[j, 1, 0]
        for c in range(m):
            X[2 * j + 1, c] -= l10 * X[2 * j, c]
        for p in range(Lp[j], Lp[j + 1]):
            r = Li[p]
            for c in range(m):
                x0, x1 = X[2 * j, c], X[2 * j + 1, c]
                X[2 * r, c] -= L[p, 0] * x0 + L[p, 1] * x1
                X[2 * r + 1, c] -= L[p, 2] * x0 + L[p, 3] * x1
    for q in range(2 * n):
        for c in range(m):
            X[q, c] /= piv[q]
    for j in range(n - 1, -1, -1):
        for p in range(Lp[j], Lp[j + 1]):
            r = Li[p]
            for c in range(m):
                x0, x1 = X[2 * r, c], X[2 * r + 1, c]
                X[2 * j, c] -= L[p, 0] * x0 + L[p, 2] * x1
                X[2 * j + 1, c] -= L[p, 1] * x0 + L[p, 3] * x1
        l10 = Lk[j, 1, 0]
        for c in range(m):
            X[2 * j, c] -= l10 * X[2 * j + 1, c]
