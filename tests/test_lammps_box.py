"""The LAMMPS box of a deformed cell (coupler.lammps.box), docs/theory.md (17); no LAMMPS."""

import numpy as np
import pytest

from coupler.lammps.box import lammps_boxes, pairwise_reduction, qr_2d
from coupler.tensors import qr_positive


def shear(gamma, i, j, d=2):
    F = np.eye(d)
    F[i, j] = gamma
    return F


def random_F(n, d, seed):
    rng = np.random.default_rng(seed)
    F = np.eye(d) + 0.6 * rng.standard_normal((n, d, d))
    return F[np.linalg.det(F) > 0.05]


@pytest.mark.parametrize("d", [2, 3])
def test_box_is_an_equivalent_cell(d):
    H = np.diag([1.3, 0.9, 1.1][:d]) + 0.2 * np.eye(d, k=1)
    gammas = np.linspace(-5.0, 5.0, 41)
    F = np.concatenate(
        [
            np.stack([shear(g, 0, 1, d) for g in gammas]),
            np.stack([shear(g, 1, 0, d) for g in gammas]),
            random_F(200, d, seed=3),
        ]
    )
    b = lammps_boxes(F, H)
    # F H M = Q h with Q a proper rotation, h upper triangular with positive diagonal
    assert np.allclose(F @ H @ b.cell_map, b.rotation @ b.h, rtol=0, atol=1e-12)
    QtQ = np.einsum("mji,mjk->mik", b.rotation, b.rotation)
    assert np.allclose(QtQ, np.eye(d), atol=1e-14)
    assert np.allclose(np.linalg.det(b.rotation), 1.0)
    assert np.all(np.tril(b.h, -1) == 0.0)
    assert np.all(np.diagonal(b.h, axis1=1, axis2=2) > 0)
    # M is integer unimodular and its stored inverse is exact
    assert np.all(np.rint(np.linalg.det(b.cell_map)) == 1)
    eye = np.tile(np.eye(d, dtype=int), (len(F), 1, 1))
    assert np.array_equal(b.cell_map @ b.cell_map_inverse, eye)


@pytest.mark.parametrize("d", [2, 3])
def test_simple_shear_of_square_cell_has_no_large_skew(d):
    """LAMMPS warns "skew is large" above 1/2; simple shear of a square cell stays below."""
    H = 0.37 * np.eye(d)
    gammas = np.linspace(-5.0, 5.0, 101)
    F = np.stack([shear(g, i, j, d) for g in gammas for i, j in ((0, 1), (1, 0))])
    b = lammps_boxes(F, H)
    assert np.all(b.skew <= 0.5)
    # the unreduced box of shear 21 would be far past it
    assert np.abs(F[1::2] @ H)[:, 1, 0].max() > 1.0


def test_moderate_deformations_keep_the_reference_cell():
    H = np.diag([1.0, 1.0])
    F = np.array([np.eye(2), np.eye(2) + 1e-6, np.diag([1.0, 0.8]), [[0.9, 0.4], [0.0, 1.0]]])
    b = lammps_boxes(F, H)
    assert np.array_equal(b.cell_map, np.tile(np.eye(2, dtype=int), (4, 1, 1)))


@pytest.mark.parametrize("d", [2, 3])
def test_reduced_bases_cannot_be_shortened_pairwise(d):
    C = random_F(100, d, seed=5) @ np.diag([1.0, 3.0, 0.5][:d])
    B = C @ pairwise_reduction(C)
    for p in range(d):
        for q in range(d):
            if p != q:
                dot = np.abs(np.einsum("mi,mi->m", B[:, :, p], B[:, :, q]))
                assert np.all(
                    dot <= 0.5 * np.einsum("mi,mi->m", B[:, :, p], B[:, :, p]) * (1 + 1e-12)
                )


def test_each_box_depends_on_its_own_F_only():
    H = np.array([[1.0, 0.3], [0.0, 0.8]])
    F = random_F(30, 2, seed=7)
    b = lammps_boxes(F, H)
    for m in (0, 7, len(F) - 1):
        one = lammps_boxes(F[m : m + 1], H)
        assert np.array_equal(one.h[0], b.h[m])
        assert np.array_equal(one.rotation[0], b.rotation[m])
        assert np.array_equal(one.cell_map[0], b.cell_map[m])


def test_closed_form_2d_qr_matches_lapack():
    C = random_F(200, 2, seed=11) @ np.array([[1.0, 0.4], [0.0, 0.7]])
    Q, h = qr_2d(C)
    Qr, hr = qr_positive(C)
    assert np.allclose(Q, Qr, rtol=0, atol=1e-14)
    assert np.allclose(h, hr, rtol=0, atol=1e-14)
    assert np.allclose(Q @ h, C, rtol=0, atol=1e-14)
    assert np.all(h[:, 1, 0] == 0.0) and np.all(np.diagonal(h, axis1=1, axis2=2) > 0)
