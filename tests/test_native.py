"""The native kernel against docs/theory.md (1)-(10): derivatives, symmetry, objectivity, closed
forms."""

import numpy as np
import pytest
from brute_force import brute_force_response
from compare import rel

from coupler.micro.affine.native import NativeEngine
from coupler.rve import RVE, example_rve_path, load_rve
from coupler.tensors import rotate_first_piola, rotate_tangent


def rotation(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


@pytest.fixture(scope="module")
def engine(rve):
    return NativeEngine(rve)


def random_F(rng, m, J_min=0.6):
    """Random F: rotation x stretch, with det F down to J_min."""
    out = []
    while len(out) < m:
        F = rotation(rng.uniform(-np.pi, np.pi)) @ (np.eye(2) + 0.15 * rng.standard_normal((2, 2)))
        if J_min <= np.linalg.det(F) <= 1.05:
            out.append(F)
    return np.array(out)


def test_matches_brute_force_on_random_F_to_round_off(rve, engine):
    rng = np.random.default_rng(1)
    F = random_F(rng, 6)
    F = np.concatenate([F, [np.diag([1.0, 0.6]), rotation(np.pi / 2) @ np.diag([0.8, 0.75])]])
    res = engine.evaluate(F)
    for m in range(len(F)):
        W, P, A, n = brute_force_response(rve.positions, rve.radii, rve.cell, rve.kn, F[m], 1)
        assert res.contacts[m] == n
        assert abs(res.energy[m] - W) <= 1e-12 * W
        assert rel(res.first_piola[m], P) <= 1e-12
        assert rel(res.tangent[m], A) <= 1e-12


def test_first_piola_is_derivative_of_energy(engine):
    F0 = np.array([[0.97, 0.03], [-0.02, 0.98]])
    h = 1e-7
    P = engine.evaluate(F0, tangent=False).first_piola[0]
    fd = np.zeros((2, 2))
    for k in range(2):
        for L in range(2):
            dF = np.zeros((2, 2))
            dF[k, L] = h
            Wp, Wm = engine.evaluate(np.stack([F0 + dF, F0 - dF]), tangent=False).energy
            fd[k, L] = (Wp - Wm) / (2 * h)
    assert rel(fd, P) < 1e-6


def test_tangent_is_derivative_of_first_piola(engine):
    F0 = np.array([[0.96, 0.05], [0.01, 0.99]])
    h = 1e-7
    res0 = engine.evaluate(F0)
    assert res0.contacts[0] > 0
    fd = np.zeros((2, 2, 2, 2))
    for k in range(2):
        for L in range(2):
            dF = np.zeros((2, 2))
            dF[k, L] = h
            Pp, Pm = engine.evaluate(np.stack([F0 + dF, F0 - dF]), tangent=False).first_piola
            fd[:, :, k, L] = (Pp - Pm) / (2 * h)
    assert rel(fd, res0.tangent[0]) < 1e-6


def test_tangent_has_major_symmetry(engine):
    A = engine.evaluate(random_F(np.random.default_rng(2), 5)).tangent
    assert np.max(np.abs(A - A.transpose(0, 3, 4, 1, 2))) <= 1e-13 * np.max(np.abs(A))


def test_objectivity_under_random_rotations(engine):
    rng = np.random.default_rng(3)
    F = random_F(rng, 4)
    Q = np.array([rotation(t) for t in rng.uniform(-np.pi, np.pi, 4)])
    base = engine.evaluate(F)
    rot = engine.evaluate(np.einsum("mij,mjk->mik", Q, F))
    assert np.array_equal(rot.contacts, base.contacts)
    np.testing.assert_allclose(rot.energy, base.energy, rtol=1e-12)
    assert rel(rot.first_piola, rotate_first_piola(Q, base.first_piola)) < 1e-12
    assert rel(rot.tangent, rotate_tangent(Q, base.tangent)) < 1e-12


def triangular_lattice(nx, ny, a, R, kn):
    X = [((i + 0.5 * (j % 2)) * a, j * a * np.sqrt(3) / 2) for j in range(ny) for i in range(nx)]
    H = np.diag([nx * a, ny * a * np.sqrt(3) / 2])
    return RVE(np.array(X), np.full(nx * ny, R), H, kn)


@pytest.mark.parametrize("lam", [0.99, 0.995])
def test_triangular_lattice_closed_form(lam):
    a, R, kn = 1.0, 0.5, 3.0
    rve = triangular_lattice(4, 4, a, R, kn)
    res = NativeEngine(rve).evaluate(lam * np.eye(2))
    eps = 2 * R - lam * a
    d = np.eye(2)
    P_exact = -(np.sqrt(3) * kn * eps / a) * d
    A_exact = (kn / np.sqrt(3)) * (
        (3 * R / (2 * lam * a))
        * (
            np.einsum("ik,JL->iJkL", d, d)
            + np.einsum("iJ,kL->iJkL", d, d)
            + np.einsum("iL,kJ->iJkL", d, d)
        )
        - (3 * eps / (lam * a)) * np.einsum("ik,JL->iJkL", d, d)
    )
    assert res.contacts[0] == 3 * 16
    assert rel(res.first_piola[0], P_exact) < 1e-13
    assert rel(res.tangent[0], A_exact) < 1e-13


def test_self_image_contacts_in_a_tiny_cell():
    # two particles in a cell smaller than their diameters: each touches its own images
    H = np.array([[1.0, 0.3], [0.0, 0.9]])
    X = np.array([[0.1, 0.2], [0.6, 0.5]])
    r = np.array([0.55, 0.48])
    rve = RVE(X, r, H, 2.0)
    F = np.array([[0.9, 0.1], [-0.05, 0.95]])
    res = NativeEngine(rve).evaluate(F)
    W, P, A, n = brute_force_response(X, r, H, 2.0, F, images=4)
    cs = NativeEngine(rve).contacts(F)
    assert np.any(cs.i == cs.j)  # self-image contacts are present
    assert res.contacts[0] == n == len(cs)
    assert abs(res.energy[0] - W) <= 1e-12 * W
    assert rel(res.first_piola[0], P) < 1e-12
    assert rel(res.tangent[0], A) < 1e-12


def test_tension_that_opens_every_contact_gives_exact_zeros(engine):
    res = engine.evaluate(np.array([[1.2, 0.0], [0.0, 1.2]]))
    assert res.contacts[0] == 0
    assert res.energy[0] == 0.0
    assert not np.any(res.first_piola) and not np.any(res.tangent)


def test_3d_random_spheres_match_brute_force():
    rng = np.random.default_rng(4)
    H = np.array([[2.0, 0.2, 0.1], [0.0, 1.8, -0.1], [0.0, 0.0, 1.9]])
    X = rng.random((12, 3)) @ H.T
    r = rng.uniform(0.35, 0.5, 12)
    rve = RVE(X, r, H, 5.0)
    F = np.array([[0.95, 0.05, 0.0], [0.0, 0.97, 0.02], [0.03, 0.0, 0.93]])
    res = NativeEngine(rve).evaluate(F)
    W, P, A, n = brute_force_response(X, r, H, 5.0, F, images=1)
    assert n > 10 and res.contacts[0] == n
    assert abs(res.energy[0] - W) <= 1e-12 * W
    assert rel(res.first_piola[0], P) < 1e-12
    assert rel(res.tangent[0], A) < 1e-12
    assert np.max(np.abs(res.tangent - res.tangent.transpose(0, 3, 4, 1, 2))) < 1e-12 * np.max(
        np.abs(res.tangent)
    )


def test_simd_and_generic_kernels_agree(rve):
    F = random_F(np.random.default_rng(5), 70)
    a = NativeEngine(rve).evaluate(F)
    b = NativeEngine(rve, kernel="generic").evaluate(F)
    assert np.array_equal(a.contacts, b.contacts)
    assert rel(a.first_piola, b.first_piola) < 1e-14
    assert rel(a.tangent, b.tangent) < 1e-14


def test_evaluation_is_a_pure_function_of_F(rve):
    rng = np.random.default_rng(6)
    F = random_F(rng, 100, J_min=0.8)
    fresh = NativeEngine(rve).evaluate(F[:1])
    engine = NativeEngine(rve)
    engine.evaluate(F[1:])  # another batch first, with its own candidate list
    engine.evaluate(np.diag([0.6, 1.0]))  # forces a larger candidate list
    again = engine.evaluate(F)  # F[0] now inside a batch of 100
    assert again.energy[0] == fresh.energy[0]
    assert np.array_equal(again.first_piola[0], fresh.first_piola[0])
    assert np.array_equal(again.tangent[0], fresh.tangent[0])


def test_stress_only_call_skips_tangent_and_matches(engine):
    F = random_F(np.random.default_rng(7), 3)
    s = engine.evaluate(F, tangent=False)
    t = engine.evaluate(F, tangent=True)
    assert s.tangent is None
    assert np.array_equal(s.first_piola, t.first_piola)
    assert np.array_equal(s.energy, t.energy)


def test_extreme_compression_is_refused_as_an_inadmissible_state_not_a_user_error(rve):
    from coupler.errors import InadmissibleState, InputError

    with pytest.raises(InadmissibleState, match="too extreme") as info:
        NativeEngine(rve).evaluate(1e-3 * np.eye(2))  # 1.6e8 pair/images within reach
    assert not isinstance(info.value, InputError)


# -- strongly distorted F: the search in the deformed cell (issue 9 item 3) ----

DISTORTED = [
    np.array([[1.0, 5.0], [0.0, 1.0]]),
    np.array([[1.0, 0.0], [-50.0, 1.0]]),
    np.diag([10.0, 0.1]),
    rotation(2.0) @ np.array([[0.9, 20.0], [0.0, 1.0]]),
]


@pytest.fixture()
def searching_engine(rve, monkeypatch):
    """The 70-disc RVE with the deformed-cell search for every F below sigma_min 0.9."""
    from coupler.micro.geometry import deformed as deformed_candidates

    monkeypatch.setattr(deformed_candidates, "REFERENCE_BUDGET", 200)
    monkeypatch.setattr(deformed_candidates, "REFERENCE_STRETCH", 1.0)
    engine = NativeEngine(rve)
    assert engine.search_floor == 0.9
    return engine


@pytest.mark.parametrize("k", range(len(DISTORTED)))
def test_deformed_cell_search_matches_brute_force(rve, searching_engine, k):
    F = DISTORTED[k]
    res = searching_engine.evaluate(F)
    H_inv = np.linalg.inv(rve.cell)
    reach = 2 * rve.radii.max() * np.linalg.norm(H_inv @ np.linalg.inv(F), axis=1)
    images = tuple(int(v) + 1 for v in np.ceil(reach))
    W, P, A, n = brute_force_response(rve.positions, rve.radii, rve.cell, rve.kn, F, images)
    assert res.contacts[0] == n > 0
    assert abs(res.energy[0] - W) <= 1e-12 * W
    assert rel(res.first_piola[0], P) <= 1e-12 and rel(res.tangent[0], A) <= 1e-12
    cs = searching_engine.contacts(F)
    assert len(cs) == n


def test_distorted_F_are_bitwise_pure_in_any_batch(searching_engine):
    rng = np.random.default_rng(5)
    ordinary = random_F(rng, 5, J_min=0.9)
    batch = np.concatenate([ordinary[:2], DISTORTED, ordinary[2:], DISTORTED[::-1]])
    together = searching_engine.evaluate(batch)
    for m, F in enumerate(batch):
        alone = searching_engine.evaluate(F)
        assert np.array_equal(together.first_piola[m], alone.first_piola[0])
        assert np.array_equal(together.tangent[m], alone.tangent[0])
        assert together.energy[m] == alone.energy[0]


def test_shear_50_of_the_default_rve_is_answered_in_little_memory():
    import tracemalloc

    from coupler.rve import default_rve_path

    engine = NativeEngine(load_rve(default_rve_path()))
    F = np.array([[1.0, 50.0], [0.0, 1.0]])
    tracemalloc.start()
    res = engine.evaluate(F)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert res.contacts[0] == 1063  # as the LAMMPS engine counts them (issue 9)
    assert peak < 50e6  # bytes; the reference search took 3 GB just inside its old limit


def test_deformed_cell_search_in_3d_matches_brute_force(monkeypatch):
    from coupler.micro.geometry import deformed as deformed_candidates

    monkeypatch.setattr(deformed_candidates, "REFERENCE_BUDGET", 1)
    monkeypatch.setattr(deformed_candidates, "REFERENCE_STRETCH", 1.0)
    rng = np.random.default_rng(4)
    H = np.diag([1.0, 1.1, 0.9])
    rve = RVE(rng.random((24, 3)) @ H.T, rng.uniform(0.16, 0.22, 24), H, kn=5.0)
    F = np.array([[1.0, 4.0, 0.0], [0.0, 0.95, 0.0], [0.5, 0.0, 1.0]])
    engine = NativeEngine(rve)
    assert smallest_sv(F) < engine.search_floor
    res = engine.evaluate(F)
    reach = 2 * rve.radii.max() * np.linalg.norm(np.linalg.inv(H) @ np.linalg.inv(F), axis=1)
    images = tuple(int(v) + 1 for v in np.ceil(reach))
    W, P, A, n = brute_force_response(rve.positions, rve.radii, rve.cell, rve.kn, F, images)
    assert res.contacts[0] == n > 0
    assert rel(res.first_piola[0], P) <= 1e-12 and rel(res.tangent[0], A) <= 1e-12


def smallest_sv(F):
    return np.linalg.svd(F, compute_uv=False)[-1]


def test_a_refused_distorted_F_is_named_by_its_index_in_the_batch(rve):
    from coupler.errors import InadmissibleState

    F = np.stack([np.eye(2), 0.9 * np.eye(2), np.diag([1.0, 0.5]), 1e-3 * np.eye(2)])
    with pytest.raises(InadmissibleState, match=r"^F\[3\] "):
        NativeEngine(rve).evaluate(F)


def test_deformed_search_keeps_only_pairs_within_their_radius_sum():
    """Memory and time of the deformed-cell search follow the contacts (issue 9 item 3).

    Failed before the fix: every pair/image within 2 r_max was kept until the final
    selection (25 M for 2.2 M contacts on the default RVE at diag(5e-4, 1), 3.9 GB);
    here the polydisperse example RVE at diag(5e-4, 2) kept several times its contacts.
    """
    from coupler.micro.geometry.deformed import _pairs_of, deformed_candidates

    rve = load_rve(example_rve_path())
    F = np.diag([5e-4, 2.0])
    i, _, _ = _pairs_of(rve, F, 0)
    cand, counts = deformed_candidates(rve, F[None])
    with NativeEngine(rve) as engine:
        contacts = int(engine.evaluate(F, tangent=False).contacts[0])
    assert contacts <= len(cand) == counts[0] <= len(i) <= 1.001 * contacts + 10


@pytest.mark.parametrize(
    "make_rve, F",
    [
        (lambda: load_rve(example_rve_path()), np.diag([1e-8, 1e8])),  # det F = 1
        (lambda: load_rve(example_rve_path()), np.diag([1e-6, 1e6])),  # 7e5 images
        (lambda: _rve3(), np.diag([1e-8, 1e4, 1e4])),  # the 3D path
        (lambda: _thin_cell_rve(), np.eye(2)),  # the reference search of a thin cell
    ],
)
def test_search_in_a_cell_thinner_than_the_contact_distance_is_refused_at_once(make_rve, F):
    """Failed before the fix: the budget came from det F alone, so these searches ran over
    1e6-1e8 images of the cell (diag(1e-8, 1e8): 2.5 GB after 22 s and growing)."""
    import time

    from coupler.errors import InadmissibleState

    rve = make_rve()
    t0 = time.perf_counter()
    with pytest.raises(InadmissibleState, match="too extreme for this RVE.*limit"):
        NativeEngine(rve).evaluate(F, tangent=False)
    assert time.perf_counter() - t0 < 5.0


def _rve3():
    rng = np.random.default_rng(4)
    H = np.diag([1.0, 1.1, 0.9])
    return RVE(rng.random((24, 3)) @ H.T, rng.uniform(0.16, 0.22, 24), H, kn=5.0)


def _thin_cell_rve():
    rng = np.random.default_rng(5)
    X = np.c_[1e-9 * rng.random(5), rng.random(5)]
    return RVE(X, np.full(5, 0.05), np.diag([1e-9, 1.0]), 1.0)


def test_search_size_counts_the_images_of_each_particle_in_a_thin_cell():
    """diag(1e-4, 1e4): det F = 1, but each disc meets about 2 (2 r) / w of its own images."""
    from coupler.micro.geometry.candidates import search_size
    from coupler.micro.geometry.deformed import _pairs_of

    rve = load_rve(example_rve_path())
    F = np.diag([1e-4, 1e4])
    cut = 2.0 * rve.radii.max()
    size = search_size(F @ rve.cell, rve.n_particles, cut)
    found = len(_pairs_of(rve, F, 0)[0])  # within their radius sums, <= within the cut
    assert 0.5 * size.pairs <= found <= size.pairs
    assert size.pairs > 500 * search_size(rve.cell, rve.n_particles, cut).pairs


@pytest.mark.parametrize(
    "F, message",
    [
        (1e308 * np.eye(2), "too large"),
        (np.array([[1.0, 1e18], [0.0, 1.0]]), "ill-conditioned"),
        (1e-160 * np.eye(2), "too small"),  # a ZeroDivisionError in the search's budget
    ],
)
def test_F_beyond_double_precision_is_an_inadmissible_state(rve, F, message):
    """Failed before the fix: a cKDTree overflow (1e308 I) and 7 contacts of round-off (the
    shear by 1e18). A macro solver backs off an InadmissibleState, so it is not an InputError."""
    from coupler.errors import InadmissibleState, InputError
    from coupler.micro.relaxed.native import RelaxedNativeEngine

    for engine in (NativeEngine(rve), RelaxedNativeEngine(rve)):
        with pytest.raises(InadmissibleState, match=message) as info:
            engine.evaluate(F, tangent=False)
        assert not isinstance(info.value, InputError)
