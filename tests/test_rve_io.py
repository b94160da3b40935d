"""The RVE data model: HDF5 layout, LAMMPS data files, validation of bad files."""

import h5py
import numpy as np
import pytest

from coupler.errors import InputError
from coupler.rve import RVE, default_rve_path, example_rve_path, load_rve, save_rve
from coupler.units import datasets_without_units


@pytest.fixture()
def rve():
    return load_rve(example_rve_path())


def write_h5(path, positions, radii, cell, kn=1.0, dimension=2, drop=()):
    with h5py.File(path, "w") as f:
        for name, v in (("positions", positions), ("radii", radii), ("cell", cell)):
            if name not in drop:
                f[name] = v
        if "kn" not in drop:
            f.attrs["kn"] = kn
        if "dimension" not in drop:
            f.attrs["dimension"] = dimension


GOOD = dict(positions=[[0.1, 0.1], [0.5, 0.5]], radii=[0.2, 0.2], cell=np.eye(2))


def test_hdf5_round_trip_is_exact_and_keeps_metadata(rve, tmp_path):
    out = save_rve(RVE(rve.positions, rve.radii, rve.cell, rve.kn, {"seed": 7}), tmp_path / "a.h5")
    back = load_rve(out)
    assert np.array_equal(back.positions, rve.positions)
    assert np.array_equal(back.radii, rve.radii)
    assert np.array_equal(back.cell, rve.cell)
    assert back.kn == rve.kn and back.dimension == 2 and back.metadata["seed"] == 7
    with h5py.File(out) as f:
        assert f["cell"].shape == (2, 2) and f.attrs["dimension"] == 2


@pytest.mark.parametrize("dimension, kn_units", [(2, "N/m^2"), (3, "N/m")])
def test_every_rve_dataset_has_a_unit(tmp_path, dimension, kn_units):
    cell = np.eye(dimension)
    rve = RVE(np.full((2, dimension), 0.25) + [[0.0] * dimension, [0.5] * dimension],
              np.full(2, 0.2), cell, 1.0e3)  # fmt: skip
    out = save_rve(rve, tmp_path / "r.h5")
    assert datasets_without_units(out) == []
    with h5py.File(out) as f:
        assert {n: f[n].attrs["units"] for n in f} == dict.fromkeys(
            ("positions", "radii", "cell"), "m"
        )
        assert f.attrs["kn_units"] == kn_units
    assert "kn_units" not in load_rve(out).metadata


def test_shipped_rves_have_units_on_every_dataset():
    for path in (example_rve_path(), default_rve_path()):
        assert datasets_without_units(path) == [], path.name


def test_saving_twice_gives_identical_bytes(rve, tmp_path):
    a = save_rve(rve, tmp_path / "a.h5").read_bytes()
    b = save_rve(rve, tmp_path / "b.h5").read_bytes()
    assert a == b


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(drop=("positions",)), "missing dataset /positions"),
        (dict(drop=("radii",)), "missing dataset /radii"),
        (dict(drop=("kn",)), "missing attribute kn"),
        (dict(drop=("dimension",)), "missing attribute dimension"),
        (dict(radii=[0.2, -0.1]), "radii must be > 0"),
        (dict(radii=[0.2, 0.2, 0.2]), "radii must have shape"),
        (dict(positions=[[0.1, np.nan], [0.5, 0.5]]), "positions contains NaN"),
        (dict(positions=[[0.1, 0.1, 0.1], [0.5, 0.5, 0.5]]), "positions must have shape"),
        (dict(cell=[[1.0, 2.0], [0.5, 1.0]]), "cell is singular"),
        (dict(cell=np.eye(3)), "/cell must have shape"),
        (dict(positions=[[0.1, 0.1], [1.1, 0.1]]), "particles 0 and 1 share a centre"),
        (dict(kn=-1.0), "kn must be a positive"),
        (dict(kn=1.7e308), "kn must be a positive number of at most 1e+100"),
        (dict(dimension=4), "dimension must be 2 or 3"),
    ],
)
def test_bad_hdf5_files_give_one_line_errors_naming_the_field(tmp_path, change, message):
    args = {**GOOD, **change}
    path = tmp_path / "bad.h5"
    write_h5(
        path,
        args["positions"],
        args["radii"],
        args["cell"],
        args.get("kn", 1.0),
        args.get("dimension", 2),
        args.get("drop", ()),
    )
    with pytest.raises(InputError) as err:
        load_rve(path)
    text = str(err.value)
    assert message in text and str(path) in text and "\n" not in text


def test_unreadable_and_missing_files(tmp_path):
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"\x89HDF\r\n\x1a\n" + b"truncated")  # HDF5 signature, no HDF5 inside
    with pytest.raises(InputError, match="not a readable HDF5 file"):
        load_rve(junk)
    with pytest.raises(InputError, match="no such file"):
        load_rve(tmp_path / "absent.h5")


def _unwrapped(rve, seed=3):
    """``rve`` with every particle moved by a random lattice vector (as other tools write)."""
    n = np.random.default_rng(seed).integers(-3, 4, size=(rve.n_particles, rve.dimension))
    return rve.positions + n @ rve.cell.T


def test_positions_outside_the_cell_are_wrapped_on_load_with_the_same_response(rve, tmp_path):
    from coupler.micro import make_engine

    path = tmp_path / "unwrapped.h5"
    write_h5(path, _unwrapped(rve), rve.radii, rve.cell, rve.kn)
    back = load_rve(path)
    frac = np.linalg.solve(back.cell, back.positions.T).T
    assert np.all(frac >= 0.0) and np.all(frac < 1.0)
    np.testing.assert_allclose(back.positions, rve.positions, rtol=0, atol=1e-15)
    F = np.array([[0.9, 0.2], [-0.1, 0.85]])
    with make_engine("native", rve) as a, make_engine("native", back) as b:
        ra, rb = a.evaluate(F), b.evaluate(F)
    assert ra.contacts[0] == rb.contacts[0] > 0
    for x, y in ((ra.first_piola, rb.first_piola), (ra.tangent, rb.tangent)):
        assert np.max(np.abs(x - y)) <= 1e-12 * np.max(np.abs(x))


def test_wrapping_by_exact_lattice_vectors_gives_bitwise_the_wrapped_rve(tmp_path):
    H = np.array([[2.0, 0.5], [0.0, 1.0]])
    X = np.array([[0.25, 0.5], [1.5, 0.75], [1.0, 0.25]])
    shifted = X + np.array([[2, -1], [-3, 0], [0, 4]]) @ H.T  # exact in binary
    write_h5(tmp_path / "a.h5", shifted, [0.3, 0.3, 0.3], H)
    assert np.array_equal(load_rve(tmp_path / "a.h5").positions, X)


def test_inside_the_tolerance_band_positions_are_kept_bitwise():
    X = np.array([[-1e-12, 0.5], [0.3, 1.0 + 1e-12]])
    assert np.array_equal(RVE(X, [0.1, 0.1], np.eye(2), 1.0).positions, X)


@pytest.mark.parametrize("shift", [(0, 0), (1, 0), (-2, 3)])
def test_coincident_centres_are_refused_naming_both_particles(shift):
    X = np.array([[0.2, 0.3], [0.6, 0.1], [0.2, 0.3]])
    X[2] += np.array(shift, dtype=float)
    with pytest.raises(InputError, match="particles 0 and 2 share a centre") as err:
        RVE(X, [0.1, 0.1, 0.1], np.eye(2), 1.0)
    assert "\n" not in str(err.value)
