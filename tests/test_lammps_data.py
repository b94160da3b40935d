"""LAMMPS data files through LAMMPS (coupler/lammps/data.py): round trips against
LAMMPS's own write_data, dimension and kn where the file lacks them, content
detection, the general (rotated) cell, ``rve convert`` and one-line errors."""

import json
import subprocess
import sys

import numpy as np
import pytest

from coupler.errors import InputError
from coupler.lammps.data import read_lammps_data, write_lammps_data
from coupler.micro import make_engine
from coupler.rve import RVE, example_rve_path, load_rve, save_rve
from coupler.tensors import qr_positive
from workflows.cli import main

pytestmark = pytest.mark.lammps
ULP = np.finfo(float).eps  # LAMMPS writes 16 significant digits: round trip to ~1 ulp


@pytest.fixture()
def rve():
    return load_rve(example_rve_path())


def _close(a, b, scale):
    np.testing.assert_allclose(a, b, rtol=0, atol=4 * ULP * scale)


def lammps_write_data(path, dimension, box, x, diameters, tilt=(0.0, 0.0, 0.0)):
    """A data file written by a plain LAMMPS session (no title of ours, no kn)."""
    from coupler.lammps.runtime import open_lammps

    lmp = open_lammps()
    try:
        lo_z, hi_z = (-0.5, 0.5) if dimension == 2 else (0.0, box[2])
        for cmd in (
            "units si", f"dimension {dimension}", "boundary p p p", "atom_style sphere",
            "atom_modify map array sort 0 0.0",
            f"region box prism 0 {box[0]!r} 0 {box[1]!r} {lo_z!r} {hi_z!r} "
            f"{tilt[0]!r} {tilt[1]!r} {tilt[2]!r} units box",
            "create_box 1 box",
        ):  # fmt: skip
            lmp.command(cmd)
        for k, (xk, dk) in enumerate(zip(np.asarray(x).tolist(), diameters, strict=True)):
            lmp.command(f"create_atoms 1 single {xk[0]!r} {xk[1]!r} {xk[2]!r} units box")
            lmp.command(f"set atom {k + 1} diameter {dk!r}")
        lmp.command(f'write_data "{path}"')
    finally:
        lmp.close()
    return path


def test_round_trip_through_write_data_keeps_the_rve(rve, tmp_path):
    path = write_lammps_data(rve, tmp_path / "rve.data")
    assert path.read_text().startswith("granular-twoscale RVE kn=")
    assert "via write_data" in path.read_text().splitlines()[0]  # LAMMPS wrote it
    back = read_lammps_data(path)
    assert back.dimension == 2 and back.kn == rve.kn and back.n_particles == rve.n_particles
    L = np.abs(rve.cell).max()
    _close(back.positions, rve.positions, L)
    _close(back.radii, rve.radii, rve.radii.max())
    assert np.array_equal(back.cell, rve.cell)
    with make_engine("native", rve) as a, make_engine("native", back) as b:
        F = np.array([[0.97, 0.02], [-0.01, 0.98]])
        ra, rb = a.evaluate(F, tangent=True), b.evaluate(F, tangent=True)
    assert ra.contacts[0] == rb.contacts[0]
    np.testing.assert_allclose(rb.first_piola, ra.first_piola, rtol=1e-12, atol=0)


def test_a_2d_file_by_lammps_write_data_reads_as_2d_with_kn_given(tmp_path):
    x = np.array([[0.1, 0.2, 0.0], [0.55, 0.6, 0.0], [0.8, 0.15, 0.0]]) * 1e-3
    path = lammps_write_data(tmp_path / "data.lammps", 2, (1e-3, 0.9e-3), x, [4e-4, 5e-4, 3e-4])
    with pytest.raises(InputError, match="no contact stiffness.*--kn"):
        load_rve(path)  # LAMMPS's title carries no kn
    back = load_rve(path, kn=2.8e7)  # "data.lammps": by content, not by name
    assert back.dimension == 2 and back.metadata["dimension_from"] == "plane layer"
    np.testing.assert_array_equal(back.cell, [[1e-3, 0.0], [0.0, 0.9e-3]])  # not a 1 m slab
    _close(back.positions, x[:, :2], 1e-3)
    _close(back.radii, [2e-4, 2.5e-4, 1.5e-4], 1e-3)
    assert load_rve(path, kn=1.0, dimension=3).dimension == 3  # --dimension wins


def test_a_3d_file_by_lammps_write_data_reads_as_3d(tmp_path):
    x = np.array([[0.1, 0.2, 0.3], [0.55, 0.6, 0.7]])
    path = lammps_write_data(tmp_path / "d3", 3, (1.0, 1.1, 1.2), x, [0.4, 0.5], (0.1, 0.05, 0.2))
    back = load_rve(path, kn=5.0)
    assert back.dimension == 3 and back.kn == 5.0
    np.testing.assert_array_equal(back.cell, [[1.0, 0.1, 0.05], [0.0, 1.1, 0.2], [0, 0, 1.2]])
    _close(back.positions, x, 1.2)
    with pytest.raises(InputError, match="2D RVE needs every z = 0"):
        load_rve(path, kn=5.0, dimension=2)


def test_atoms_outside_the_box_are_wrapped_by_read_data(tmp_path, rve):
    path = write_lammps_data(rve, tmp_path / "r.data")
    lines = path.read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if line.startswith("1 1 "))
    parts = lines[k].split()
    L = float(rve.cell[0, 0])
    parts[4] = repr(float(parts[4]) + 3 * L)  # three periods out in x (image flags 0)
    lines[k] = " ".join(parts)
    path.write_text("\n".join(lines) + "\n")
    back = load_rve(path)
    _close(back.positions[0], rve.positions[0], 4 * L)


def _rotation(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def test_a_general_cell_round_trips_up_to_its_rotation(tmp_path):
    """H not upper triangular: written as H = Q h, positions Q^T X; W equal, and
    P' = Q^T P Q, A'_{iJkL} = Q_ai Q_bJ Q_ck Q_dL A_abcd for F' = Q^T F Q."""
    base = load_rve(example_rve_path())
    R = _rotation(0.7)
    H = R @ np.array([[1.0, 0.25], [0.0, 1.1]]) @ base.cell
    X = (np.linalg.solve(base.cell, base.positions.T).T) @ H.T
    rve = RVE(X, base.radii, H, base.kn)
    back = read_lammps_data(write_lammps_data(rve, tmp_path / "g.data"))
    Q, h = qr_positive(H)
    assert back.cell[1, 0] == 0.0
    _close(back.cell, h, np.abs(h).max())
    F = np.array([[0.96, 0.03], [-0.02, 0.99]])
    Fp = Q.T @ F @ Q
    with make_engine("native", rve) as a, make_engine("native", back) as b:
        ra, rb = a.evaluate(F, tangent=True), b.evaluate(Fp, tangent=True)
    assert ra.contacts[0] == rb.contacts[0] > 0
    np.testing.assert_allclose(rb.energy, ra.energy, rtol=1e-12)
    P_rot = Q.T @ ra.first_piola[0] @ Q
    scale = np.abs(ra.first_piola).max()
    np.testing.assert_allclose(rb.first_piola[0], P_rot, rtol=0, atol=1e-11 * scale)
    A_rot = np.einsum("ai,bJ,ck,dL,abcd->iJkL", Q, Q, Q, Q, ra.tangent[0])
    np.testing.assert_allclose(rb.tangent[0], A_rot, rtol=0, atol=1e-11 * np.abs(A_rot).max())


def test_the_lammps_engine_agrees_on_the_rotated_file(tmp_path):
    base = load_rve(example_rve_path())
    H = _rotation(-0.4) @ base.cell
    X = np.linalg.solve(base.cell, base.positions.T).T @ H.T
    rve = RVE(X, base.radii, H, base.kn)
    back = load_rve(write_lammps_data(rve, tmp_path / "g.data"))
    Q, _ = qr_positive(H)
    F = np.array([[0.97, 0.01], [0.02, 0.98]])
    with make_engine("native", rve) as a, make_engine("lammps", back) as b:
        Pa = a.evaluate(F, tangent=False).first_piola[0]
        Pb = b.evaluate(Q.T @ F @ Q, tangent=False).first_piola[0]
    np.testing.assert_allclose(Pb, Q.T @ Pa @ Q, rtol=0, atol=1e-10 * np.abs(Pa).max())


def test_hdf5_is_told_by_content_not_by_name(rve, tmp_path):
    h5 = save_rve(rve, tmp_path / "rve.data")  # HDF5 under a data-file name
    assert load_rve(h5).n_particles == rve.n_particles
    data = write_lammps_data(rve, tmp_path / "rve.h5")  # and the other way round
    assert load_rve(data).metadata["dimension_from"] == "title"
    assert load_rve(h5, kn=3.0).kn == 3.0 and load_rve(h5, kn=3.0).metadata["kn_in_file"] == rve.kn
    with pytest.raises(InputError, match="a 2D RVE, not 3D"):
        load_rve(h5, dimension=3)


BAD = [
    (b"\x00\x01binary junk", "binary content"),
    ("not hdf5 and not a data file\n", "no Atoms section"),
    (
        "t kn=1 dimension=2\n\n2 atoms\n1 atom types\n0 1 xlo xhi\n0 1 ylo yhi\n-0.5 0.5 zlo zhi"
        "\n\nAtoms # sphere\n\n1 1 0.2 1.0 0.1 0.1 0.0\n",
        "LAMMPS cannot read it",
    ),
    (
        "t kn=1\n\n1 atoms\n1 atom types\n0 1 xlo xhi\n0 1 ylo yhi\n0 1 zlo zhi\n\n"
        "Atoms # atomic\n\n1 1 0.1 0.1 0.1\n",
        "atom_style 'atomic'",
    ),
    (
        "t kn=1\n\n1 atoms\n1 atom types\n0 1 xlo xhi\n0 1 ylo yhi\n0 1 zlo zhi\n\n"
        "Atoms # sphere\n\n1 1 0.2 1.0 1e12 0.5 0.5\n",
        "1000 box lengths",  # read_data would loop 1e12 times to wrap it
    ),
    (
        "t kn=1\n\n1 atoms\n1 atom types\n0 1 xlo xhi\n0 1 ylo yhi\n0 1 zlo zhi\n\n"
        "Atoms # sphere\n\n1 1 0.2 1.0 inf 0.5 0.5\n",
        "must be finite",
    ),
    (
        "t kn=1\n\n1 atoms\n1 atom types\n0 1 xlo xhi\n0 1 ylo yhi\n0 1 zlo zhi\n\n"
        "Atoms # sphere\n\n1 1 0.0 1.0 0.5 0.5 0.5\n",
        "radii must be > 0",  # a point particle is no RVE
    ),
    (
        "t kn=x\n\n1 atoms\n1 atom types\n0 1 xlo xhi\n0 1 ylo yhi\n0 1 zlo zhi\n\n"
        "Atoms # sphere\n\n1 1 0.2 1.0 0.5 0.5 0.5\n",
        "not a finite number",
    ),
]


@pytest.mark.parametrize("content, message", BAD)
def test_bad_data_files_give_one_line_input_errors(tmp_path, content, message):
    path = tmp_path / "bad.data"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    with pytest.raises(InputError) as err:
        load_rve(path)
    assert message in str(err.value) and "\n" not in str(err.value) and str(path) in str(err.value)


def test_convert_round_trips_hdf5_and_data_from_the_cli(rve, tmp_path, capsys):
    src = save_rve(rve, tmp_path / "in.h5")
    assert main(["rve", "convert", str(src), str(tmp_path / "data.lammps")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["format"] == "lammps" and out["particles"] == rve.n_particles
    assert main(["rve", "convert", str(tmp_path / "data.lammps"), str(tmp_path / "back.h5")]) == 0
    back = load_rve(tmp_path / "back.h5")
    _close(back.positions, rve.positions, np.abs(rve.cell).max())
    assert back.kn == rve.kn and back.dimension == 2


def test_cli_reads_a_plain_lammps_file_with_kn_and_refuses_without(tmp_path):
    x = np.array([[0.1, 0.2, 0.0], [0.55, 0.6, 0.0]])
    path = lammps_write_data(tmp_path / "data.lammps", 2, (1.0, 1.0), x, [0.8, 0.7])

    def cli(*args):
        return subprocess.run(
            [sys.executable, "-m", "workflows.cli", *args], capture_output=True, text=True
        )

    r = cli("rve", "eval", str(path), "--F", "0.9,0,0,0.9", "--kn", "100")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["contacts"] >= 1 and len(out["P"]) == 2  # 2D: a 2x2 P
    r = cli("rve", "eval", str(path), "--F", "0.9,0,0,0.9")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--kn" in r.stderr
    r = cli("rve", "convert", str(path), str(tmp_path / "x.h5"), "--kn", "100")
    assert r.returncode == 0 and load_rve(tmp_path / "x.h5").kn == 100.0


def test_a_slope_scene_takes_a_plain_lammps_file_with_the_scenes_kn(tmp_path):
    from workflows.scenes.slope.run import scene_rve
    from workflows.scenes.slope.scene import load_scene

    x = np.array([[0.1, 0.2, 0.0], [0.55, 0.6, 0.0]])
    path = lammps_write_data(tmp_path / "data.lammps", 2, (1.0, 1.0), x, [0.8, 0.7])
    scene = load_scene(None, {"material.rve": str(path)})  # no kn in the file: the scene's
    rve = scene_rve(scene)
    assert rve.dimension == 2 and rve.kn == scene["material.kn"]


def test_convert_of_a_bad_input_is_one_line_and_makes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.data"
    bad.write_text("junk\n")
    out = tmp_path / "new" / "x.h5"
    assert main(["rve", "convert", str(bad), str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no Atoms section" in err and not out.parent.exists()
    good = save_rve(load_rve(example_rve_path()), tmp_path / "g.h5")
    assert main(["rve", "convert", str(good), str(out), "--to", "lammps"]) == 2
    assert "should not be named .h5" in capsys.readouterr().err and not out.parent.exists()


def _rve_3d():
    rng = np.random.default_rng(4)
    H = np.diag([2.0, 1.8, 1.9])
    return RVE(rng.random((10, 3)) @ H.T, rng.uniform(0.4, 0.5, 10), H, 5.0)


@pytest.mark.parametrize("drop, dimension", [("xlo xhi", 2), ("ylo yhi", 2), ("zlo zhi", 3)])
def test_a_data_file_without_a_box_line_it_needs_is_refused_naming_the_file(
    rve, tmp_path, capsys, drop, dimension
):
    """Failed before the fix: read with LAMMPS's default box, -0.5 to 0.5 m (exit 0)."""
    path = write_lammps_data(rve if dimension == 2 else _rve_3d(), tmp_path / "rve.data")
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(line for line in lines if drop not in line))
    identity = ",".join(f"{v:g}" for v in np.eye(dimension).ravel())
    out = tmp_path / "x.h5"
    for args in (
        ["rve", "eval", str(path), "--F", identity],
        ["rve", "convert", str(path), str(out)],
    ):
        assert main(args) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and str(path) in err and f"no '{drop}' line" in err
    assert not out.exists()


def test_a_2d_data_file_without_its_z_line_reads_as_with_it(rve, tmp_path):
    """z is no part of a 2D RVE: LAMMPS's default z slab is the one written for 2D."""
    path = write_lammps_data(rve, tmp_path / "rve.data")
    full = read_lammps_data(path)
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(line for line in lines if "zlo zhi" not in line))
    flat = read_lammps_data(path)
    assert np.array_equal(flat.positions, full.positions) and np.array_equal(flat.cell, full.cell)


def test_data_files_at_non_ascii_paths_are_read_and_written_leaving_nothing(
    rve, tmp_path, monkeypatch, capsys
):
    """Failed before the fix: LAMMPS's input parser mangles UTF-8 ('ü' reached the file
    system as 0xbc): reading said "'utf-8' codec can't decode byte 0xbc", writing failed."""
    ascii_file = write_lammps_data(rve, tmp_path / "plain.data")
    folder = tmp_path / "uni_ü"
    target = folder / "ü.data"
    assert main(["rve", "convert", str(save_rve(rve, tmp_path / "in.h5")), str(target)]) == 0
    assert target.read_bytes() == ascii_file.read_bytes()
    assert sorted(p.name for p in folder.iterdir()) == ["ü.data"]  # no stray temporary
    back = read_lammps_data(target)
    assert np.array_equal(back.positions, read_lammps_data(ascii_file).positions)
    # the temporary folders LAMMPS writes and reads in, where TMPDIR is not ASCII either
    tmp = tmp_path / "tmp_ü"
    tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp))
    monkeypatch.setattr("tempfile.tempdir", None)
    capsys.readouterr()
    assert main(["rve", "eval", str(target), "--F", "0.95,0,0,0.95", "--engine", "lammps"]) == 0
    with make_engine("native", back) as native:
        expected = native.evaluate(0.95 * np.eye(2)).energy[0]
    assert json.loads(capsys.readouterr().out)["energy"] == pytest.approx(expected, rel=1e-12)
    assert not list(tmp.iterdir()) and sorted(p.name for p in folder.iterdir()) == ["ü.data"]
