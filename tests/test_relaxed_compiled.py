"""The compiled kernels of the relaxed minimiser against plain numpy references: the block
LDL^T (d = 2 written out, any d), the fused contact model (E, g), the stiffnesses, the
rattler and unknown bookkeeping, the contact-set lookup; and the contact-onset rule of the
line search (a creeping Newton path at contact onset that ended in the iteration limit)."""

import numpy as np
import pytest
from compare import near_touching_offsets, rel

from coupler.errors import InadmissibleState
from coupler.micro.contact import keys as contact_keys
from coupler.micro.relaxed import ldl, minimiser
from coupler.micro.relaxed import model as rk
from coupler.micro.relaxed import native as R
from coupler.micro.relaxed import newton as RN
from coupler.rve import default_rve_path, load_rve

SHEAR = np.array([[0.3, 1.0], [0.0, -0.2]])


@pytest.fixture(scope="module")
def loaded(rve):
    """Contacts of the example RVE at a perturbed, sheared state (some rattlers)."""
    rng = np.random.default_rng(8)
    N = rve.n_particles
    w = 2e-6 * rng.standard_normal((N, 2))
    F = np.eye(2) + 2e-3 * SHEAR
    nb = R.build_neighbours(rve, F, w, 1e-4)
    return nb, F, w


def _random_block_spd(n, d, rng, density=0.08):
    """A random symmetric positive definite block matrix in the block-upper form of
    relaxed_ldl (rows sorted, diagonal block last), and its dense copy."""
    dense = np.zeros((n * d, n * d))
    for p in range(n):
        for q in range(p + 1, n):
            if rng.random() < density:
                b = rng.standard_normal((d, d))
                dense[p * d : (p + 1) * d, q * d : (q + 1) * d] = b
                dense[q * d : (q + 1) * d, p * d : (p + 1) * d] = b.T
    dense += np.diag(np.abs(dense).sum(axis=1) + 1.0)  # diagonally dominant
    Ap, Ai, blocks = [0], [], []
    for q in range(n):
        for p in range(q + 1):
            blk = dense[p * d : (p + 1) * d, q * d : (q + 1) * d]
            if p == q or np.any(blk):
                Ai.append(p)
                blocks.append(blk.copy())
        Ap.append(len(Ai))
    return (np.array(Ap), np.array(Ai), np.ascontiguousarray(blocks)), dense


def _dense_pivots(dense):
    """The pivots of an unpivoted scalar LDL^T (Gaussian elimination) of ``dense``."""
    A = dense.copy()
    piv = np.empty(len(A))
    for c in range(len(A)):
        piv[c] = A[c, c]
        A[c + 1 :, c + 1 :] -= np.outer(A[c + 1 :, c], A[c, c + 1 :]) / A[c, c]
    return piv


@pytest.mark.parametrize("d", [2, 3])
def test_block_ldl_solves_and_gives_the_pivots_of_a_dense_ldl(d):
    rng = np.random.default_rng(d)
    upper, dense = _random_block_spd(40, d, rng)
    Lp, Li, Lx, Lk, piv, ok = ldl._ldl(*upper)
    assert ok
    assert rel(piv, _dense_pivots(dense)) <= 1e-13
    b = rng.standard_normal((len(dense), 3))
    x = b.copy()
    ldl._ldl_solve(Lp, Li, Lx, Lk, piv, x)
    assert rel(x, np.linalg.solve(dense, b)) <= 1e-12
    if d == 2:  # the written-out kernels give the same factor and solve
        out2 = ldl._ldl2(*upper)
        for a, b2 in zip(out2[:5], (Lp, Li, Lx, Lk, piv), strict=True):
            assert np.allclose(a, b2, rtol=1e-13, atol=1e-15)
        x2 = b.copy()
        ldl._ldl_solve2(*out2[:5], x2)
        assert rel(x2, x) <= 1e-13


@pytest.mark.parametrize("d", [2, 3])
def test_block_ldl_stops_at_the_first_pivot_that_is_not_positive(d):
    rng = np.random.default_rng(10 + d)
    upper, dense = _random_block_spd(30, d, rng)
    Ap, Ai, Ax = upper
    Ax = Ax.copy()
    # make the last diagonal entry of block 17 negative enough: indefinite
    t = Ap[18] - 1
    Ax[t, d - 1, d - 1] = -5.0 * np.abs(dense).max() * 30
    for kernel in [ldl._ldl] + ([ldl._ldl2] if d == 2 else []):
        *_, piv, ok = kernel(Ap, Ai, Ax)
        assert not ok
        assert piv[17 * d + d - 1] <= 0.0 and np.all(piv[: 17 * d + d - 1] > 0.0)


def test_nearly_singular_blocks_keep_their_pivots():
    """A floppy particle (one contact: its block nearly singular, lifted by 1e-10 kn) keeps
    the pivots of the scalar factorisation.  A block LDL^T with explicit inverses of the
    diagonal blocks (tried first) lost them: on the default RVE a pivot of 4e-11 of the
    largest came out as -5e-9, and the warm start took K for indefinite."""
    kn = 1e8
    n = np.array([0.6, 0.8])
    k1 = kn * np.outer(n, n)
    dense = np.zeros((4, 4))
    dense[:2, :2] += k1 + 1e-10 * kn * np.eye(2)
    dense[2:, 2:] += k1 + kn * np.eye(2)
    dense[:2, 2:] -= k1
    dense[2:, :2] -= k1
    upper = (
        np.array([0, 1, 3]),
        np.array([0, 0, 1]),
        np.ascontiguousarray([dense[:2, :2], dense[:2, 2:], dense[2:, 2:]]),
    )
    want = _dense_pivots(dense)
    assert want.min() < 1e-9 * want.max()
    for kernel in (ldl._ldl, ldl._ldl2):
        *_, piv, ok = kernel(*upper)
        assert ok
        assert rel(piv, want) <= 1e-6
        assert abs(piv.min() - want.min()) <= 1e-6 * want.min()


def test_contact_model_equals_the_numpy_formulas(rve, loaded):
    nb, F, w = loaded
    N = rve.n_particles
    c, E, g, res = rk.contact_model(rve.kn, nb, F, w, N)
    l = nb.branch @ F.T + (w[nb.j] - w[nb.i])
    dist = np.linalg.norm(l, axis=1)
    eps = nb.radius_sum - dist
    k = np.flatnonzero(eps >= 0.0)
    assert np.array_equal(c.index, k)
    assert np.array_equal(c.i, nb.i[k]) and np.array_equal(c.j, nb.j[k])
    assert np.array_equal(c.image, nb.image[k]) and np.array_equal(c.branch, nb.branch[k])
    assert rel(c.current_branch, l[k]) <= 1e-15 and rel(c.overlap, eps[k]) <= 1e-12
    f = -rve.kn * (eps[k] / dist[k])[:, None] * l[k]
    m = nb.i[k] != nb.j[k]
    g_ref = np.zeros((N, 2))
    np.add.at(g_ref, nb.j[k][m], f[m])
    np.add.at(g_ref, nb.i[k][m], -f[m])
    assert rel(g, g_ref) <= 1e-12
    assert abs(E - 0.5 * rve.kn * np.sum(eps[k] ** 2)) <= 1e-13 * E
    assert res == pytest.approx(np.linalg.norm(g_ref, axis=1).max(), rel=1e-12)
    # a held set keeps its rows whatever the sign of eps
    rows = np.arange(0, len(nb), 3)
    ch, *_ = rk.contact_model(rve.kn, nb, F, w, N, rows)
    assert np.array_equal(ch.index, rows) and rel(ch.overlap, eps[rows]) <= 1e-12
    assert np.any(ch.overlap < 0.0)


def test_contact_model_written_out_for_2d_is_bitwise_the_general_loop(rve, loaded):
    """The d = 2 path of the compiled contact model (rows apart skipped without their
    sqrt) against the general loops: every output, the same bits, for the true set and a
    held one; and with rows within ulps of touching on both sides."""
    nb, F, w = loaded
    rng = np.random.default_rng(4)
    K = 3000
    rsum = rng.uniform(1e-4, 3e-4, K)
    ang = rng.uniform(0.0, 2 * np.pi, K)
    dist = rsum * (1.0 + near_touching_offsets(rng, K))
    near = (
        np.column_stack([dist * np.cos(ang), dist * np.sin(ang)]),
        np.arange(K) % 7,
        7 + np.arange(K) % 11,
        np.zeros((K, 2), dtype=np.int64),
        rsum,
        np.eye(2),
        np.zeros((18, 2)),
    )
    lists = [(nb.branch, nb.i, nb.j, nb.image, nb.radius_sum, F, w), near]
    for branch, i, j, image, rs, F_, w_ in lists:
        args = (branch, i.astype(np.int64), j.astype(np.int64), image, rs, F_, w_)
        N = len(w_)
        for rows, held in [(np.zeros(0, np.int64), False), (np.arange(0, len(i), 3), True)]:
            two = rk._contact_model(*args, rows, held, rve.kn, N)
            general = rk._contact_model(*args, rows, held, rve.kn, N, True)
            assert len(two[0]) > 0
            for a, b in zip(two, general, strict=True):
                assert np.array_equal(a, b)


def test_stiffness_and_assembly_written_out_for_2d_are_bitwise_the_general_loops(rve, loaded):
    """k_c and the block sums of K_ww: the d = 2 paths against the general loops on the
    same contacts, the same bits."""
    nb, F, w = loaded
    c = rk.touching(nb, F, w)
    args = (rve.kn, c.current_branch, c.distance, c.overlap)
    k = rk._contact_stiffness(*args)
    assert np.array_equal(k, rk._contact_stiffness_nd(*args))
    held = np.zeros(rve.n_particles, dtype=bool)
    held[[0, 5]] = True
    pos = np.random.default_rng(2).permutation(rve.n_particles).astype(np.int64)
    i, j = c.i.astype(np.int64), c.j.astype(np.int64)
    Ap, Ai, Ax = ldl._assemble_blocks(k, i, j, held, pos, rve.kn, 0.0)
    bi = np.where(held[i] | (i == j), -1, pos[i])
    bj = np.where(held[j] | (i == j), -1, pos[j])
    X2, Xn = np.zeros(Ax.size), np.zeros(Ax.size)
    ldl._sum_blocks2(X2, k.reshape(-1), bi, bj, Ap, Ai)
    ldl._sum_blocks_nd(Xn, k.reshape(-1), bi, bj, Ap, Ai, 4)
    assert np.array_equal(X2, Xn) and np.any(X2 != 0.0)
    full = X2.reshape(Ax.shape).copy()  # + kn I on the held particles' blocks (mu = 0)
    full[Ap[pos[held] + 1] - 1] += rve.kn * np.eye(2)
    assert np.array_equal(full, Ax)


def test_stiffnesses_equal_the_numpy_formulas(rve, loaded):
    nb, F, w = loaded
    c = rk.touching(nb, F, w)
    n = c.normal
    rs = c.overlap + c.distance
    want = (rs / c.distance)[:, None, None] * np.einsum("ci,ck->cik", n, n)
    want = rve.kn * (want - (c.overlap / c.distance)[:, None, None] * np.eye(2))
    assert rel(rk.contact_stiffness(rve.kn, c), want) <= 1e-14
    rattler = np.zeros(rve.n_particles, dtype=bool)
    rattler[[3, 11, 40]] = True
    k, row_max = RN._newton_stiffness(
        rve.kn, c.current_branch, c.distance, c.overlap, c.i, c.j, rattler
    )
    r = rattler[c.i] | rattler[c.j]
    assert r.any()
    want[r] = rve.kn * np.einsum("ci,ck->cik", n[r], n[r])
    assert rel(k, want) <= 1e-14
    geo = np.where(r | (c.i == c.j), 0.0, c.overlap / c.distance)
    rows = np.bincount(c.i, geo, rve.n_particles) + np.bincount(c.j, geo, rve.n_particles)
    assert row_max == pytest.approx(rows.max(), rel=1e-14)
    # A_w (16), compiled: the einsum of its definition
    kc = rk.contact_stiffness(rve.kn, c)
    A_w = np.einsum("cik,cJ,cL->iJkL", kc, c.branch, c.branch) / rve.volume
    assert rel(rk.tangent_fixed_w(kc, c, rve.volume), A_w) <= 1e-14


def test_rattlers_and_unknowns_follow_their_definitions(rve, loaded):
    nb, F, w = loaded
    c = rk.touching(nb, F, w)
    N, d = rve.n_particles, 2
    # rattlers: fewer than d + 1 bearing contacts to non-rattlers, removed iteratively
    m = c.pair & RN.bearing(c)
    want = np.zeros(N, dtype=bool)
    while True:
        live = ~want[c.i[m]] & ~want[c.j[m]]
        cnt = np.bincount(c.i[m][live], minlength=N) + np.bincount(c.j[m][live], minlength=N)
        new = ~want & (cnt < d + 1)
        if not new.any():
            break
        want |= new
    assert np.array_equal(R.find_rattlers(c, N, d), want)
    # unknowns: particles with a pair contact, minus the held, minus the pinned one (most
    # contacts, lowest index among ties)
    hold = np.zeros(N, dtype=bool)
    hold[::7] = True
    dof, n_dof, pinned = RN.system_dofs(c, N, hold=hold)
    cnt = np.bincount(c.i[c.pair], minlength=N) + np.bincount(c.j[c.pair], minlength=N)
    active = (cnt > 0) & ~hold
    assert pinned == int(np.argmax(np.where(active, cnt, -1)))
    active[pinned] = False
    assert n_dof == active.sum() and np.array_equal(dof[active], np.arange(n_dof))
    assert np.all(dof[~active] == -1)


def test_contact_set_lookup_by_packed_keys_equals_the_row_comparison(rve, loaded):
    nb, F, w = loaded
    rng = np.random.default_rng(2)
    keys = RN.contact_keys(rk.touching(nb, F, w))
    keys = keys[rng.random(len(keys)) < 0.6]
    keys = np.concatenate([keys, [[0, 0, 7, 7]]])  # a key the list does not have
    got = RN._rows_of(nb, keys)
    rows = np.column_stack([nb.i, nb.j, nb.image])
    want = np.flatnonzero([tuple(r) in set(map(tuple, keys.tolist())) for r in rows])
    assert np.array_equal(got, want)
    # an image too large for the packing takes the row comparison
    assert contact_keys.codes(np.array([1]), np.array([2]), np.array([[5000, 0]]), 10) is None


def _bench_increment():
    """The rearranging 1e-4 increment of benchmarks/bench_relaxed.py (direction 3) from the
    committed default RVE converges, with a finite tangent.  While the block LDL^T was
    written, its round-off once made this relaxation creep at 9.6e-8 of the force scale
    (every Newton step raised E, a contact closing under a step of 1e-10 m) to the
    200-iteration limit; that path no longer occurs with the final kernels, so this is a
    guard on the case, not a test of the onset rule (the hand-over test below is)."""
    rve = load_rve(default_rve_path())
    cache = R.NeighbourCache(rve)
    s0 = R.evaluate(rve, np.eye(2), R.initial_state(rve), tangent=False, neighbours=cache)
    Fn = np.eye(2) + 1e-3 * np.array([[-0.2, 1.0], [0.0, -0.2]])
    com = R.evaluate(rve, Fn, s0.state, tangent=False, neighbours=cache)
    rng = np.random.default_rng(12)
    D = rng.standard_normal((4, 2, 2))
    D = D / np.linalg.norm(D, axis=(1, 2))[:, None, None]
    r = R.evaluate(rve, Fn + 1e-4 * D[3], com.state, neighbours=cache)
    assert r.relaxation.residual <= 1e-12 or r.relaxation.residual * r.relaxation.force_scale <= (
        RN.stall_floor(rve.kn, cache.list, r.relaxation.contacts, rve.n_particles)
    )
    assert r.relaxation.iterations < 60
    assert np.all(np.isfinite(r.tangent))
    return rve, cache, Fn + 1e-4 * D[3], com.state, r


def test_the_rearranging_bench_increment_converges_with_the_block_ldl():
    _bench_increment()


def test_one_indefinite_held_model_keeps_the_warm_start(monkeypatch):
    """The bench's fourth direction at 1e-4 meets one indefinite held model (its second
    held set): with ``WARM_INDEFINITE`` = 1 the warm start goes on and converges without
    FIRE; leaving at the first shift (0, the rule before) took the usual path and about
    2000 FIRE steps to the same minimum."""
    rve, cache, F, state, warm = _bench_increment()
    assert warm.relaxation.warm_start and warm.relaxation.fire_steps == 0
    assert warm.relaxation.iterations <= 12
    monkeypatch.setattr(minimiser, "WARM_INDEFINITE", 0)
    cold = R.evaluate(rve, F, state, neighbours=cache)
    assert not cold.relaxation.warm_start and cold.relaxation.fire_steps > 0
    scale = np.abs(warm.first_piola).max()
    assert np.abs(cold.first_piola - warm.first_piola).max() <= 1e-9 * scale
    assert np.abs(cold.tangent - warm.tangent).max() <= 1e-9 * np.abs(warm.tangent).max()

    def bearing_keys(c):  # contacts at eps ~ 0 within round-off may differ, and rattlers' w
        return set(map(tuple, RN.contact_keys(c)[RN.bearing(c)].tolist()))

    assert bearing_keys(cold.relaxation.contacts) == bearing_keys(warm.relaxation.contacts)


def test_a_line_search_at_contact_onset_hands_over_to_the_held_set(rve, monkeypatch):
    """Where the line search reports contact onset (``_Onset``, near convergence), the
    Newton step becomes
    active-set iterations on the held set, and the relaxation ends at the minimum the
    usual path reaches; where those fail, the short step is taken after all."""
    F = np.eye(2) + 2e-3 * SHEAR
    s0 = R.evaluate(rve, np.eye(2), R.initial_state(rve), tangent=False)
    state = R.MicroState(fluctuation=s0.state["fluctuation"], rattler=s0.state["rattler"])
    plain = R.evaluate(rve, F, state)
    real = RN._line_search
    calls = {"onset": 0}

    def once(*args, onset=False, **kw):
        model, scale = args[6], args[8]
        if onset and calls["onset"] == 0 and model.res <= RN.ONSET_RESIDUAL * scale:
            calls["onset"] += 1
            raise RN._Onset
        return real(*args, onset=onset, **kw)

    monkeypatch.setattr(RN, "_line_search", once)
    held = R.evaluate(rve, F, state)
    assert calls["onset"] == 1 and held.relaxation.onset_iterations > 0
    assert rel(held.first_piola, plain.first_piola) <= 1e-9
    assert rel(held.tangent, plain.tangent) <= 1e-7

    def no_active_set(*args, **kw):
        raise RN.InadmissibleState("cycling")

    calls["onset"] = 0
    monkeypatch.setattr(RN, "_active_set", no_active_set)
    short = R.evaluate(rve, F, state)
    assert calls["onset"] == 1 and short.relaxation.onset_iterations == 0
    assert rel(short.first_piola, plain.first_piola) <= 1e-9


@pytest.mark.parametrize("d", [2, 3])
def test_max_distance_gives_the_bits_of_the_numpy_norm(d):
    """The list's coverage check and the line search's step bound use the compiled
    ``max_distance``: bitwise ``np.linalg.norm(a - b, axis=1).max()``."""
    from coupler.micro.geometry.neighbours import max_distance

    rng = np.random.default_rng(3)
    a, b = rng.standard_normal((2, 50, d)) * 1e-6
    assert max_distance(a, b) == np.linalg.norm(a - b, axis=1).max()
    assert max_distance(a[:0], b[:0]) == 0.0


def test_compiled_newton_direction_gives_the_bits_of_the_general_path(rve, loaded, monkeypatch):
    """``newton_direction`` for d = 2 is one compiled call (``_newton_direction2``): the same
    p and shift, bitwise, as the general path, unshifted, with rattlers, shifted where K is
    indefinite, and the same one-line failure where no shift up to the bound helps."""
    nb, F, w = loaded
    N = rve.n_particles
    model = RN._Model(rve.kn, nb, F, w, N)
    order = ldl.particle_order(N, model.c.i, model.c.j)
    rattler = np.zeros(N, dtype=bool)
    rattler[[3, 11, 40]] = True
    for ratt in (None, rattler):
        for mu0 in (0.0, 1e-3 * rve.kn):
            got = RN.newton_direction(model, N, 2, mu0, ratt, order)
            want = RN._newton_direction(
                model, N, 2, mu0, np.zeros(N, dtype=bool) if ratt is None else ratt, order
            )
            assert got[1] == want[1] and np.array_equal(got[0], want[0])
    # a compressed state far from equilibrium: K indefinite, a shift is needed
    kick = 0.02 * nb.gap * np.sin(np.arange(2 * N)).reshape(N, 2)
    squeezed = RN._Model(rve.kn, nb, 0.97 * F, w + kick, N)
    got = RN.newton_direction(squeezed, N, 2, 0.0, None, order)
    want = RN._newton_direction(squeezed, N, 2, 0.0, np.zeros(N, dtype=bool), order)
    assert got[1] > 1e-9 * rve.kn  # shifted
    assert got[1] == want[1] and np.array_equal(got[0], want[0])
    monkeypatch.setattr(ldl, "PIVOT_FLOOR", 2.0)  # no factorisation counts as definite
    with pytest.raises(InadmissibleState, match="not positive definite even at the bound"):
        RN.newton_direction(model, N, 2, 0.0, None, order)
