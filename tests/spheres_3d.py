"""The 3D RVEs of tests/test_micro_3d*.py: jammed periodic sphere packings from LAMMPS
(``rve_gen.packing.generate_rve(..., dimension=3)``, a few seconds each), packed once per
test session."""

from functools import cache

import numpy as np

from rve_gen.packing import generate_rve


@cache
def spheres(n: int, seed: int = 1):
    """A jammed packing of ``n`` spheres at the default p0 (1e5 Pa), kn = 1e5 N/m."""
    return generate_rve(n, seed=seed, dimension=3)


def rotation_3d(angle: float, axis) -> np.ndarray:
    """The rotation by ``angle`` [rad] about ``axis`` (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


#: deformations of the affine and relaxed 3D checks: a simple shear with some compression,
#: an axial (triaxial-like) compression, and a general F with a finite rotation
SHEAR = np.array([[0.998, 4e-3, 0.0], [0.0, 0.999, 1e-3], [0.0, 0.0, 0.997]])
COMPRESSION = np.diag([0.999, 0.999, 0.995])
