"""The LAMMPS micro engine (coupler.micro.affine.lammps) against the native engine and itself."""

import json

import numpy as np
import pytest
from brute_force import brute_force_response

from coupler.errors import InadmissibleState, InputError, LammpsError
from coupler.lammps import instance as lammps_instance
from coupler.lammps import limits as lammps_limits
from coupler.lammps.instance import neighbour_binning
from coupler.lammps.neighbours import neighbour_pairs
from coupler.micro import make_engine
from coupler.micro.affine.lammps import LammpsEngine
from coupler.micro.affine.native import NativeEngine
from coupler.rve import RVE, example_rve_path, load_rve
from coupler.validation.crosscheck import battery, crosscheck, relative_deviation
from workflows.cli import main

pytestmark = pytest.mark.lammps

F_SHEARED = np.array([[0.97, 0.21], [-0.04, 0.99]])


@pytest.fixture(scope="module")
def engines(rve):
    with NativeEngine(rve) as native, LammpsEngine(rve) as lammps:
        yield native, lammps


def tiny_rve(dimension=2):
    """Two particles larger than half the cell: they touch their own images (docs/theory.md §1)."""
    if dimension == 2:
        X = np.array([[0.1, 0.2], [0.62, 0.55]])
        H = np.array([[1.0, 0.15], [0.0, 0.9]])
        r = np.array([0.56, 0.41])
    else:
        X = np.array([[0.1, 0.2, 0.3], [0.62, 0.55, 0.7]])
        H = np.array([[1.0, 0.15, 0.0], [0.0, 0.9, 0.1], [0.0, 0.0, 1.1]])
        r = np.array([0.56, 0.41])
    return RVE(X, r, H, kn=3.0)


def random_3d_rve(n=24, seed=4):
    rng = np.random.default_rng(seed)
    H = np.diag([1.0, 1.1, 0.9])
    X = rng.random((n, 3)) @ H.T
    r = rng.uniform(0.16, 0.22, n)
    return RVE(X, r, H, kn=5.0)


def assert_same_response(a, b, tol=1e-10):
    assert np.array_equal(a.contacts, b.contacts)
    for m in range(len(a.energy)):
        assert relative_deviation(a.energy[m], b.energy[m]) <= tol
        assert relative_deviation(a.first_piola[m], b.first_piola[m]) <= tol
        assert relative_deviation(a.tangent[m], b.tangent[m]) <= tol


# -- the cross-check battery ------------------------------------------------


def test_crosscheck_battery_agrees_with_native(engines):
    rows = crosscheck(*engines)
    assert len(rows) == len(battery(2))
    worst = max(r.worst() for r in rows)
    assert worst <= 1e-10, "\n".join(f"{r.label}: {r.worst():.2e}" for r in rows)
    by_label = {r.label: r for r in rows}
    assert by_label["tension 1.5"].contacts_a == 0  # the case opens every contact
    assert all(r.contacts_a > 0 for r in rows if not r.label.startswith("tension"))


def test_crosscheck_cli_passes_on_example_rve(capsys):
    assert main(["rve", "crosscheck", str(example_rve_path()), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["passed"] and out["max_deviation"] <= 1e-10
    assert len(out["rows"]) == len(battery(2))


def test_crosscheck_cli_exits_nonzero_above_tolerance(capsys):
    # an impossible tolerance: round-off alone exceeds it
    assert main(["rve", "crosscheck", str(example_rve_path()), "--tolerance", "1e-30"]) == 1
    assert "FAILED" in capsys.readouterr().out


@pytest.mark.parametrize("tol", ["0", "-1e-10", "nan", "inf"])
def test_crosscheck_cli_rejects_a_tolerance_that_is_not_positive_finite(capsys, tol):
    assert main(["rve", "crosscheck", str(example_rve_path()), f"--tolerance={tol}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--tolerance must be a positive finite number" in err


def test_eval_cli_with_lammps_engine_matches_native(capsys):
    path = str(example_rve_path())
    out = {}
    for engine in ("native", "lammps"):
        assert main(["rve", "eval", path, "--F", "0.97,0.21,-0.04,0.99", "--engine", engine]) == 0
        out[engine] = json.loads(capsys.readouterr().out)
    assert out["lammps"]["engine"] == "lammps"
    assert out["lammps"]["contacts"] == out["native"]["contacts"]
    for key in ("energy", "P", "A"):
        assert relative_deviation(out["lammps"][key], out["native"][key]) <= 1e-10


# -- the three routes to P and the tangent ------------------------------------


@pytest.mark.parametrize(
    "F",
    [
        np.eye(2),
        F_SHEARED,
        np.array([[1.0, 5.0], [0.0, 1.0]]),
        np.array([[-0.05, -0.8], [0.9, 0.02]]),
    ],
)
def test_virial_first_piola_equals_pair_data_first_piola(engines, F):
    src = engines[1].first_piola_sources(F)
    assert np.abs(src["virial"]).max() > 0
    assert relative_deviation(src["virial"], src["pair"]) <= 1e-12


def test_debug_option_records_all_three_first_piola(rve):
    F = np.stack([np.eye(2), F_SHEARED])
    with LammpsEngine(rve, debug=True) as engine:
        res = engine.evaluate(F)
        assert len(engine.debug_records) == 2
        for m, rec in enumerate(engine.debug_records):
            assert np.array_equal(rec["virial"], res.first_piola[m])
            assert relative_deviation(rec["virial"], rec["pair"]) <= 1e-12
            assert relative_deviation(rec["virial"], rec["neighbour"]) <= 1e-12


def test_tangent_matches_central_differences_of_virial_stress(engines):
    lammps = engines[1]
    F0 = F_SHEARED
    A = lammps.evaluate(F0).tangent[0]
    step = 1e-7
    dF = np.zeros((4, 2, 2))
    dF.reshape(4, 4)[np.arange(4), np.arange(4)] = step
    P_plus = lammps.evaluate(F0 + dF, tangent=False).first_piola
    P_minus = lammps.evaluate(F0 - dF, tangent=False).first_piola
    fd = np.moveaxis((P_plus - P_minus) / (2 * step), 0, -1).reshape(2, 2, 2, 2)
    assert relative_deviation(fd, A) <= 1e-6
    # and A is a Hessian: major symmetry
    assert relative_deviation(A, A.transpose(2, 3, 0, 1)) <= 1e-13


def test_energy_derivative_is_virial_stress(engines):
    lammps = engines[1]
    step = 1e-7
    P = lammps.evaluate(F_SHEARED, tangent=False).first_piola[0]
    fd = np.zeros((2, 2))
    for k in range(2):
        for L in range(2):
            d = np.zeros((2, 2))
            d[k, L] = step
            W = lammps.evaluate(np.stack([F_SHEARED + d, F_SHEARED - d]), tangent=False).energy
            fd[k, L] = (W[0] - W[1]) / (2 * step)
    assert relative_deviation(fd, P) <= 1e-6


# -- purity, large shear, lifecycle -------------------------------------------


def test_evaluation_is_a_pure_function_of_F_bitwise(rve):
    F1 = F_SHEARED
    F2 = np.array([[1.0, 0.0], [4.6, 1.0]])  # another box, another cell map
    with LammpsEngine(rve) as engine:
        first = engine.evaluate(F1)
        engine.evaluate(F2)
        last = engine.evaluate(F1)
        batch = engine.evaluate(np.stack([F1, F2, F1]))
    for res in (last,):
        assert np.array_equal(first.energy, res.energy)
        assert np.array_equal(first.first_piola, res.first_piola)
        assert np.array_equal(first.tangent, res.tangent)
    for m in (0, 2):
        assert batch.energy[m] == first.energy[0]
        assert np.array_equal(batch.first_piola[m], first.first_piola[0])
        assert np.array_equal(batch.tangent[m], first.tangent[0])


def test_large_shear_runs_without_skew_warning(rve, tmp_path):
    log = tmp_path / "lammps.log"
    # every simple shear of the battery, ties at half-integer gamma included
    F = np.stack([f for label, f in battery(2) if label.startswith("shear")])
    with LammpsEngine(rve, log=str(log)) as engine, NativeEngine(rve) as native:
        res = engine.evaluate(F)
        ref = native.evaluate(F)
    text = log.read_text()
    assert "run 0 post no" in " ".join(text.split())  # the log did record the runs
    assert "skew" not in text.lower()
    assert_same_response(res, ref)


def test_engine_survives_a_lammps_error_and_closes(rve, monkeypatch):
    # the list is sized from F; undersize it and forbid the retry to provoke an error
    monkeypatch.setattr(lammps_limits, "ONE_FACTOR", 0.0)
    monkeypatch.setattr(lammps_limits, "ONE_MARGIN", 1)
    monkeypatch.setattr(lammps_instance, "OVERFLOW_RETRIES", 0)
    engine = LammpsEngine(rve, neigh_one=20)
    before = engine.evaluate(F_SHEARED)
    with pytest.raises(LammpsError, match="'run +0 post no'.*Neighbor list overflow"):
        engine.evaluate(np.stack([np.eye(2), 0.2 * np.eye(2)]))  # too many neighbours
    after = engine.evaluate(F_SHEARED)
    assert np.array_equal(before.first_piola, after.first_piola)
    assert np.array_equal(before.tangent, after.tangent)
    engine.close()
    engine.close()  # idempotent


def test_context_manager_closes_on_error(rve):
    with pytest.raises(InputError):
        with LammpsEngine(rve) as engine:
            engine.evaluate(np.array([[1.0, 0.0], [0.0, -1.0]]))  # det F < 0
    assert engine.box.lmp is None


def test_make_engine_gives_the_lammps_engine(rve):
    with make_engine("lammps", rve) as engine:
        assert engine.name == "lammps"
        assert engine.evaluate(np.eye(2), tangent=False).tangent is None


def test_multi_rank_communicator_is_refused(rve):
    class FakeComm:
        def Get_size(self):
            return 4

    with pytest.raises(InputError, match="one rank"):
        LammpsEngine(rve, comm=FakeComm())


# -- contacts -------------------------------------------------------------------


def same_contacts(a, b):
    a, b = a.canonical(), b.canonical()
    assert len(a) == len(b) > 0
    assert np.array_equal(a.i, b.i) and np.array_equal(a.j, b.j)
    assert np.array_equal(a.image, b.image)
    assert np.array_equal(a.branch, b.branch)
    scale = np.abs(a.force).max()
    assert np.abs(a.force - b.force).max() <= 1e-10 * scale
    assert np.abs(a.current_branch - b.current_branch).max() <= 1e-12 * np.abs(a.branch).max()


@pytest.mark.parametrize(
    "F", [np.eye(2), np.array([[0.2, -0.95], [0.9, 0.1]]), np.array([[1.0, 0.0], [5.0, 1.0]])]
)
def test_pair_data_contacts_match_native(engines, F):
    native, lammps = engines
    same_contacts(native.contacts(F), lammps.contacts(F))


def _same_rule_contacts(rve, F):
    """contacts() of both engines: the same pairs, images and overlaps (one rule, bitwise),
    forces to round-off of the force scale kn (r_i + r_j); evaluate counts the same."""
    with NativeEngine(rve) as native, LammpsEngine(rve) as lammps:
        a, b = native.contacts(F).canonical(), lammps.contacts(F).canonical()
        count = int(lammps.evaluate(F).contacts[0])
    assert len(a) == len(b) == count > 0
    assert np.array_equal(a.i, b.i) and np.array_equal(a.j, b.j)
    assert np.array_equal(a.image, b.image) and np.array_equal(a.branch, b.branch)
    assert np.array_equal(a.overlap, b.overlap)
    assert np.array_equal(a.current_branch, b.current_branch)
    scale = rve.kn * 2.0 * float(rve.radii.max())
    assert np.abs(a.force - b.force).max() <= 1e-12 * scale
    return len(a)


@pytest.mark.parametrize(
    "F, n", [(np.eye(2), 48), (np.eye(2) + 0.1 * np.eye(2)[:, [0]] @ np.eye(2)[[1]], 32)]
)
def test_contacts_follow_the_shared_rule_on_the_touching_lattice(F, n):
    """Failed before the fix: LAMMPS contacts() listed 4 of 48 pairs at F = I, 19 of 32 at
    shear 0.1 (LAMMPS's own rule r < r_i + r_j), while evaluate counted 48 and 32."""
    from coupler.validation.extremes import touching_lattice

    assert _same_rule_contacts(touching_lattice(), F) == n


@pytest.mark.parametrize(
    "F", [np.eye(2), np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.9, 0.2], [-0.1, 0.95]])]
)
def test_contacts_follow_the_shared_rule_on_the_example_rve(F):
    _same_rule_contacts(load_rve(example_rve_path()), F)


@pytest.mark.parametrize("dimension", [2, 3])
def test_self_image_contacts_in_tiny_cell_match_native(dimension):
    rve = tiny_rve(dimension)
    F = np.stack([f for _, f in battery(dimension)])
    with NativeEngine(rve) as native, LammpsEngine(rve) as lammps:
        cs = native.contacts(np.eye(dimension))
        assert np.any(cs.i == cs.j)  # the cell really has self-image contacts
        same_contacts(cs, lammps.contacts(np.eye(dimension)))
        assert_same_response(lammps.evaluate(F), native.evaluate(F))


def test_polydisperse_rve_bins_by_size_and_agrees_with_native():
    rng = np.random.default_rng(3)
    H = np.diag([1.0, 1.2])
    rve = RVE(rng.random((60, 2)) @ H.T, rng.uniform(0.02, 0.12, 60), H, kn=7.0)
    assert neighbour_binning(rve.radii)["neigh_style"] == "multi"
    with NativeEngine(rve) as native, LammpsEngine(rve) as lammps:
        rows = crosscheck(native, lammps)
        first = lammps.evaluate(F_SHEARED)
        lammps.evaluate(np.array([[1.0, 0.0], [3.7, 1.0]]))
        last = lammps.evaluate(F_SHEARED)
    assert max(r.worst() for r in rows) <= 1e-10
    assert np.array_equal(first.first_piola, last.first_piola)
    assert np.array_equal(first.tangent, last.tangent)


def test_3d_battery_agrees_with_native():
    rve = random_3d_rve()
    with NativeEngine(rve) as native, LammpsEngine(rve) as lammps:
        rows = crosscheck(native, lammps)
    assert max(r.worst() for r in rows) <= 1e-10


def test_compiled_neighbour_list_reader_matches_the_lammps_python_api(engines):
    lammps = engines[1]
    lammps.evaluate(np.array([[1.0, 0.0], [2.2, 1.0]]))
    lmp, idx = lammps.box.lmp, lammps.box.list_index
    i, j = neighbour_pairs(lmp, idx)
    nl = lmp.numpy.get_neighlist(idx)
    ref = [nl.get(k) for k in range(lmp.get_neighlist_size(idx))]
    assert np.array_equal(i, np.concatenate([np.full(len(js), ia) for ia, js in ref]))
    assert np.array_equal(j, np.concatenate([js for _, js in ref]))
    assert np.any(j >= lammps.rve.n_particles)  # ghosts are included


# -- extremes (issue 9 item 2) -------------------------------------------------


def left_handed(rve):
    """The same periodic system with a left-handed cell: ``H D``, D = diag(1, -1)."""
    return RVE(rve.positions, rve.radii, rve.cell @ np.diag([1.0, -1.0]), rve.kn)


def test_left_handed_cell_gives_the_same_response_in_both_engines(rve):
    mirror = left_handed(rve)
    assert np.linalg.det(mirror.cell) < 0 and np.isclose(mirror.volume, rve.volume)
    F = np.stack([F_SHEARED, np.diag([0.9, 0.95]), np.array([[0.0, -0.9], [0.92, 0.1]])])
    with NativeEngine(rve) as ref, NativeEngine(mirror) as native, LammpsEngine(mirror) as lmp:
        expected = ref.evaluate(F)
        assert_same_response(native.evaluate(F), expected)
        assert_same_response(lmp.evaluate(F), expected)
        cs = lmp.contacts(F_SHEARED)  # images in the RVE's own (left-handed) cell
    again = mirror.positions[cs.j] - mirror.positions[cs.i] + cs.image @ mirror.cell.T
    np.testing.assert_allclose(again, cs.branch, rtol=0, atol=1e-15)
    assert len(cs) == expected.contacts[0]


def test_coincident_centres_exit_2_with_one_line_from_the_lammps_engine(tmp_path, capsys):
    import h5py

    rve = load_rve(example_rve_path())
    path = tmp_path / "twin.h5"
    with h5py.File(path, "w") as f:  # through h5py: RVE() itself refuses the twin
        X = rve.positions.copy()
        X[5] = X[2] + rve.cell[:, 0]  # particle 5 on particle 2's image
        f["positions"], f["radii"], f["cell"] = X, rve.radii, rve.cell
        f.attrs["kn"], f.attrs["dimension"] = rve.kn, 2
    assert main(["rve", "eval", str(path), "--F", "1,0,0,1", "--engine", "lammps"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "particles 2 and 5 share a centre" in err


def test_extreme_compression_is_refused_in_one_line_naming_the_limit(rve):
    with LammpsEngine(rve) as engine:
        with pytest.raises(InadmissibleState, match="too extreme for this RVE in LAMMPS") as err:
            engine.evaluate(np.stack([np.eye(2), 1e-3 * np.eye(2)]))
        assert "F[1]" in str(err.value) and "limits" in str(err.value)
        assert "\n" not in str(err.value)
        assert engine.evaluate(np.eye(2)).contacts[0] > 0  # still usable


@pytest.mark.slow
def test_thin_compressed_cell_sizes_the_neighbour_list_and_matches_brute_force(rve):
    F = np.diag([1.0, 1e-3])  # det F = 1e-3: about 4700 neighbours per atom
    with LammpsEngine(rve) as engine:  # neigh_modify one 2000 at the start
        res = engine.evaluate(F)
        assert engine.box.neigh_one > 2000
    ry = int(np.ceil(2 * rve.radii.max() / (1e-3 * rve.cell[1, 1]))) + 1
    W, P, A, n = brute_force_response(rve.positions, rve.radii, rve.cell, rve.kn, F, (1, ry))
    assert res.contacts[0] == n > 100_000
    assert relative_deviation(res.energy[0], W) <= 1e-9
    assert relative_deviation(res.first_piola[0], P) <= 1e-9
    assert relative_deviation(res.tangent[0], A) <= 1e-9


def test_overflowing_neighbour_list_is_retried_with_a_larger_one(rve, monkeypatch):
    monkeypatch.setattr(lammps_limits, "ONE_FACTOR", 0.0)
    monkeypatch.setattr(lammps_limits, "ONE_MARGIN", 1)
    F = np.stack([np.eye(2), 0.5 * np.eye(2)])
    with LammpsEngine(rve, neigh_one=5) as engine, NativeEngine(rve) as native:
        assert_same_response(engine.evaluate(F), native.evaluate(F))
        assert engine.box.neigh_one >= 20


@pytest.mark.parametrize("polydisperse", [False, True])
def test_strong_tension_gives_zero_with_plain_bins_and_leaves_the_engine_pure(polydisperse):
    rng = np.random.default_rng(3)
    if polydisperse:  # neighbor multi
        H = np.diag([1.0, 1.2])
        rve = RVE(rng.random((60, 2)) @ H.T, rng.uniform(0.02, 0.12, 60), H, kn=7.0)
    else:
        rve = load_rve(example_rve_path())
    big = 1e4 if polydisperse else 1e6  # boxes of 1.2e4 m and 8.4e3 m
    F = np.stack([0.95 * np.eye(2), 1e3 * np.eye(2), big * np.eye(2), 0.95 * np.eye(2)])
    with LammpsEngine(rve) as engine:
        res = engine.evaluate(F)
        if polydisperse:  # a box of 1.2e6 m: bins too many, all-pairs search (was refused)
            far = engine.evaluate(np.stack([1e6 * np.eye(2), 0.95 * np.eye(2)]))
            assert far.contacts[0] == 0 and np.all(far.first_piola[0] == 0.0)
            assert np.array_equal(far.first_piola[1], res.first_piola[0])
    assert np.all(res.contacts[1:3] == 0) and np.all(res.first_piola[1:3] == 0.0)
    assert np.all(res.tangent[1:3] == 0.0) and np.all(res.energy[1:3] == 0.0)
    assert res.contacts[0] > 0
    assert np.array_equal(res.first_piola[0], res.first_piola[3])
    assert np.array_equal(res.tangent[0], res.tangent[3])


# -- boxes much thinner than the cutoff (issue 9 item 2) ----------------------

# failed before the fix: "Cannot use neighbor bins - box size << cutoff" (LammpsError)
THIN_EXAMPLE = ["5e-4,0,0,2", "2,0,0,5e-4", "5e-4,0,0,1", "1e-4,0,0,10"]


def _F(text):
    return np.array([float(v) for v in text.split(",")]).reshape(2, 2)


def _assert_thin_agrees(rve, labels):
    cases = [(f, _F(f)) for f in labels] + [("0.95 I after", 0.95 * np.eye(2))]
    with NativeEngine(rve) as native, LammpsEngine(rve) as lammps:
        rows = crosscheck(native, lammps, cases)
        before = lammps.evaluate(0.95 * np.eye(2))  # the bins were restored after each F
    for r in rows:
        assert r.contacts_a == r.contacts_b > 0, r.label
        assert r.worst() <= 1e-12, (r.label, r.worst())
    after = rows[-1]
    assert after.contacts_b == int(before.contacts[0])


def test_box_much_thinner_than_the_cutoff_is_answered_like_native():
    _assert_thin_agrees(load_rve(example_rve_path()), THIN_EXAMPLE)


@pytest.mark.slow
def test_thin_box_with_a_million_contacts_is_answered_like_native():
    _assert_thin_agrees(load_rve(example_rve_path()), ["1,0,0,1e-4"])


@pytest.mark.slow
def test_thin_boxes_of_the_default_rve_are_answered_like_native():
    from coupler.rve import default_rve_path

    _assert_thin_agrees(load_rve(default_rve_path()), ["1e4,0,0,1e-4"])


def test_thin_box_plan_keeps_lammps_bin_ratio_or_goes_all_pairs():
    """The plan alone (no LAMMPS): bins at most BIN_TO_EXTENT x the thinnest extent, and
    an all-pairs search where such bins would be too many; a normal box keeps its own."""
    rve = load_rve(example_rve_path())
    L = rve.cell[0, 0]
    skin, c0 = 0.1 * 2 * rve.radii.max(), 2 * rve.radii.max()
    h = np.stack([L * np.diag([5e-4, 2.0]), L * np.eye(2), L * np.diag([1e4, 1e-4])])
    plan = lammps_limits.neighbour_plan(h, rve.radii, rve.volume, skin, c0 + skin, 1)
    assert plan.plain_binsize[1] == 0.0
    assert 0.0 < plan.plain_binsize[0] <= (1 + 1e-12) * lammps_limits.BIN_TO_EXTENT * 5e-4 * L
    assert plan.plain_binsize[2] == lammps_limits.NSQ


# -- exactly touching contacts and small overlaps (issue 9 items 4, 5) --------


def touching_lattice(nx=4, ny=4, a=1e-3):
    """A triangular lattice of discs of radius a/2: every neighbour pair has eps = 0 at F = I."""
    from test_native import triangular_lattice

    return triangular_lattice(nx, ny, a, 0.5 * a, 2.8e7)


LATTICE_SHEARS = [
    (f"shear {i}{j} gamma={g}", np.eye(2) + g * np.eye(2)[:, [i - 1]] @ np.eye(2)[[j - 1]])
    for g in (0.1, 0.3, 1.0, 1.3, 2.5)
    for i, j in ((1, 2), (2, 1))
]


def test_exactly_touching_lattice_passes_the_crosscheck():
    rve = touching_lattice()
    cases = battery(2) + LATTICE_SHEARS
    with NativeEngine(rve) as native, LammpsEngine(rve) as lammps:
        rows = crosscheck(native, lammps, cases)
    bad = [f"{r.label}: {r.contacts_a}/{r.contacts_b} {r.worst():.1e}" for r in rows if r.worst()]
    assert max(r.worst() for r in rows) <= 1e-10, bad
    by_label = {r.label: r for r in rows}
    assert by_label["identity"].contacts_a == 3 * 16  # every neighbour pair touches exactly


def test_crosscheck_cli_passes_on_a_lattice(tmp_path, capsys):
    from coupler.rve import save_rve

    path = save_rve(touching_lattice(), tmp_path / "lattice.h5")
    assert main(["rve", "crosscheck", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["passed"]


@pytest.mark.parametrize("overlap", [1e-9, 1e-14])
def test_small_overlaps_stay_within_the_stated_round_off_bound(overlap):
    rve = touching_lattice()
    c, s = np.cos(0.3), np.sin(0.3)  # rotated: LAMMPS works in a frame of its own
    F = (1.0 - overlap) * np.array([[c, -s], [s, c]])  # every contact: eps = overlap (r_i + r_j)
    with NativeEngine(rve) as native, LammpsEngine(rve) as lammps:
        (row,) = crosscheck(native, lammps, [("small overlap", F)])
        cs = native.contacts(F)
        P = native.evaluate(F).first_piola[0]
    W_ref, P_ref, A_ref, n_ref = brute_force_response(
        rve.positions, rve.radii, rve.cell, rve.kn, F, 2
    )
    assert row.contacts_a == row.contacts_b == n_ref
    # the force scale (kn/V) sum (r_i + r_j) |L|: P if every overlap were its radius sum
    rsum = cs.overlap + np.linalg.norm(cs.current_branch, axis=1)
    force_scale = rve.kn / rve.volume * np.sum(rsum * np.linalg.norm(cs.branch, axis=1))
    # any eps = r_i + r_j - |l| cancels: native and brute force agree to round-off of it
    assert np.max(np.abs(P - P_ref)) <= 1e-15 * force_scale
    assert row.first_piola > 1e-10  # LAMMPS alone would fail the default tolerance ...
    assert row.worst() <= 1e-10  # ... but stays within the bound,
    assert row.first_piola_bound * np.max(np.abs(P)) <= 1e-13 * force_scale  # round-off too


@pytest.mark.parametrize("scale", [1e-9, 1e-30])
def test_a_cell_of_picometres_is_answered_as_natively(scale):
    """Failed before the fix: "Domain too large for neighbor bins" (exit 1) for cell edges of
    8e-12 m and less: bins of half the cutoff, 6e-13 m, counted 1.6e12 along the 1 m z slab
    of the 2D box.  Such an RVE is now searched all-pairs (neighbor nsq), affine and relaxed."""
    base = load_rve(example_rve_path())
    rve = RVE(scale * base.positions, scale * base.radii, scale * base.cell, base.kn)
    F = np.stack([0.95 * np.eye(2), F_SHEARED])
    with NativeEngine(rve) as native, LammpsEngine(rve) as lammps:
        assert_same_response(lammps.evaluate(F), native.evaluate(F))
    relaxed = {}
    for name in ("native", "lammps"):
        with make_engine(name, rve, kinematics="relaxed") as engine:
            relaxed[name] = engine.evaluate(0.95 * np.eye(2), tangent=False).first_piola[0]
    assert relative_deviation(relaxed["lammps"], relaxed["native"]) <= 1e-8
