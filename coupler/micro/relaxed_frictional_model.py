"""The incremental problem of the frictional relaxed RVE, compiled (docs/theory.md §8).

Unknowns per particle: the fluctuation w_p (2) and the rotation, carried as
``vartheta_p = r_ref theta_p`` [m] so that every unknown is a length and every residual
a force (torques divided by ``r_ref`` [N/m]).  For the contacts of a neighbour list at
the trial (F, w, theta), from the committed state (F_n, w_n, theta_n) and the committed
history of each row ``xi_n``:

* :func:`residual` -- the contacts (eps >= 0), their tangential history after the return
  mapping (35), sliding flags, forces and torques (36), and the residual g (37) (minus
  the net force and torque / r_ref of every particle);
* :func:`jacobian` -- in addition the algorithmic stiffness (39) assembled as
  K = dg/dq (COO triplets), dg/dF, and P (38) with dP/dq and dP/dF, for Newton and the
  condensed tangent (40).

d = 2 only (rotations are scalars).  Sums run over the list in its (canonical) order, so
results are a pure function of the trial and the committed state, bitwise.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from coupler.micro.contact import harmonic, tangential
from coupler.micro.relaxed_fire import ALPHA_START, DT_MAX, F_ALPHA, F_DEC, F_INC, N_MIN
from coupler.micro.relaxed_kernels import APART

#: rows of the per-contact outputs (``_contact``): f0, f1, tau_i, tau_j
_N_OUT = 4


@njit(cache=True, inline="always", error_model="numpy")
def _kinematics(L0, L1, a, b, F, w, Fn, wn):
    """``l`` (13) at the trial and ``l_n`` at the committed state, for d = 2."""
    l0 = w[b, 0] - w[a, 0] + F[0, 0] * L0 + F[0, 1] * L1
    l1 = w[b, 1] - w[a, 1] + F[1, 0] * L0 + F[1, 1] * L1
    m0 = wn[b, 0] - wn[a, 0] + Fn[0, 0] * L0 + Fn[0, 1] * L1
    m1 = wn[b, 1] - wn[a, 1] + Fn[1, 0] * L0 + Fn[1, 1] * L1
    return l0, l1, m0, m1


@njit(cache=True, nogil=True, error_model="numpy")
def residual(branch, ci, cj, rsum, radii, F, w, th, Fn, wn, thn, xin, kn, kt, mu, rref):
    """The contacts of the list at the trial and the residual g (37).

    Returns ``(sel, l, eps, xi, xi_trial, sliding, force, tau, g)``: the touching rows of
    the list, their current branch (C, 2) [m] and overlap [m], history after the return mapping [m], its trial value [m],
    sliding flag, force on i from j (C, 2) [N/m], torques (C, 2) on i and j [N], and
    g (N, 3) [N/m] (the third column: minus the net torque / r_ref).
    """
    K = len(ci)
    N = w.shape[0]
    sel = np.empty(K, dtype=np.int64)
    l_o = np.empty((K, 2))
    eps_o = np.empty(K)
    xi_o = np.empty(K)
    xtr_o = np.empty(K)
    slide_o = np.empty(K, dtype=np.bool_)
    f_o = np.empty((K, 2))
    tau_o = np.empty((K, 2))
    g = np.zeros((N, 3))
    cnt = 0
    for r in range(K):
        a, b = ci[r], cj[r]
        l0, l1, m0, m1 = _kinematics(branch[r, 0], branch[r, 1], a, b, F, w, Fn, wn)
        s = l0 * l0 + l1 * l1
        rs = rsum[r]
        if s > rs * rs * (1.0 + APART):  # apart for certain (relaxed_kernels.APART)
            continue
        dist = np.sqrt(s)
        eps = harmonic.overlap(rs, dist)
        if eps < 0.0:
            continue
        n0, n1 = l0 / dist, l1 / dist
        t0, t1 = -n1, n0
        ai, aj = tangential.levers(radii[a], radii[b], eps)
        dphi = tangential.branch_rotation(m0, m1, l0, l1)
        du = tangential.slip(ai, aj, dphi, th[a] - thn[a], th[b] - thn[b])
        xtr = xin[r] + du
        fn = -harmonic.force(kn, eps)  # kn eps >= 0, the normal force's magnitude
        xi, sliding, _ = tangential.return_map(kt, mu, fn, xtr)
        ft = tangential.force(kt, xi)
        f0 = -fn * n0 + ft * t0
        f1 = -fn * n1 + ft * t1
        sel[cnt] = r
        l_o[cnt, 0], l_o[cnt, 1] = l0, l1
        eps_o[cnt], xi_o[cnt], xtr_o[cnt], slide_o[cnt] = eps, xi, xtr, sliding
        f_o[cnt, 0], f_o[cnt, 1] = f0, f1
        tau_o[cnt, 0], tau_o[cnt, 1] = ai * ft, aj * ft
        cnt += 1
        if a != b:
            g[b, 0] += f0
            g[b, 1] += f1
            g[a, 0] -= f0
            g[a, 1] -= f1
        g[a, 2] -= ai * ft / rref
        g[b, 2] -= aj * ft / rref
    return (
        sel[:cnt].copy(),
        l_o[:cnt].copy(),
        eps_o[:cnt].copy(),
        xi_o[:cnt].copy(),
        xtr_o[:cnt].copy(),
        slide_o[:cnt].copy(),
        f_o[:cnt].copy(),
        tau_o[:cnt].copy(),
        g,
    )


@njit(cache=True, nogil=True, error_model="numpy")
def forces(branch, ci, cj, rsum, radii, F, w, th, Fn, wn, thn, xin, kn, kt, mu, rref, g):
    """g (37) only, into ``g`` (N, 3) (the operations of :func:`residual`, the same bits),
    and ``max |g|``: the force evaluation of the damped-dynamics fallback."""
    g[:] = 0.0
    for r in range(len(ci)):
        a, b = ci[r], cj[r]
        l0, l1, m0, m1 = _kinematics(branch[r, 0], branch[r, 1], a, b, F, w, Fn, wn)
        s = l0 * l0 + l1 * l1
        rs = rsum[r]
        if s > rs * rs * (1.0 + APART):
            continue
        dist = np.sqrt(s)
        eps = harmonic.overlap(rs, dist)
        if eps < 0.0:
            continue
        n0, n1 = l0 / dist, l1 / dist
        t0, t1 = -n1, n0
        ai, aj = tangential.levers(radii[a], radii[b], eps)
        dphi = tangential.branch_rotation(m0, m1, l0, l1)
        du = tangential.slip(ai, aj, dphi, th[a] - thn[a], th[b] - thn[b])
        fn = -harmonic.force(kn, eps)
        xi, _, _ = tangential.return_map(kt, mu, fn, xin[r] + du)
        ft = tangential.force(kt, xi)
        f0 = -fn * n0 + ft * t0
        f1 = -fn * n1 + ft * t1
        if a != b:
            g[b, 0] += f0
            g[b, 1] += f1
            g[a, 0] -= f0
            g[a, 1] -= f1
        g[a, 2] -= ai * ft / rref
        g[b, 2] -= aj * ft / rref
    res = 0.0
    for p in range(g.shape[0]):
        for k in range(3):
            res = max(res, abs(g[p, k]))
    return res


@njit(cache=True, nogil=True, error_model="numpy")
def fire_run(branch, ci, cj, rsum, radii, F, q, th0, Fn, wn, thn, xin, kn, kt, mu, rref, v, g,
             control, target, max_steps, w_b, slack):  # fmt: skip
    """FIRE steps (Bitzek et al. 2006; the parameters of ``relaxed_fire``) on the
    incremental problem in the scaled unknowns ``q`` (N, 3) = (w, r_ref theta), unit masses,
    time in units of ``sqrt(1/kn)``, on one neighbour list; ``q``, ``v`` and
    ``control = [dt, alpha, n_pos]`` are updated in place.  Stops when ``max |g| <= target``
    (returns (steps, 0)), when a particle has moved so far from the list's build state
    ``w_b`` that the list may not cover (``2 max |w - w_b| >= slack``: (steps, 1)), or after
    ``max_steps`` (steps, 2).  ``th0`` (N,) is scratch for the rotations."""
    N = q.shape[0]
    dt, alpha, n_pos = control[0], control[1], int(control[2])
    unit = 1.0 / np.sqrt(kn)
    w = np.empty((N, 2))
    steps, status = 0, 2
    while steps < max_steps:
        for p in range(N):
            w[p, 0], w[p, 1] = q[p, 0], q[p, 1]
            th0[p] = q[p, 2] / rref
        res = forces(branch, ci, cj, rsum, radii, F, w, th0, Fn, wn, thn, xin, kn, kt, mu,
                     rref, g)  # fmt: skip
        if res <= target:
            status = 0
            break
        power = vv = ff = 0.0
        for p in range(N):
            for k in range(3):
                power -= g[p, k] * v[p, k]
                vv += v[p, k] * v[p, k]
                ff += g[p, k] * g[p, k]
        if power > 0.0:
            scale = alpha * np.sqrt(vv) / np.sqrt(ff)
            for p in range(N):
                for k in range(3):
                    v[p, k] = (1.0 - alpha) * v[p, k] - scale * g[p, k]
            n_pos += 1
            if n_pos > N_MIN:
                dt = min(dt * F_INC, DT_MAX)
                alpha *= F_ALPHA
        else:
            for p in range(N):
                for k in range(3):
                    q[p, k] -= 0.5 * dt * unit * v[p, k]
                    v[p, k] = 0.0
            dt *= F_DEC
            alpha, n_pos = ALPHA_START, 0
        far = 0.0
        for p in range(N):
            for k in range(3):
                v[p, k] -= dt * unit * g[p, k]
                q[p, k] += dt * unit * v[p, k]
            e0, e1 = q[p, 0] - w_b[p, 0], q[p, 1] - w_b[p, 1]
            far = max(far, e0 * e0 + e1 * e1)
        steps += 1
        if 2.0 * np.sqrt(far) >= slack:
            status = 1
            break
    control[0], control[1], control[2] = dt, alpha, n_pos
    return steps, status


@njit(cache=True, nogil=True, error_model="numpy")
def _local(l0, l1, m0, m1, rs, ri, rj, dthi, dthj, xin, kn, kt, mu, J):
    """Force, torques and their derivatives (39) of one contact; ``J`` (4, 4) is filled:
    rows (f0, f1, tau_i, tau_j), columns (l0, l1, theta_i, theta_j)."""
    s = l0 * l0 + l1 * l1
    dist = np.sqrt(s)
    eps = harmonic.overlap(rs, dist)
    n0, n1 = l0 / dist, l1 / dist
    t0, t1 = -n1, n0
    ai, aj = tangential.levers(ri, rj, eps)
    dphi = tangential.branch_rotation(m0, m1, l0, l1)
    du = tangential.slip(ai, aj, dphi, dthi, dthj)
    xtr = xin + du
    fn = -harmonic.force(kn, eps)
    xi, sliding, sign = tangential.return_map(kt, mu, fn, xtr)
    ft = tangential.force(kt, xi)
    # d xi / d (l0, l1, th_i, th_j) (39)
    if sliding:
        c = -sign * mu * kn / kt
        x0, x1, xa, xb = c * n0, c * n1, 0.0, 0.0
    else:
        q = dphi - 0.5 * (dthi + dthj)
        x0, x1, xa, xb = t0 + q * n0, t1 + q * n1, -ai, -aj
    b_ = harmonic.stiffness(eps, dist)[1]
    # d(-fn n)/dl = kn n n - (kn eps/|l|) t t ; d(ft t)/dl = kt t x_l - (ft/|l|) n t
    gt = kn * b_
    ftd = ft / dist
    J[0, 0] = kn * n0 * n0 - gt * t0 * t0 + kt * t0 * x0 - ftd * n0 * t0
    J[0, 1] = kn * n0 * n1 - gt * t0 * t1 + kt * t0 * x1 - ftd * n0 * t1
    J[1, 0] = kn * n1 * n0 - gt * t1 * t0 + kt * t1 * x0 - ftd * n1 * t0
    J[1, 1] = kn * n1 * n1 - gt * t1 * t1 + kt * t1 * x1 - ftd * n1 * t1
    J[0, 2], J[0, 3] = kt * t0 * xa, kt * t0 * xb
    J[1, 2], J[1, 3] = kt * t1 * xa, kt * t1 * xb
    # tau = a ft, a = r - eps/2, d a/dl = n/2
    J[2, 0] = 0.5 * ft * n0 + ai * kt * x0
    J[2, 1] = 0.5 * ft * n1 + ai * kt * x1
    J[3, 0] = 0.5 * ft * n0 + aj * kt * x0
    J[3, 1] = 0.5 * ft * n1 + aj * kt * x1
    J[2, 2], J[2, 3] = ai * kt * xa, ai * kt * xb
    J[3, 2], J[3, 3] = aj * kt * xa, aj * kt * xb
    f0 = -fn * n0 + ft * t0
    f1 = -fn * n1 + ft * t1
    return f0, f1, ai * ft, aj * ft, ai, aj


@njit(cache=True, nogil=True, error_model="numpy")
def jacobian(branch, ci, cj, rsum, radii, F, w, th, Fn, wn, thn, xin, sel, kn, kt, mu, rref,
             volume):  # fmt: skip
    """For the contacts ``sel`` (rows of the list, from :func:`residual`): K = dg/dq as COO
    triplets (rows, cols, values; unknowns ``(w_p0, w_p1, vartheta_p)`` at ``3 p + k``),
    dg/dF (3N, 4), P (2, 2) (38), dP/dq (4, 3N), dP/dF (4, 4) [Pa], and the stick
    stiffness of every particle's rotation (N,) (``sum a^2 kt / r_ref^2``, for the
    free-rotation regularisation of the minimiser)."""
    N = w.shape[0]
    C = len(sel)
    rows = np.empty(36 * C, dtype=np.int64)
    cols = np.empty(36 * C, dtype=np.int64)
    vals = np.empty(36 * C)
    dgdF = np.zeros((3 * N, 4))
    dPdq = np.zeros((4, 3 * N))
    dPdF = np.zeros((4, 4))
    P = np.zeros((2, 2))
    stick = np.zeros(N)
    J = np.empty((4, 4))
    # per contact: generalised-coordinate map of the local variables (l0, l1, th_i, th_j):
    # l = F L + w_j - w_i, theta = vartheta / rref
    idx = np.empty(6, dtype=np.int64)
    G = np.empty((4, 6))  # d(local vars)/d(w_i0, w_i1, vt_i, w_j0, w_j1, vt_j)
    out_rows = np.empty(6, dtype=np.int64)
    D = np.empty((6, 4))  # d g_(rows)/d(local outputs f0, f1, tau_i, tau_j)
    inv = 1.0 / volume
    nz = 0
    for c in range(C):
        r = sel[c]
        a, b = ci[r], cj[r]
        L0, L1 = branch[r, 0], branch[r, 1]
        l0, l1, m0, m1 = _kinematics(L0, L1, a, b, F, w, Fn, wn)
        f0, f1, tau_i, tau_j, ai, aj = _local(
            l0, l1, m0, m1, rsum[r], radii[a], radii[b], th[a] - thn[a], th[b] - thn[b],
            xin[r], kn, kt, mu, J,
        )  # fmt: skip
        stick[a] += ai * ai * kt / (rref * rref)
        stick[b] += aj * aj * kt / (rref * rref)
        P[0, 0] += f0 * L0 * inv
        P[0, 1] += f0 * L1 * inv
        P[1, 0] += f1 * L0 * inv
        P[1, 1] += f1 * L1 * inv
        pair = a != b
        # local variables in the unknowns (i block then j block)
        for x in range(4):
            for y in range(6):
                G[x, y] = 0.0
        if pair:
            G[0, 0], G[1, 1], G[0, 3], G[1, 4] = -1.0, -1.0, 1.0, 1.0
        G[2, 2] = 1.0 / rref
        G[3, 5] = 1.0 / rref
        for k in range(3):
            idx[k] = 3 * a + k
            idx[3 + k] = 3 * b + k
        # g rows: w_i -= f, w_j += f, vt_i -= tau_i / rref, vt_j -= tau_j / rref
        for x in range(6):
            for y in range(4):
                D[x, y] = 0.0
        if pair:
            D[0, 0], D[1, 1], D[3, 0], D[4, 1] = -1.0, -1.0, 1.0, 1.0
        D[2, 2] = -1.0 / rref
        D[5, 3] = -1.0 / rref
        # K block = D J G (6 x 6); self-image contacts: both blocks are the same particle
        for x in range(6):
            for y in range(6):
                v = 0.0
                for p in range(4):
                    dp = D[x, p]
                    if dp != 0.0:
                        for q in range(4):
                            v += dp * J[p, q] * G[q, y]
                rows[nz] = idx[x]
                cols[nz] = idx[y]
                vals[nz] = v
                nz += 1
        # dg/dF and dP/dF, dP/dq: dl/dF_kL = e_k L_L
        for k in range(2):
            for Lc in range(2):
                LL = L0 if Lc == 0 else L1
                col = 2 * k + Lc
                for x in range(6):
                    v = 0.0
                    for p in range(4):
                        v += D[x, p] * J[p, k] * LL
                    dgdF[idx[x], col] += v
                for i in range(2):
                    for B in range(2):
                        LB = L0 if B == 0 else L1
                        dPdF[2 * i + B, col] += J[i, k] * LB * LL * inv
        for i in range(2):
            for B in range(2):
                LB = L0 if B == 0 else L1
                for y in range(6):
                    v = 0.0
                    for q in range(4):
                        v += J[i, q] * G[q, y]
                    dPdq[2 * i + B, idx[y]] += v * LB * inv
    return rows[:nz], cols[:nz], vals[:nz], dgdF, P, dPdq, dPdF, stick
