"""Tensor conventions (coupler.tensors): round trips and closed forms."""

import numpy as np

from coupler.tensors import (
    cauchy_from_first_piola,
    cauchy_from_pressure,
    first_piola_from_cauchy,
    qr_positive,
    rotate_first_piola,
    rotate_tangent,
    smallest_singular_value,
    von_mises,
)


def test_smallest_singular_value_closed_form_matches_svd():
    rng = np.random.default_rng(0)
    F = rng.standard_normal((500, 2, 2))
    F[0] = np.diag([1e-9, 1.0])
    F[1] = 3.0 * np.eye(2)
    ref = np.linalg.svd(F, compute_uv=False)[:, -1]
    np.testing.assert_allclose(smallest_singular_value(F), ref, rtol=1e-13, atol=1e-300)
    F3 = rng.standard_normal((5, 3, 3))
    np.testing.assert_allclose(
        smallest_singular_value(F3), np.linalg.svd(F3, compute_uv=False)[:, -1], rtol=1e-14
    )


def test_smallest_singular_value_of_huge_and_tiny_F_does_not_overflow():
    """Failed before the fix: |F|^4 overflowed, so sigma_min(1e308 I) came out 0 (and the
    relaxed engine said "stretch_limit must be > 0"), and underflowed below |F| ~ 1e-75."""
    F = np.array([1e308 * np.eye(2), 1e100 * np.diag([1.0, 3.0]), 1e-100 * np.diag([1.0, 2.0])])
    ref = np.array([1e308, 1e100, 1e-100])
    np.testing.assert_allclose(smallest_singular_value(F), ref, rtol=1e-14)


def test_cauchy_piola_round_trip():
    rng = np.random.default_rng(1)
    F = np.eye(2) + 0.2 * rng.standard_normal((4, 2, 2))
    sigma = rng.standard_normal((4, 2, 2))
    sigma = sigma + sigma.transpose(0, 2, 1)
    P = first_piola_from_cauchy(F, sigma)
    np.testing.assert_allclose(cauchy_from_first_piola(F, P), sigma, rtol=1e-12, atol=1e-13)


def test_pressure_sign_and_order():
    p = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    s2 = cauchy_from_pressure(p, 2)
    assert np.array_equal(s2, -np.array([[1.0, 4.0], [4.0, 2.0]]))
    s3 = cauchy_from_pressure(p, 3)
    assert np.array_equal(s3, -np.array([[1.0, 4.0, 5.0], [4.0, 2.0, 6.0], [5.0, 6.0, 3.0]]))


def test_qr_positive_gives_rotation_and_upper_triangle():
    rng = np.random.default_rng(2)
    M = np.eye(3) + 0.3 * rng.standard_normal((3, 3))
    M = M if np.linalg.det(M) > 0 else -M
    Q, h = qr_positive(M)
    np.testing.assert_allclose(Q @ h, M, atol=1e-14)
    assert np.all(np.diag(h) > 0) and np.allclose(np.tril(h, -1), 0)
    np.testing.assert_allclose(Q.T @ Q, np.eye(3), atol=1e-14)
    assert np.isclose(np.linalg.det(Q), 1.0)


def test_rotations_compose_and_invert():
    rng = np.random.default_rng(3)
    t = 0.7
    Q = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    P = rng.standard_normal((2, 2))
    A = rng.standard_normal((2, 2, 2, 2))
    np.testing.assert_allclose(rotate_first_piola(Q.T, rotate_first_piola(Q, P)), P, atol=1e-14)
    np.testing.assert_allclose(rotate_tangent(Q.T, rotate_tangent(Q, A)), A, atol=1e-13)


def test_von_mises_of_plane_states():
    assert np.isclose(von_mises(np.diag([-1.0, -1.0])), 1.0)  # embedded with sigma_33 = 0
    assert np.isclose(von_mises(np.array([[0.0, 1.0], [1.0, 0.0]])), np.sqrt(3.0))
    assert np.isclose(von_mises(-2.0 * np.eye(3)), 0.0)
