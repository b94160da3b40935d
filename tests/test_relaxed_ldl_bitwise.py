"""The LDL^T of relaxed/ldl.py gives, bit for bit, what the kernels of b983d49 gave
(tests/ldl_reference.py, scalar inner loops): the assembled upper blocks, L, the pivots,
the unit lower factors of the diagonal blocks and the solves, on K_ww of real RVE states
(held particles, rattlers, shifts) and on random contact sets in d = 2 and 3 (self-image
contacts, held particles, indefinite matrices that stop the factorisation early).  The
faster kernels must not move a Newton iterate by one ulp: the relaxation's iteration
counts and results are compared against stored figures elsewhere."""

import ldl_reference as ref
import numpy as np
import pytest

from coupler.micro.relaxed import ldl
from coupler.micro.relaxed import model as rk
from coupler.micro.relaxed import native as R
from coupler.micro.relaxed import newton as RN
from coupler.rve import default_rve_path, example_rve_path, load_rve

SHEAR = np.array([[0.3, 1.0], [0.0, -0.2]])


def same_bits(a, b):
    """Equal shapes, dtypes and bits (so -0.0 != 0.0 and NaNs compare by payload)."""
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def check(k, i, j, held, pos, kn, mu, rng):
    """``factorise`` and ``Factor.solve`` against the reference; returns positive_definite."""
    f = ldl.factorise(k, i, j, held, pos, kn, mu)
    Ap, Ai, Ax, Lp, Li, Lx, Lk, D, pd = ref.factorise(k, i, j, held, pos, kn, mu)
    assert f.positive_definite == pd
    # (b983d49 left Ai with undefined entries past Ap[-1] where contacts repeat a block)
    assert same_bits(f.upper[0], Ap) and same_bits(f.upper[1][: Ap[-1]], Ai[: Ap[-1]])
    assert same_bits(f.upper[2], Ax)
    assert same_bits(f.Lp, Lp)
    d = k.shape[1]
    if pd:
        for got, want in zip((f.Li, f.Lx, f.Lk, f.D), (Li, Lx, Lk, D), strict=True):
            assert same_bits(got, want)
        n = len(pos) * d
        for shape in (n, (n, d * d), (n, 3)):  # the Newton step, the tangent, any m
            rhs = rng.standard_normal(shape)
            want = ref.solve(Lp, Li, Lx, Lk, D, pos, held, rhs)
            assert same_bits(f.solve(rhs), want)
            assert same_bits(f.solve(rhs.T.copy().T), want)  # not C contiguous
    else:  # defined up to the pivot that stopped it (the rest is never read)
        stop = int(np.argmax(~(D > 0.0)))
        assert same_bits(f.D[: stop + 1], D[: stop + 1])
        assert same_bits(f.Lk[: stop // d], Lk[: stop // d])
    return pd


def real_cases(rve, strain, seed):
    """(k, i, j, held) of K_ww as the minimiser and the tangent pass them: a perturbed,
    sheared state, with rattlers (Gauss-Newton part only) and the pinned particle held."""
    rng = np.random.default_rng(seed)
    N = rve.n_particles
    w = 2e-6 * rng.standard_normal((N, 2))
    F = np.eye(2) + strain * SHEAR
    nb = R.build_neighbours(rve, F, w, 1e-4)
    c = rk.touching(nb, F, w)
    dof, _, _ = RN.system_dofs(c, N)
    rattler = R.find_rattlers(c, N, 2)
    k, row_max = RN._newton_stiffness(
        rve.kn, c.current_branch, c.distance, c.overlap, c.i, c.j, rattler
    )
    yield k, c.i, c.j, dof < 0, 2.0 * rve.kn * row_max
    dof, _, _ = RN.system_dofs(c, N, hold=rattler)
    yield rk.contact_stiffness(rve.kn, c), c.i, c.j, dof < 0, 2.0 * rve.kn * row_max


@pytest.mark.parametrize("which", ["example", "default"])
def test_real_rve_matrices_factorise_and_solve_bitwise_as_before(which):
    rve = load_rve(example_rve_path() if which == "example" else default_rve_path())
    rng = np.random.default_rng(3)
    order = None
    seen = set()
    for strain, seed in ((2e-3, 8), (1e-2, 9)):
        for k, i, j, held, bound in real_cases(rve, strain, seed):
            if order is None:
                order = ldl.particle_order(rve.n_particles, i, j)
            for mu in (0.0, 1e-10 * rve.kn, 1e-2 * bound, bound):
                seen.add(check(k, i, j, held, order, rve.kn, mu, rng))
    assert True in seen  # (the unshifted K of a perturbed state is often indefinite)


def random_contacts(n, d, C, rng, spd=True):
    """C random contacts (some self-images) with symmetric stiffnesses: positive
    semidefinite rank-one plus a small multiple of I when ``spd``, else of any sign."""
    i = rng.integers(0, n, C)
    j = rng.integers(0, n, C)
    j[::9] = i[::9]  # self-images (skipped)
    nrm = rng.standard_normal((C, d))
    k = np.einsum("ca,cb->cab", nrm, nrm) + 0.05 * np.eye(d)
    if not spd:
        k -= 0.8 * rng.random(C)[:, None, None] * np.eye(d)
    return k, i, j


@pytest.mark.parametrize("d", [2, 3])
def test_random_contact_sets_factorise_and_solve_bitwise_as_before(d):
    rng = np.random.default_rng(20 + d)
    seen = set()
    for trial in range(12):
        n = int(rng.integers(2, 120))
        k, i, j = random_contacts(n, d, int(rng.integers(1, 4 * n)), rng, spd=trial % 3 != 2)
        held = rng.random(n) < (0.0 if trial % 4 == 0 else 0.15)
        pos = rng.permutation(n).astype(np.int64)
        for mu in (0.0, 1e-3, 0.5):
            seen.add(check(k, i, j, held, pos, 2.0, mu, rng))
    assert seen == {True, False}  # both kinds met


@pytest.mark.parametrize("d", [2, 3])
def test_a_star_with_its_hub_first_fills_l_completely(d):
    """Every block of L below the diagonal is nonzero: the row patterns outgrow the
    store first allocated for them (4 blocks per upper block) and it grows."""
    rng = np.random.default_rng(7)
    n = 40
    i = np.zeros(n - 1, dtype=np.int64)
    j = np.arange(1, n)
    k = np.einsum("ca,cb->cab", *(2 * [rng.standard_normal((n - 1, d))])) + np.eye(d)
    pos = np.arange(n, dtype=np.int64)
    held = np.zeros(n, dtype=bool)
    assert check(k, i, j, held, pos, 1.0, 1e-3, rng)
    f = ldl.factorise(k, i, j, held, pos, 1.0, 1e-3)
    Ap, Ai = f.upper[:2]
    Lp, Rp, Rj = ldl._row_patterns(Ap, Ai)
    assert Lp[-1] == n * (n - 1) // 2 > 4 * Ap[-1] + n
    assert Rp[-1] == Lp[-1] and np.array_equal(Lp, f.Lp)
    for row in range(n):  # row k of L: every column before it, in increasing order
        assert np.array_equal(Rj[Rp[row] : Rp[row + 1]], np.arange(row))


def test_an_indefinite_matrix_stops_at_the_same_pivot():
    """One strongly negative contact deep in the order stops both at the same pivot."""
    rng = np.random.default_rng(5)
    n, d = 60, 2
    k, i, j = random_contacts(n, d, 200, rng)
    k[100] = -50.0 * np.eye(d)
    pos = np.arange(n, dtype=np.int64)
    held = np.zeros(n, dtype=bool)
    f = ldl.factorise(k, i, j, held, pos, 1.0, 1e-3)
    assert not f.positive_definite
    assert not check(k, i, j, held, pos, 1.0, 1e-3, rng)
