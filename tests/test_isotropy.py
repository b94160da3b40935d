"""The isotropy test of the paper's claim (workflows.studies.isotropy): measures and
correlations."""

import numpy as np
import pytest

from coupler.micro import make_engine
from coupler.rve import RVE, save_rve
from workflows.studies import isotropy


def _lattice(kind: str) -> RVE:
    a, R = 1.0e-3, 0.5005e-3  # slightly overlapping neighbours: every lattice contact is on
    if kind == "triangular":
        h = a * np.sqrt(3.0)
        cell = np.array([[a, 0.0], [0.0, h]])
        X = np.array([[0.25 * a, 0.25 * h], [0.75 * a, 0.75 * h]])
    else:
        cell = np.eye(2) * a
        X = np.array([[0.5 * a, 0.5 * a]])
    return RVE(X, np.full(len(X), R), cell, 2.8e7)


def test_triangular_lattice_is_isotropic_and_square_lattice_is_not():
    with make_engine("native", _lattice("triangular")) as eng:
        tri = isotropy.mechanical_anisotropy(eng)
    with make_engine("native", _lattice("square")) as eng:
        sq = isotropy.mechanical_anisotropy(eng)
    assert tri["stiffness"] < 1e-9 and tri["shear"] < 1e-9  # 6-fold symmetry: isotropic A
    # at 10 % compression the nonlinear response is not: x meets neighbours head-on, y at 30°
    assert 0.01 < tri["compression"] < 0.05
    assert sq["stiffness"] > 0.5  # contacts along the axes only: stiff at 0°, soft at 45°
    assert sq["compression"] < 1e-9  # ... but the same in x and y (a 90° symmetry)


def test_directional_moduli_of_an_isotropic_tensor_are_constant():
    d = np.eye(2)
    lam, mu = 2.0, 3.0
    A = (lam * np.einsum("ij,kl->ijkl", d, d)
         + mu * (np.einsum("ik,jl->ijkl", d, d) + np.einsum("il,jk->ijkl", d, d)))  # fmt: skip
    E, G = isotropy.directional_moduli(A)
    np.testing.assert_allclose(E, lam + 2 * mu)
    np.testing.assert_allclose(G, mu)


def test_correlations_per_set_and_over_all(tmp_path):
    rows = [
        {"file": f"n{n}_{k}.h5", "size": n, "nonuniformity": k + n, "fabric_anisotropy": float(k),
         **{m: (k if m == "stiffness" else -k) + n for m in isotropy.MEASURES}}
        for n in (10, 20) for k in range(4)
    ]  # fmt: skip
    corr = isotropy.correlations(rows, "nonuniformity")
    assert corr["N = 10"]["stiffness"] == pytest.approx(1.0)
    assert corr["N = 10"]["shear"] == pytest.approx(-1.0)
    assert set(corr) == {"N = 10", "N = 20", "within sets, pooled", "all"}
    assert corr["within sets, pooled"]["stiffness"] == pytest.approx(1.0)
    assert corr["within sets, pooled"]["shear"] == pytest.approx(-1.0)
    assert "Spearman rank correlation of δ" in isotropy.markdown(rows)


def test_cli_reads_a_set_folder_and_writes_the_tables(tmp_path, capsys):
    for k, kind in enumerate(("triangular", "square")):
        save_rve(_lattice(kind), tmp_path / f"n{k + 1}_0.h5")
    out = tmp_path / "iso.md"
    assert isotropy.main([str(tmp_path), "--out", str(out)]) == 0
    text = out.read_text()
    assert text == capsys.readouterr().out and "n1_0.h5" in text and "n2_0.h5" in text
    assert isotropy.main([str(tmp_path / "missing")]) == 2
