"""The native relaxed RVE against docs/theory.md §7 (12)-(16): derivatives, closed cases, bounds,
objectivity, purity, convergence at contact onset."""

import numpy as np
import pytest
from compare import near_touching_offsets, rel

from coupler.errors import InadmissibleState
from coupler.micro.affine.native import NativeEngine
from coupler.micro.relaxed import ldl
from coupler.micro.relaxed import model as rk
from coupler.micro.relaxed import native as R
from coupler.micro.relaxed.newton import relax
from coupler.micro.state.store import MicroState, StateStore
from coupler.rve import RVE, default_rve_path, example_rve_path, load_rve
from coupler.tensors import rotate_first_piola, rotate_tangent

SHEAR = np.array([[0.3, 1.0], [0.0, -0.2]])


def rotation(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


@pytest.fixture(scope="module")
def start(rve):
    """The example RVE relaxed at F = I from its file positions."""
    return R.evaluate(rve, np.eye(2), R.initial_state(rve))


# ---------------------------------------------------------------- kernels


def _energy(rve, nb, F, w):
    return rk.energy(rve.kn, rk.touching(nb, F, w))


def test_gradient_hessian_and_mixed_block_match_finite_differences(rve):
    rng = np.random.default_rng(3)
    N = rve.n_particles
    w = 2e-6 * rng.standard_normal((N, 2))
    F = np.eye(2) + 2e-3 * SHEAR
    nb = R.build_neighbours(rve, F, w, 1e-4)
    c = rk.touching(nb, F, w)
    g = rk.gradient(rve.kn, c, N)
    k = rk.contact_stiffness(rve.kn, c)
    dof = np.arange(N)
    # K_ww as the minimiser factorises it (relaxed_ldl: no particle held, no shift)
    K = ldl.factorise(k, c.i, c.j, np.zeros(N, bool), R.NeighbourCache(rve).order, rve.kn)
    K = K.matrix().toarray()
    B = rk.mixed_b(k, c, dof, N)
    h = 1e-10
    for p, a in [(0, 0), (5, 1), (33, 0), (69, 1)]:
        wp, wm = w.copy(), w.copy()
        wp[p, a] += h
        wm[p, a] -= h
        fd = (_energy(rve, nb, F, wp) - _energy(rve, nb, F, wm)) / (2 * h)
        assert abs(fd - g[p, a]) <= 1e-6 * np.abs(g).max()
        gfd = (
            rk.gradient(rve.kn, rk.touching(nb, F, wp), N)
            - rk.gradient(rve.kn, rk.touching(nb, F, wm), N)
        ) / (2 * h)
        assert rel(K[:, 2 * p + a], gfd.ravel()) <= 1e-6
    hF = 1e-8
    for kk in range(2):
        for L in range(2):
            dF = np.zeros((2, 2))
            dF[kk, L] = hF
            gp = rk.gradient(rve.kn, rk.touching(nb, F + dF, w), N)
            gm = rk.gradient(rve.kn, rk.touching(nb, F - dF, w), N)
            assert rel(B[:, 2 * kk + L], ((gp - gm) / (2 * hF)).ravel()) <= 1e-6


def test_stress_and_fixed_w_tangent_are_derivatives_in_F(rve):
    rng = np.random.default_rng(4)
    w = 2e-6 * rng.standard_normal((rve.n_particles, 2))
    F = np.eye(2) + 2e-3 * SHEAR
    nb = R.build_neighbours(rve, F, w, 1e-4)
    c = rk.touching(nb, F, w)
    P = rk.first_piola(rve.kn, c, rve.volume)
    A = rk.tangent_fixed_w(rk.contact_stiffness(rve.kn, c), c, rve.volume)
    h = 1e-8
    for kk in range(2):
        for L in range(2):
            dF = np.zeros((2, 2))
            dF[kk, L] = h
            cp, cm = rk.touching(nb, F + dF, w), rk.touching(nb, F - dF, w)
            fdW = (rk.energy(rve.kn, cp) - rk.energy(rve.kn, cm)) / (2 * h * rve.volume)
            assert abs(fdW - P[kk, L]) <= 1e-6 * np.abs(P).max()
            fdP = (
                rk.first_piola(rve.kn, cp, rve.volume) - rk.first_piola(rve.kn, cm, rve.volume)
            ) / (2 * h)
            assert rel(A[:, :, kk, L], fdP) <= 1e-6


def test_neighbour_list_is_complete_where_it_says_it_covers(rve):
    rng = np.random.default_rng(5)
    w = 1e-5 * rng.standard_normal((rve.n_particles, 2))
    F = np.eye(2) + 1e-2 * SHEAR
    nb = R.build_neighbours(rve, F, w, 2e-4)
    full = R.build_neighbours(rve, F, w, 5e-3)  # a much wider list
    for _ in range(5):
        F2 = F + 1e-3 * rng.standard_normal((2, 2))
        w2 = w + 2e-5 * rng.standard_normal(w.shape)
        if not nb.covers(F2, w2):
            continue
        a, b = rk.touching(nb, F2, w2), rk.touching(full, F2, w2)
        got = {(int(i), int(j), tuple(n)) for i, j, n in zip(a.i, a.j, a.image, strict=True)}
        want = {(int(i), int(j), tuple(n)) for i, j, n in zip(b.i, b.j, b.image, strict=True)}
        assert got == want
    assert not nb.covers(F + 0.5 * SHEAR, w)


# ---------------------------------------------------------------- state


def test_state_is_immutable_and_store_commits_and_discards():
    s = MicroState(fluctuation=np.zeros((3, 2)), rattler=np.zeros(3, bool))
    with pytest.raises(ValueError):
        s["fluctuation"][0, 0] = 1.0
    t = s.replace(fluctuation=np.ones((3, 2)))
    assert s["fluctuation"].sum() == 0.0 and t["fluctuation"].sum() == 6.0
    assert s.copy().identical(s) and not t.identical(s)
    store = StateStore(s)
    store.set_trial(1, t)
    assert store.committed(1) is s
    store.discard()
    assert store.trial(1) is None and store.committed(1) is s
    store.set_trial(1, t)
    assert store.commit() == 1
    assert store.committed(1) is t and store.committed(0) is s


# ---------------------------------------------------------------- relaxed response


def test_evaluation_is_pure_in_F_and_committed_state(rve, start):
    F = np.eye(2) + 3e-3 * SHEAR
    w_before = start.state["fluctuation"].tobytes()
    a = R.evaluate(rve, F, start.state)
    cache = R.NeighbourCache(rve)
    R.evaluate(rve, np.eye(2) + 8e-3 * SHEAR, start.state, neighbours=cache)  # other history
    b = R.evaluate(rve, F, start.state, neighbours=cache)
    assert start.state["fluctuation"].tobytes() == w_before
    assert a.energy == b.energy
    assert a.first_piola.tobytes() == b.first_piola.tobytes()
    assert a.tangent.tobytes() == b.tangent.tobytes()
    assert a.state.identical(b.state)


def test_relaxed_tangent_matches_central_differences_of_relaxed_stress(rve, start):
    F = np.eye(2) + 2e-3 * SHEAR
    base = R.evaluate(rve, F, start.state)
    h = 1e-7
    for kk in range(2):
        for L in range(2):
            dF = np.zeros((2, 2))
            dF[kk, L] = h
            Pp = R.evaluate(rve, F + dF, base.state, tangent=False).first_piola
            Pm = R.evaluate(rve, F - dF, base.state, tangent=False).first_piola
            assert rel(base.tangent[:, :, kk, L], (Pp - Pm) / (2 * h)) <= 1e-6


def test_relaxation_lowers_energy_and_softens_the_tangent(rve, start):
    F = np.eye(2) + 5e-3 * SHEAR
    res = R.evaluate(rve, F, start.state)
    nb = R.build_neighbours(rve, F, start.state["fluctuation"], 1e-4)
    E0 = _energy(rve, nb, F, np.asarray(start.state["fluctuation"]))
    assert res.energy <= E0 / rve.volume
    D = (res.tangent_fixed_w - res.tangent).reshape(4, 4)
    assert np.max(np.abs(D - D.T)) <= 1e-9 * np.abs(res.tangent_fixed_w).max()
    assert np.linalg.eigvalsh(0.5 * (D + D.T)).min() >= -1e-9 * np.abs(D).max()
    # the shear stiffness drops markedly (issue 12: 0.14 of the affine value)
    assert res.tangent[0, 1, 0, 1] < 0.8 * res.tangent_fixed_w[0, 1, 0, 1]


def test_relaxed_response_is_objective(rve, start):
    F = np.eye(2) + 3e-3 * SHEAR
    Q = rotation(0.7)
    a = R.evaluate(rve, F, start.state)
    rotated = start.state.replace(fluctuation=start.state["fluctuation"] @ Q.T)
    b = R.evaluate(rve, Q @ F, rotated)
    assert rel(b.first_piola, rotate_first_piola(Q, a.first_piola)) <= 1e-9
    assert rel(b.tangent, rotate_tangent(Q, a.tangent)) <= 1e-8
    assert abs(b.energy - a.energy) <= 1e-10 * a.energy


def _triangular_supercell(m, spacing, radius, kn=1e5):
    a1, a2 = np.array([spacing, 0.0]), np.array([0.5 * spacing, 0.5 * np.sqrt(3) * spacing])
    X = np.array([p * a1 + q * a2 for p in range(m) for q in range(m)]) + 0.01 * spacing
    H = np.column_stack([m * a1, m * a2])
    frac = np.linalg.solve(H, X.T).T % 1.0
    return RVE(frac @ H.T, np.full(m * m, radius), H, kn)


def test_bravais_lattice_relaxes_to_the_affine_answer():
    rve = _triangular_supercell(3, 1.0, 0.505)
    F = np.array([[0.99, 0.004], [0.0, 0.995]])
    got = R.evaluate(rve, F, R.initial_state(rve))
    want = NativeEngine(rve).evaluate(F)
    assert got.contacts == want.contacts[0] == 27
    assert np.allclose(got.state["fluctuation"], 0.0, atol=1e-14)
    assert abs(got.energy - want.energy[0]) <= 1e-13 * want.energy[0]
    assert rel(got.first_piola, want.first_piola[0]) <= 1e-13
    assert rel(got.tangent, want.tangent[0]) <= 1e-12


def test_packing_below_jamming_relaxes_to_zero_stress():
    rng = np.random.default_rng(7)
    n = 40
    H = np.eye(2) * 10.0
    X = rng.uniform(0, 10.0, (n, 2))
    rve = RVE(X, rng.uniform(0.4, 0.6, n), H, 1e5)  # packing fraction ~0.3 with overlaps
    F = np.eye(2)
    w0 = R.initial_state(rve)
    affine = NativeEngine(rve).evaluate(F)
    assert affine.energy[0] > 0.0
    res = R.evaluate(rve, F, w0)
    assert res.energy <= 1e-20 * affine.energy[0]
    assert np.abs(res.first_piola).max() <= 1e-10 * np.abs(affine.first_piola).max()


def test_three_dimensional_relaxation_and_tangent():
    rng = np.random.default_rng(11)
    m, a = 2, 1.0  # FCC, 2x2x2 cubic cells, 32 spheres, radii perturbed and overlapping
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    X = np.array([(b + np.array(c)) * a for c in np.ndindex(m, m, m) for b in basis])
    X = (X + 0.02 * rng.standard_normal(X.shape)) % (m * a)
    r = (0.3536 + 0.01) * (1.0 + 0.03 * rng.standard_normal(len(X)))
    rve = RVE(X, r, np.eye(3) * m * a, 1e5)
    start = R.evaluate(rve, np.eye(3), R.initial_state(rve))
    assert start.relaxation.residual <= 1e-12
    F = np.eye(3) + 1e-3 * np.array([[0.2, 1.0, 0.0], [0.0, -0.1, 0.3], [0.1, 0.0, 0.0]])
    base = R.evaluate(rve, F, start.state)
    h = 1e-7
    for kk, L in [(0, 1), (2, 2), (1, 0)]:
        dF = np.zeros((3, 3))
        dF[kk, L] = h
        Pp = R.evaluate(rve, F + dF, base.state, tangent=False).first_piola
        Pm = R.evaluate(rve, F - dF, base.state, tangent=False).first_piola
        assert rel(base.tangent[:, :, kk, L], (Pp - Pm) / (2 * h)) <= 1e-6


@pytest.mark.parametrize("strain", [1e-5, 1e-6, 1e-7])
def test_converges_at_contact_onset_on_the_default_rve(strain):
    rve = load_rve(default_rve_path())
    start = R.evaluate(rve, np.eye(2), R.initial_state(rve), tangent=False)
    res = R.evaluate(rve, np.eye(2) + strain * SHEAR, start.state)
    assert res.relaxation.residual <= 1e-12
    assert np.all(np.isfinite(res.tangent))


def test_non_convergence_is_an_inadmissible_state_that_says_why(rve, start):
    F = np.eye(2) + 1e-2 * SHEAR
    cache = R.NeighbourCache(rve)
    with pytest.raises(InadmissibleState, match="did not converge in 1 Newton"):
        relax(rve.kn, cache, F, np.asarray(start.state["fluctuation"]), max_iterations=1)


def test_engine_commits_per_gauss_point(rve, start):
    eng = R.RelaxedNativeEngine(rve)
    F = np.stack([np.eye(2) + 1e-3 * SHEAR, np.eye(2) - 1e-3 * SHEAR])
    r1 = eng.evaluate(F)
    builds = eng.neighbour_builds
    again = eng.evaluate(F)  # trials start from the committed state: same answer
    assert r1.first_piola.tobytes() == again.first_piola.tobytes()
    assert eng.neighbour_builds == builds  # each Gauss point keeps its own list
    assert eng.commit() == 2
    one = R.evaluate(rve, F[1], eng.store.committed(1))
    assert rel(one.first_piola, r1.first_piola[1]) <= 1e-12
    assert eng.store.committed(0).identical(eng.store.trial(0) or eng.store.committed(0))


# ---------------------------------------------------------------- engine factory and CLI


def test_make_engine_kinematics(rve):
    from coupler.errors import InputError
    from coupler.micro import make_engine

    assert isinstance(make_engine("native", rve), NativeEngine)
    assert isinstance(make_engine("native", rve, kinematics="relaxed"), R.RelaxedNativeEngine)
    from coupler.micro.registry import lookup  # the LAMMPS one: tests/test_lammps_relaxed.py

    assert lookup("lammps", "relaxed").target.endswith(":RelaxedLammpsEngine")
    with pytest.raises(InputError, match="unknown kinematics"):
        make_engine("native", rve, kinematics="taylor")


def test_rve_eval_relaxed_prints_the_relaxed_response_and_its_iterations(capsys, rve, start):
    import json

    from workflows.cli import main

    F = np.eye(2) + 1e-3 * SHEAR
    arg = "--F=" + ",".join(repr(v) for v in F.ravel().tolist())
    assert main(["rve", "eval", str(example_rve_path()), arg]) == 0
    affine = json.loads(capsys.readouterr().out)
    assert "kinematics" not in affine and "relaxation" not in affine
    assert main(["rve", "eval", str(example_rve_path()), arg, "--kinematics", "relaxed"]) == 0
    out = json.loads(capsys.readouterr().out)
    want = R.evaluate(rve, F, start.state)
    assert out["kinematics"] == "relaxed"
    assert np.array_equal(np.array(out["P"]), want.first_piola)
    assert np.array_equal(np.array(out["A"]), want.tangent)
    assert out["relaxation"] == {
        "iterations": want.iterations,
        "rattlers": want.rattlers,
        "start_iterations": start.iterations,
        "start_rattlers": start.rattlers,
    }


# ---------------------------------------------------------------- rearranging increments


def test_fire_kernel_matches_the_numpy_kernels(rve):
    from coupler.micro.relaxed.fire import energy_gradient

    rng = np.random.default_rng(9)
    w = 3e-6 * rng.standard_normal((rve.n_particles, 2))
    F = np.eye(2) + 4e-3 * SHEAR
    nb = R.build_neighbours(rve, F, w, 1e-4)
    g = np.zeros_like(w)
    E = energy_gradient(nb.branch, nb.i, nb.j, nb.radius_sum, F, w, g)
    c = rk.touching(nb, F, w)
    assert abs(rve.kn * E - rk.energy(rve.kn, c)) <= 1e-12 * rk.energy(rve.kn, c)
    want = rk.gradient(rve.kn, c, rve.n_particles)
    assert rel(rve.kn * g, want) <= 1e-12


def test_fire_kernels_written_out_for_2d_are_bitwise_the_general_loops(rve):
    """The d = 2 FIRE kernels (relaxed/fire.py) against the general loops on the same
    input: E, g, the step's powers and the update, the same bits; with rows placed within
    ulps of touching on both sides (the sqrt the 2D kernel skips is on rows apart only)."""
    from coupler.micro.relaxed import fire as RF

    rng = np.random.default_rng(9)
    w = 3e-6 * rng.standard_normal((rve.n_particles, 2))
    F = np.eye(2) + 4e-3 * SHEAR
    nb = R.build_neighbours(rve, F, w, 1e-4)
    cases = [(nb.branch, nb.i, nb.j, nb.radius_sum, F, w)]
    K = 4000  # rows at |l| = (r_i + r_j)(1 + k eps), k in -40..40
    rsum = rng.uniform(1e-4, 3e-4, K)
    ang = rng.uniform(0.0, 2 * np.pi, K)
    dist = rsum * (1.0 + near_touching_offsets(rng, K))
    branch = np.column_stack([dist * np.cos(ang), dist * np.sin(ang)])
    i, j = np.arange(K) % 7, 7 + np.arange(K) % 11
    cases.append((branch, i, j, rsum, np.eye(2), np.zeros((18, 2))))
    for branch, i, j, rsum, F, w in cases:
        g2, gn = np.empty_like(w), np.empty_like(w)
        E2 = RF._energy_gradient2(branch, i, j, rsum, F, w, g2)
        En = RF._energy_gradient_nd(branch, i, j, rsum, F, w, gn)
        assert E2 == En and E2 > 0.0
        assert np.array_equal(g2, gn)
    v = rng.standard_normal(w.shape)
    g = rng.standard_normal(w.shape)
    assert RF._powers(g, v) == RF._powers_nd(g, v)
    w_b = w + 1e-7 * rng.standard_normal(w.shape)
    wa, va, wb, vb = w.copy(), v.copy(), w.copy(), v.copy()
    assert RF._move(wa, va, g, w_b, 0.3) == RF._move_nd(wb, vb, g, w_b, 0.3)
    assert np.array_equal(wa, wb) and np.array_equal(va, vb)


def test_rearranging_increment_converges_through_fire_with_a_consistent_tangent(rve, start):
    F = np.eye(2) + 2e-2 * SHEAR  # Newton alone does not get there in 10 iterations
    res = R.evaluate(rve, F, start.state)
    assert res.relaxation.fire_steps > 0
    assert res.relaxation.residual <= 1e-12
    h = 1e-7
    for kk, L in [(0, 1), (1, 1)]:
        dF = np.zeros((2, 2))
        dF[kk, L] = h
        Pp = R.evaluate(rve, F + dF, res.state, tangent=False).first_piola
        Pm = R.evaluate(rve, F - dF, res.state, tangent=False).first_piola
        assert rel(res.tangent[:, :, kk, L], (Pp - Pm) / (2 * h)) <= 1e-6


def test_rearranging_increment_on_the_default_rve_converges():
    """Default RVE, shear 1e-2 from the F = I state: 200 Newton iterations did not get
    there before FIRE; with a too strict test of what E resolves it stalled at 8e-8."""
    rve = load_rve(default_rve_path())
    start = R.evaluate(rve, np.eye(2), R.initial_state(rve), tangent=False)
    res = R.evaluate(rve, np.eye(2) + 1e-2 * SHEAR, start.state)
    assert res.relaxation.residual <= 1e-12
    assert res.relaxation.fire_steps > 0
    assert res.energy < start.energy * 10


def test_active_set_iterations_reach_the_same_minimum(rve, start):
    """The contact-onset path (contact set held, then updated) from a perturbed minimum."""
    from coupler.micro.relaxed import newton as RN

    F = np.eye(2) + 3e-3 * SHEAR
    ref = R.evaluate(rve, F, start.state, tangent=False)
    cache = R.NeighbourCache(rve)
    rng = np.random.default_rng(2)
    w = np.asarray(ref.state["fluctuation"]) + 1e-9 * rng.standard_normal((rve.n_particles, 2))
    nb = cache(F, w)
    model = RN._Model(rve.kn, nb, F, w, rve.n_particles)
    scale = ref.relaxation.force_scale
    assert model.res > 1e-6 * scale
    rat = lambda c: R.find_rattlers(c, rve.n_particles, 2)  # noqa: E731
    w2, model2, _, used = RN._active_set(
        rve.kn, cache, nb, F, w, model, rve.n_particles, 2, 1e-12 * scale, scale, rat, 20
    )
    assert 0 < used <= 20 and model2.res <= 1e-12 * scale
    w2 = w2 - w2.mean(axis=0)
    assert np.abs(w2 - ref.state["fluctuation"]).max() <= 1e-12


def test_a_state_of_another_rve_is_an_input_error(rve):
    from coupler.errors import InputError

    bad = MicroState(fluctuation=np.zeros((5, 2)), rattler=np.zeros(5, bool))
    with pytest.raises(InputError, match=r"fluctuation must be a finite \(70, 2\) array"):
        R.evaluate(rve, np.eye(2), bad)
    nan = R.initial_state(rve).replace(fluctuation=np.full((70, 2), np.nan))
    with pytest.raises(InputError, match="finite"):
        R.evaluate(rve, np.eye(2), nan)


def test_particle_on_the_lower_cell_face_keeps_its_contacts_under_a_negative_round_off_w():
    """floor(-1e-21 / H) = -1 wraps to frac 1.0, which was reset to 0 without moving the
    image shift by one cell: contacts across that face got the wrong image and were lost
    (a 4 x 4 triangular lattice, a Bravais lattice, relaxed under 0.99 I to 0.82 of the
    affine energy with 42 of its 48 contacts and a false rattler)."""
    from coupler.micro.geometry.neighbours import build_neighbours
    from coupler.validation.extremes import touching_lattice

    lattice = touching_lattice()  # particles 0 and 8 sit on the face x = 0
    F = 0.99 * np.eye(2)
    w = np.zeros((lattice.n_particles, 2))
    w[8, 0] = -1e-21
    nb = build_neighbours(lattice, F, w, 1e-4)
    assert len(rk.touching(nb, F, w)) == 48
    start = R.evaluate(lattice, np.eye(2), R.initial_state(lattice), tangent=False)
    got = R.evaluate(lattice, F, start.state)
    want = NativeEngine(lattice).evaluate(F)
    assert got.contacts == 48 and got.rattlers == 0
    assert abs(got.energy - want.energy[0]) <= 1e-12 * want.energy[0]
    assert rel(got.first_piola, want.first_piola[0]) <= 1e-12


def test_negative_curvature_direction_with_a_pinned_particle():
    """A compressed periodic chain buckles: K_ww has a negative eigenvalue.  The curvature
    v.K v was taken with v over all particles against K over the unknowns (one particle
    pinned): a ValueError traceback (found by the relaxed battery on the lattice rows)."""
    from coupler.micro.geometry.neighbours import build_neighbours
    from coupler.micro.relaxed.newton import negative_curvature

    n, a = 4, 1e-3
    X = np.array([[(i + 0.5) * a, 0.5 * a] for i in range(n)])
    chain = RVE(X, np.full(n, 0.5 * a), np.diag([n * a, 10 * a]), 1e5)
    F = np.diag([0.9, 1.0])
    w = np.zeros((n, 2))
    w[:, 1] = 1e-9 * np.array([1.0, -1.0, 1.0, -1.0])  # off the symmetric line
    c = rk.touching(build_neighbours(chain, F, w, 1e-4), F, w)
    assert len(c) == n
    nc, factor = negative_curvature(chain.kn, c, n, 2, np.zeros(n, dtype=bool))
    assert factor is None
    v, lam = nc
    assert lam < 0.0
    assert abs(np.linalg.norm(v) - 1.0) <= 1e-12


# ---------------------------------------------------------------- LDL^T and warm start


def _dense_k(k, c, N, held):
    dense = np.zeros((N, 2, N, 2))
    for kc, i, j in zip(k, c.i, c.j, strict=True):
        if i == j:
            continue
        if not held[i]:
            dense[i, :, i] += kc
        if not held[j]:
            dense[j, :, j] += kc
        if not (held[i] or held[j]):
            dense[i, :, j] -= kc
            dense[j, :, i] -= kc
    return dense.reshape(2 * N, 2 * N)


def test_ldl_solves_and_gives_the_inertia_of_k_ww(rve):
    """relaxed_ldl: the fill-reducing LDL^T solves K_ww (held particles decoupled, kn I) like
    a dense solve, and its pivots say positive definite exactly when the eigenvalues do."""
    from coupler.micro.relaxed import ldl

    rng = np.random.default_rng(8)
    N = rve.n_particles
    w = 2e-6 * rng.standard_normal((N, 2))
    F = np.eye(2) + 2e-3 * SHEAR
    nb = R.build_neighbours(rve, F, w, 1e-4)
    c = rk.touching(nb, F, w)
    k = rk.contact_stiffness(rve.kn, c)
    held = np.zeros(N, dtype=bool)
    held[[0, 17]] = True
    order = R.NeighbourCache(rve).order
    assert sorted(order) == list(range(N))
    dense = _dense_k(k, c, N, held)
    free = ~np.repeat(held, 2)
    lam = np.linalg.eigvalsh(dense[free][:, free])
    for mu in (0.0, 1e-10 * rve.kn, 2.0 * abs(lam.min()) + 1e-6 * rve.kn):
        f = ldl.factorise(k, c.i, c.j, held, order, rve.kn, mu)
        assert f.positive_definite == bool(lam.min() + mu > 1e-12 * lam.max())
        if not f.positive_definite:
            continue
        want = dense + np.diag(np.where(free, mu, rve.kn))
        assert rel(f.matrix().toarray(), want) <= 1e-15
        b = rng.standard_normal((2 * N, 3))
        b[~free] = 0.0
        x = f.solve(b)
        assert np.all(x[~free] == 0.0)
        assert rel(x, np.linalg.solve(want, b)) <= 1e-9


def test_warm_start_from_the_committed_contact_set_reaches_the_same_minimum(rve, start):
    """The committed state carries its contact set; holding it first (the warm start) ends
    at the minimum the usual path reaches from the same w_n, with the same P and A."""
    F = np.eye(2) + 3e-3 * SHEAR
    assert "contacts" in start.state
    warm = R.evaluate(rve, F, start.state)
    plain = R.evaluate(
        rve, F, R.MicroState(fluctuation=start.state["fluctuation"], rattler=start.state["rattler"])
    )
    assert warm.relaxation.warm_start and warm.relaxation.warm_iterations > 0
    assert not plain.relaxation.warm_start and plain.relaxation.warm_iterations == 0
    assert abs(warm.energy - plain.energy) <= 1e-12 * plain.energy
    assert rel(warm.first_piola, plain.first_piola) <= 1e-9
    assert rel(warm.tangent, plain.tangent) <= 1e-7
    assert np.array_equal(warm.state["contacts"], plain.state["contacts"])


@pytest.fixture(scope="module")
def default_committed():
    """The default RVE's state committed at F_n = I + 1e-3 S (as benchmarks/bench_relaxed.py)."""
    rve = load_rve(default_rve_path())
    cache = R.NeighbourCache(rve)
    s0 = R.evaluate(rve, np.eye(2), R.initial_state(rve), tangent=False, neighbours=cache)
    Fn = np.eye(2) + 1e-3 * np.array([[-0.2, 1.0], [0.0, -0.2]])
    return rve, cache, Fn, R.evaluate(rve, Fn, s0.state, tangent=False, neighbours=cache)


@pytest.mark.parametrize("strain", [1e-4, 1e-5, 1e-6])
def test_converges_at_contact_onset_from_a_committed_state(default_committed, strain):
    """Increments from a committed, loaded state of the 700-disc default RVE (a strain of
    1e-5 opens and closes contacts): converged to the tolerance, a strict minimum, a tangent
    that is the central difference of relaxed P along the increment's direction (with the
    rattlers held fixed in the condensation it was 0.3-0.9 % off here)."""
    rve, cache, Fn, committed = default_committed
    D = np.array([[0.6, -0.3], [0.5, 0.55]])
    F = Fn + strain * D
    res = R.evaluate(rve, F, committed.state, neighbours=cache)
    assert res.relaxation.residual <= 1e-11  # 1e-12, or the documented round-off floor
    assert np.all(np.isfinite(res.tangent))
    h = 1e-8
    Pp = R.evaluate(rve, F + h * D, res.state, tangent=False, neighbours=cache).first_piola
    Pm = R.evaluate(rve, F - h * D, res.state, tangent=False, neighbours=cache).first_piola
    want = (Pp - Pm) / (2 * h)
    got = np.einsum("iJkL,kL->iJ", res.tangent, D)
    assert rel(got, want) <= 1e-6


def test_dilating_increment_that_unjams_the_default_rve_converges(default_committed):
    """An increment of 1e-2 that dilates the committed default RVE (benchmarks/bench_relaxed.py,
    direction 2) ends nearly unjammed (E ~ 1e-27 J on contacts at eps = 0 within round-off):
    it stalled at 3e-12 of the force scale for 150 iterations (contacts switching within the
    round-off of eps), then took a round-off eigenvalue of K_ww (-1e-14 kn) for a saddle
    and failed to leave it, then refused the tangent.  Now: converged, with a finite A_rel."""
    rve, cache, Fn, committed = default_committed
    rng = np.random.default_rng(12)
    dirs = rng.standard_normal((4, 2, 2))
    D = dirs[2] / np.linalg.norm(dirs[2])
    res = R.evaluate(rve, Fn + 1e-2 * D, committed.state, neighbours=cache)
    assert res.energy <= 1e-12 * committed.energy
    assert np.all(np.isfinite(res.tangent))
    affine = NativeEngine(rve).evaluate(Fn + 1e-2 * D).tangent[0]
    assert np.abs(res.tangent).max() <= 1e-6 * np.abs(affine).max()


def test_engine_threads_over_gauss_points_give_bitwise_the_same_batch(rve, start):
    rng = np.random.default_rng(4)
    F = np.eye(2) + 2e-3 * rng.standard_normal((5, 2, 2))
    one = R.RelaxedNativeEngine(rve, threads=1)
    two = R.RelaxedNativeEngine(rve, threads=2)
    a, b = one.evaluate(F), two.evaluate(F)
    assert a.first_piola.tobytes() == b.first_piola.tobytes()
    assert a.tangent.tobytes() == b.tangent.tobytes()
    assert a.energy.tobytes() == b.energy.tobytes()
    for m in range(5):
        assert one.store.trial(m).identical(two.store.trial(m))
    with pytest.raises(R.InputError, match="threads must be a positive integer"):
        R.RelaxedNativeEngine(rve, threads=0)


def test_default_threads_follow_numbas_count_so_mpi_ranks_do_not_oversubscribe(rve):
    """Under MPI the run loop sets numba's threads per rank (ranks x threads <= cores);
    the relaxed engine took every usable core regardless (2 ranks on 2 cores ran 4)."""
    import numba

    old = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        assert R.RelaxedNativeEngine(rve).threads == 1
        numba.set_num_threads(old)
        assert R.RelaxedNativeEngine(rve).threads == min(R.usable_cores(), old)
    finally:
        numba.set_num_threads(old)


@pytest.mark.slow
def test_converges_at_contact_onset_under_extreme_compression(rve, start):
    """J = 1e-3 (the stability battery's row): the held contact set stopped at 3.8e-12 of
    the force scale, where each particle's force sums ~36 contacts and no step resolves a
    decrease; the round-off floor now scales with the contacts per particle."""
    res = R.evaluate(rve, np.sqrt(1e-3) * np.eye(2), start.state)
    assert res.relaxation.residual <= 1e-11
    assert np.all(np.isfinite(res.tangent))


def test_a_failed_contact_onset_path_falls_back_to_fire_once(rve, start, monkeypatch):
    """Where the held-set iterations fail (a 2800-disc RVE cycled at 1.3e-5 of the force
    scale, increment 1e-4), FIRE on the true forces takes over once, down to the round-off
    floor, and Newton finishes at the same minimum (it raised before)."""
    from coupler.micro.relaxed import newton as RN

    F = np.eye(2) + 3e-3 * SHEAR
    plain = R.MicroState(fluctuation=start.state["fluctuation"], rattler=start.state["rattler"])
    ref = R.evaluate(rve, F, plain, tangent=False)
    real = RN._line_search
    calls = {"roundoff": 0, "onset": 0}

    def line_search(*args, **kwargs):
        if kwargs.get("keep") is None and calls["roundoff"] == 0:
            calls["roundoff"] += 1
            raise RN._RoundOff
        return real(*args, **kwargs)

    def active_set(*args, **kwargs):
        calls["onset"] += 1
        raise InadmissibleState("relaxation: the contact set cycles at contact onset (test)")

    monkeypatch.setattr(RN, "_line_search", line_search)
    monkeypatch.setattr(RN, "_active_set", active_set)
    res = R.evaluate(rve, F, plain, tangent=False)
    assert calls == {"roundoff": 1, "onset": 1}
    assert res.relaxation.fire_steps > 0 and res.relaxation.residual <= 1e-11
    assert abs(res.energy - ref.energy) <= 1e-12 * ref.energy
    assert rel(res.first_piola, ref.first_piola) <= 1e-8
    # no Newton step resolves anything: FIRE (once) goes down to the round-off floor
    calls["onset"] = 0
    monkeypatch.setattr(RN, "_line_search", lambda *a, **k: (_ for _ in ()).throw(RN._RoundOff()))
    res = R.evaluate(rve, F, plain, tangent=False)
    assert calls["onset"] == 1 and res.relaxation.residual <= 1e-11


def test_touching_lattice_under_shear_leaves_the_saddle_at_w_zero():
    """Every disc of a touching lattice under shear 1.3 sits on two compressed contacts (and
    two at eps = 0): a compressed chain, w = 0 a saddle.  With the rattler flags counted on
    contacts above round-off every disc was held out of the stability check and w = 0 was
    returned as a minimum at the affine energy; the check holds out force-free discs only."""
    from coupler.validation.extremes import shear, touching_lattice

    lattice = touching_lattice()
    F = shear(1.3)
    start = R.evaluate(lattice, np.eye(2), R.initial_state(lattice), tangent=False)
    res = R.evaluate(lattice, F, start.state, tangent=False)
    affine = NativeEngine(lattice).evaluate(F)
    assert res.relaxation.residual <= 1e-11
    assert res.energy < 0.9 * affine.energy[0]
    assert np.abs(res.state["fluctuation"]).max() > 0.0


@pytest.mark.slow
@pytest.mark.lammps
def test_unjamming_shear_increment_of_a_700_disc_set_rve_converges(monkeypatch):
    """The study's n700_3 RVE (``rve_gen.sets``: 700 discs, seed 700003) in simple shear
    (``shear_12``, increments of 1e-2, each relaxed from the last committed state): the
    increment to F12 = 0.03 unjams the packing (E from 1e-2 to 1e-25 J), hundreds of
    contacts switching per Newton iteration at eps ~ 0, the residual creeping at 1e-9 to
    3e-11 of the force scale (10 round-off floors) until the limit of 200 iterations.  The
    study cut it into sub-steps; the same stall ended that path at F12 = 0.18 (at 0.06
    with the minimiser of the study's run).  Now a residual stagnant below the FIRE
    handover goes to FIRE once, down to the round-off floor, and Newton finishes."""
    pytest.importorskip("lammps")
    from coupler.micro.relaxed import newton as RN
    from rve_gen.packing import generate_rve
    from rve_gen.sets import set_seed
    from workflows.studies.study_cases import LOAD_CASES

    rve = generate_rve(700, seed=set_seed(700, 3))
    _, F = LOAD_CASES["shear_12"].path(20)
    engine = R.RelaxedNativeEngine(rve, threads=1)
    for k in range(3):  # F12 = 0, 0.01, 0.02, each committed (as the study)
        engine.evaluate(F[k][None], tangent=False)
        engine.commit()
    state, cache = engine.store.committed(0), R.NeighbourCache(rve)
    res = R.evaluate(rve, F[3], state, neighbours=cache)
    assert res.relaxation.iterations < RN.MAX_ITERATIONS
    assert res.relaxation.residual <= 1e-11  # 1e-12, or the documented round-off floor
    assert np.all(np.isfinite(res.tangent))
    monkeypatch.setattr(RN, "STAGNATION_WINDOW", 10**9)  # the minimiser before the rule
    with pytest.raises(InadmissibleState, match="did not converge in 200 Newton iterations"):
        R.evaluate(rve, F[3], state, tangent=False, neighbours=cache)
