"""Contact fabric on the sphere (rve_gen/fabric.py, 3D): the cap density's normalisation
and closed form, the fabric deviator, Bingham's isotropy test on constructed normal sets,
and the isotropy check on a packed 3D RVE against the same RVE compressed."""

import numpy as np
import pytest
from scipy.special import eval_legendre

from rve_gen.fabric import (
    ISOTROPY_LEVEL,
    fabric_deviator,
    fabric_tensor,
    fibonacci_directions,
    isotropy_test,
    nonuniformity_sphere,
    nonuniformity_sphere_per_angle,
    sphere_density,
)

GRID = fibonacci_directions(4000)


def zonal(b, m):
    """m normals following E(n) = (1 + b P2(n_z)) / 4π on the hemisphere, by quantiles of
    n_z and golden-angle azimuths (deterministic, nearly noise-free)."""
    z = np.linspace(0.0, 1.0, 200_001)
    cdf = z + 0.5 * b * (z**3 - z)  # ∫_0^z (1 + b P2) dz, = 1 at z = 1
    nz = np.interp((np.arange(m) + 0.5) / m, cdf, z)
    phi = np.pi * (3.0 - np.sqrt(5.0)) * np.arange(m)
    s = np.sqrt(1.0 - nz**2)
    return np.stack([s * np.cos(phi), s * np.sin(phi), nz], axis=1)


def test_single_contact_density_is_two_caps():
    n = np.array([[0.0, 0.0, 1.0]])
    alpha = np.radians(20.0)
    m = np.concatenate([GRID, -GRID])
    rho = sphere_density(n, 20.0, m)
    inside = np.abs(m[:, 2]) >= np.cos(alpha)
    np.testing.assert_allclose(rho[inside], 1.0 / (2.0 * 2.0 * np.pi * (1.0 - np.cos(alpha))))
    assert np.all(rho[~inside] == 0.0)


@pytest.mark.parametrize("angle", [10.0, 20.0, 30.0])
def test_density_integrates_to_one_and_is_centrally_symmetric(angle):
    n = np.random.default_rng(1).standard_normal((300, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    rho = sphere_density(n, angle, GRID)
    assert 2.0 * np.pi * np.mean(rho) == pytest.approx(0.5, abs=3e-3)  # the hemisphere
    np.testing.assert_array_equal(rho, sphere_density(n, angle, -GRID))


@pytest.mark.parametrize("b", [0.0, 0.5, -0.6])
def test_zonal_density_matches_the_funk_hecke_closed_form(b):
    n = zonal(b, 20_000)
    for angle in (10.0, 20.0, 30.0):
        c = np.cos(np.radians(angle))
        g = (c - eval_legendre(3, c)) / (5.0 * (1.0 - c))
        expected = 1.0 + b * g * eval_legendre(2, GRID[:, 2])
        got = 4.0 * np.pi * sphere_density(n, angle, GRID)
        assert np.sqrt(np.mean((got - expected) ** 2)) < 0.02
    # the fabric of E: Φ_zz = 1/3 + 2b/15, a_zz = b (a = 15/2 dev Φ, E = (1 + a_ij n_i n_j)/4π
    # with a = b/2 diag(-1, -1, 2) up to its isotropic part: b P2 = b (3 n_z^2 - 1) / 2)
    np.testing.assert_allclose(fabric_deviator(n), 0.5 * b * np.diag([-1.0, -1.0, 2.0]) * 1.0,
                               atol=2e-3)  # fmt: skip
    delta = nonuniformity_sphere_per_angle(n)
    assert (delta < 0.02).all() if b == 0.0 else (delta[0] > delta[2] > 0.1 * abs(b))


def test_bingham_test_tells_isotropic_from_anisotropic_normal_sets():
    rng = np.random.default_rng(7)
    iso = rng.standard_normal((3000, 3))
    iso /= np.linalg.norm(iso, axis=1)[:, None]
    S, p = isotropy_test(iso)
    assert p > ISOTROPY_LEVEL
    np.testing.assert_allclose(fabric_tensor(iso), np.eye(3) / 3.0, atol=0.02)
    weak = zonal(0.3, 3000)  # a 30 % P2 modulation, as many contacts as a 1000-sphere RVE
    assert isotropy_test(weak)[1] < 1e-6
    # S is χ²(5) for independent uniform normals: its mean over many sets is 5
    stats = [isotropy_test(_uniform(rng, 500))[0] for _ in range(400)]
    assert np.mean(stats) == pytest.approx(5.0, abs=0.5)


def _uniform(rng, m):
    n = rng.standard_normal((m, 3))
    return n / np.linalg.norm(n, axis=1)[:, None]


def test_wider_angle_smooths_a_rough_density():
    n = _uniform(np.random.default_rng(0), 100)
    d = nonuniformity_sphere_per_angle(n)
    assert d[0] > d[1] > d[2] and nonuniformity_sphere(n) > 0.3


@pytest.fixture(scope="module")
def default_3d():
    from coupler import data
    from coupler.rve import load_rve

    return load_rve(data.path("default_rve_3d.h5"))


def test_the_default_3d_rve_is_isotropic_and_its_sheared_state_is_not(default_3d):
    """The isotropy check on the shipped 3D RVE (packed isotropically at p0): Bingham's
    p-value above ISOTROPY_LEVEL; the same RVE under the affine isochoric axial
    compression F = diag(1 + e/2, 1 + e/2, 1 - e), e = 5e-4 (the lateral contacts open,
    new ones close along z: about seven times the mean overlap) fails it.  A pure axial
    compression diag(1, 1, 0.999) would not: it adds ~80 contacts near z to the 935 and
    opens none, and the fabric stays as isotropic as the packing's (p ~ 0.9)."""
    from workflows.studies.fabric_3d import normals_at

    n = normals_at(default_3d, np.eye(3))
    assert len(n) > 900
    assert isotropy_test(n)[1] > ISOTROPY_LEVEL
    e = 5e-4
    sheared = normals_at(default_3d, np.diag([1.0 + 0.5 * e, 1.0 + 0.5 * e, 1.0 - e]))
    S, p = isotropy_test(sheared)
    assert p < 1e-6, (S, p)
    assert fabric_deviator(sheared)[2, 2] > 0.5  # more normals along the axis
