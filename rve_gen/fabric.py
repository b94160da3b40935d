"""Contact fabric: the contact normal density function, a uniformity measure, the fabric tensor.

2D (discs) first; the 3D counterparts on the sphere (the cap density, its non-uniformity,
the fabric deviator and Bingham's isotropy test) are in the section "3D: the sphere" below.

Contact normal density with an angle of influence α (the paper's Fig. 3,
after Miehe et al.).  Every contact c contributes its unit normal n_c
(docs/theory.md (5)) *and* -n_c, at polar angles θ_c and θ_c + π.  A normal at angle
θ_n influences every direction θ within the angle of influence,
``|θ - θ_n| <= α`` (angles wrapped to (-π, π]), with the box kernel
``K_α(Δ) = 1 / (2α)`` there and 0 elsewhere.  For C contacts::

    ρ_α(θ) = (1 / 2C) Σ_c [K_α(θ - θ_c) + K_α(θ - θ_c - π)]      [1/rad]

so that ``∫ ρ_α dθ = 1`` over ``[0, 2π)``, ``ρ_α(θ + π) = ρ_α(θ)``, and an
isotropic fabric has ``ρ_α = 1 / 2π``.  A wider α smooths ρ (the paper's
10°, 20°, 30°).

Uniformity.  The *non-uniformity* of one angle of influence is the RMS
relative deviation from the isotropic density,
``δ_α = sqrt( (1/2π) ∫ (2π ρ_α(θ) - 1)² dθ )``, evaluated on a uniform grid
of ``GRID`` directions; the scalar measure of an RVE is the RMS over the
angles 10°, 20°, 30°: ``δ = sqrt(mean_α δ_α²)``.  0 is perfectly uniform.
For ``E(θ) = (1 + a cos 2θ) / 2π`` and many contacts,
``δ_α = (a/√2) sin(2α) / (2α)`` (closed form used in the tests).

Fabric tensor ``Φ = (1/C) Σ_c n_c ⊗ n_c`` (tr Φ = 1), and its deviatoric
anisotropy ``a = 2 (λ_max - λ_min)``: in 2D the coefficient of the
Rothenburg-Bathurst fit ``E(θ) = (1 + a cos 2(θ - θ_a)) / 2π``, with θ_a the
direction of the major eigenvector.
"""

from __future__ import annotations

import numpy as np

from coupler.rve import RVE

ANGLES_DEG = (10.0, 20.0, 30.0)  #: the paper's angles of influence
GRID = 720  #: directions of the uniformity integral (0.5° apart)


def normal_angles(normals: np.ndarray) -> np.ndarray:
    """Polar angles of the 2C normals n_c and -n_c, in [0, 2π) [rad]."""
    n = np.asarray(normals, dtype=float)
    theta = np.arctan2(n[:, 1], n[:, 0])
    return np.mod(np.concatenate([theta, theta + np.pi]), 2.0 * np.pi)


def density(normals: np.ndarray, angle_deg: float, theta: np.ndarray) -> np.ndarray:
    """Contact normal density ρ_α(θ) at directions ``theta`` [rad] (module docstring) [1/rad].

    Counts, for every θ, the 2C normal angles inside the closed window
    ``[θ - α, θ + α]`` (periodic), by binary search.
    """
    alpha = np.radians(angle_deg)
    if not 0.0 < alpha < np.pi:
        raise ValueError(f"angle of influence must lie in (0, 180) degrees, got {angle_deg}")
    phi = np.sort(normal_angles(normals))
    two_pi = 2.0 * np.pi
    ext = np.concatenate([phi - two_pi, phi, phi + two_pi])
    t = np.mod(np.asarray(theta, dtype=float), two_pi)
    count = np.searchsorted(ext, t + alpha, side="right") - np.searchsorted(
        ext, t - alpha, side="left"
    )
    return count / (len(phi) * 2.0 * alpha)


def nonuniformity_per_angle(normals: np.ndarray, angles_deg=ANGLES_DEG) -> np.ndarray:
    """δ_α for each angle of influence: RMS of ``2π ρ_α - 1`` over ``GRID`` directions."""
    theta = (np.arange(GRID) + 0.5) * (2.0 * np.pi / GRID)
    return np.array(
        [
            np.sqrt(np.mean((2.0 * np.pi * density(normals, a, theta) - 1.0) ** 2))
            for a in angles_deg
        ]
    )


def nonuniformity(normals: np.ndarray, angles_deg=ANGLES_DEG) -> float:
    """Scalar non-uniformity δ = sqrt(mean_α δ_α²) of a contact network (0 = uniform)."""
    return float(np.sqrt(np.mean(nonuniformity_per_angle(normals, angles_deg) ** 2)))


def fabric_tensor(normals: np.ndarray) -> np.ndarray:
    """``Φ = (1/C) Σ_c n_c ⊗ n_c`` (d, d), trace 1."""
    n = np.asarray(normals, dtype=float)
    return np.einsum("ci,cj->ij", n, n) / len(n)


def anisotropy(normals: np.ndarray) -> tuple[float, float]:
    """Deviatoric anisotropy ``a = 2 (λ_max - λ_min)`` of Φ and the major direction θ_a [rad].

    θ_a is in [0, π) (2D); for 3D only ``a`` is meaningful and θ_a refers to the x-y plane.
    """
    lam, vec = np.linalg.eigh(fabric_tensor(normals))
    major = vec[:, -1]
    return float(2.0 * (lam[-1] - lam[0])), float(np.mod(np.arctan2(major[1], major[0]), np.pi))


def rve_normals(rve: RVE, *, load_bearing: float = 1e-6) -> np.ndarray:
    """Unit normals of the load-bearing contacts of an RVE at F = I (C, d).

    A contact bears load if ``|f_c| > load_bearing * mean |f_c|`` (rattler
    contacts of a relaxed packing carry ~0 force and are left out).
    """
    from coupler.micro import make_engine

    with make_engine("native", rve) as engine:
        cs = engine.contacts(np.eye(rve.dimension))
    f = np.linalg.norm(cs.force, axis=1)
    return cs.normal[f > load_bearing * f.mean()]


# ------------------------------------------------------------------ 3D: the sphere
#
# Contact normal density on the unit sphere with an angle of influence α (the 3D
# counterpart of the 2D rose): every contact contributes n_c and -n_c; a normal
# influences every direction m within the angle α, ``m · n >= cos α``, with the cap
# kernel ``K_α = 1 / (2π (1 - cos α))`` [1/sr] there (the cap's area is 2π (1 - cos α)):
#
#     ρ_α(m) = (1 / 2C) Σ_c [K_α(m, n_c) + K_α(m, -n_c)]      [1/sr]
#
# so that ∫ ρ_α dΩ = 1, ρ_α(-m) = ρ_α(m), and an isotropic fabric has ρ_α = 1/4π.
# For the axisymmetric density E(n) = (1 + b P₂(n_z)) / 4π (P₂ the Legendre polynomial)
# the cap average is (Funk-Hecke) ρ_α = (1 + b g_α P₂(m_z)) / 4π with
# ``g_α = (c - P₃(c)) / (5 (1 - c))``, c = cos α (closed form used in the tests).
#
# Non-uniformity on the sphere: δ_α = RMS of 4π ρ_α - 1 over SPHERE_GRID near-uniform
# directions of a hemisphere (a Fibonacci lattice), and δ = sqrt(mean_α δ_α²).
#
# Fabric tensor Φ (fabric_tensor, trace 1; I/3 if isotropic) and its deviator in the
# second-order density ``E(n) ≈ (1 + a_ij n_i n_j) / 4π``: ``a = 15/2 (Φ - I/3)``
# (fabric_deviator).  Isotropy check (isotropy_test): Bingham's test of uniformity of
# axial data, ``S = 15 C / 2 · |Φ - I/3|²`` (Frobenius), χ² with 5 degrees of freedom
# for C independent uniformly distributed normals; its p-value ``P(χ²₅ >= S)``.

SPHERE_GRID = 2000  #: directions of the hemisphere in the 3D uniformity RMS
ISOTROPY_LEVEL = 0.01  #: the fabric is called anisotropic where Bingham's p-value is below


def fibonacci_directions(k: int) -> np.ndarray:
    """k near-uniform unit directions on the upper hemisphere z > 0 (a Fibonacci lattice:
    equal-area bands in z, golden-angle azimuths) (k, 3)."""
    i = np.arange(k) + 0.5
    z = 1.0 - i / k
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    s = np.sqrt(1.0 - z * z)
    return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=1)


def sphere_density(normals: np.ndarray, angle_deg: float, directions: np.ndarray) -> np.ndarray:
    """Contact normal density ρ_α(m) [1/sr] at unit ``directions`` (m, 3) (comment above)."""
    alpha = np.radians(angle_deg)
    if not 0.0 < alpha < 0.5 * np.pi:
        raise ValueError(f"angle of influence must lie in (0, 90) degrees, got {angle_deg}")
    from scipy.spatial import cKDTree

    n = np.asarray(normals, dtype=float)
    m = np.asarray(directions, dtype=float)
    cos_a = np.cos(alpha)
    # m · n >= cos α  <=>  |m - n| <= 2 sin(α/2) (unit vectors): a ball query on the 2C
    # points n_c, -n_c; the radius is nudged out by a few ulps so that a normal on the
    # cap's rim (m · n = cos α to round-off) counts, as in the closed window of 2D
    tree = cKDTree(np.concatenate([n, -n]))
    radius = 2.0 * np.sin(0.5 * alpha) * (1.0 + 1e-12)
    count = tree.query_ball_point(m, radius, return_length=True)
    return np.asarray(count) / (2.0 * len(n) * 2.0 * np.pi * (1.0 - cos_a))


def nonuniformity_sphere_per_angle(normals: np.ndarray, angles_deg=ANGLES_DEG) -> np.ndarray:
    """δ_α for each angle of influence: RMS of ``4π ρ_α - 1`` over SPHERE_GRID directions."""
    m = fibonacci_directions(SPHERE_GRID)
    return np.array(
        [np.sqrt(np.mean((4.0 * np.pi * sphere_density(normals, a, m) - 1.0) ** 2))
         for a in angles_deg]
    )  # fmt: skip


def nonuniformity_sphere(normals: np.ndarray, angles_deg=ANGLES_DEG) -> float:
    """Scalar non-uniformity δ = sqrt(mean_α δ_α²) on the sphere (0 = uniform)."""
    return float(np.sqrt(np.mean(nonuniformity_sphere_per_angle(normals, angles_deg) ** 2)))


def fabric_deviator(normals: np.ndarray) -> np.ndarray:
    """``a = 15/2 (Φ - I/3)`` (3, 3): E(n) ≈ (1 + a_ij n_i n_j) / 4π (comment above)."""
    phi = fabric_tensor(normals)
    if phi.shape != (3, 3):
        raise ValueError("fabric_deviator: 3D normals (C, 3) are needed")
    return 7.5 * (phi - np.eye(3) / 3.0)


def isotropy_test(normals: np.ndarray) -> tuple[float, float]:
    """Bingham's statistic ``S = 15 C / 2 |Φ - I/3|²`` and its p-value ``P(χ²₅ >= S)``
    (comment above): a p-value below ISOTROPY_LEVEL says the fabric is anisotropic."""
    from scipy.stats import chi2

    n = np.asarray(normals, dtype=float)
    if n.ndim != 2 or n.shape[1] != 3 or len(n) < 2:
        raise ValueError("isotropy_test: at least two 3D normals (C, 3) are needed")
    dev = fabric_tensor(n) - np.eye(3) / 3.0
    S = 7.5 * len(n) * float(np.sum(dev * dev))
    return S, float(chi2.sf(S, 5))
