"""Jammed periodic disc packings at a fixed packing fraction, without LAMMPS.

A quick generator for tests and benchmarks: random centres in a square
periodic cell, radii scaled to the requested solid fraction, then the
harmonic contact energy (docs/theory.md (6)) minimised with L-BFGS at fixed cell.
Above the jamming fraction (about 0.84 for polydisperse discs) the result is
a mechanically stable packing with a positive confining pressure and about
two contacts per particle.  The LAMMPS generator (``rve_gen.packing``) is
the one that prescribes a pressure instead.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize
from scipy.spatial import cKDTree

from coupler.micro.contact import harmonic
from coupler.rve import RVE


def jammed_packing(
    n_particles: int,
    *,
    seed: int,
    packing_fraction: float = 0.86,
    size_ratio: float = 1.4,
    kn: float = 1.0,
    side: float | None = None,
) -> RVE:
    """A jammed 2D packing of ``n_particles`` discs.

    Parameters
    ----------
    n_particles : int
    seed : int
        Seed of the random centres and radii (same seed, same RVE, bitwise).
    packing_fraction : float
        Target solid fraction before relaxation (overlaps counted).
    size_ratio : float
        Radii uniform in ``[1, size_ratio]`` before scaling.
    kn : float
        Contact stiffness stored with the RVE [N/m^2].
    side : float, optional
        Cell side [m]; defaults to ``sqrt(n_particles)``.
    """
    rng = np.random.default_rng(seed)
    side = float(np.sqrt(n_particles)) if side is None else float(side)
    H = np.diag([side, side])
    r = rng.uniform(1.0, size_ratio, n_particles)
    r *= np.sqrt(packing_fraction * side * side / (np.pi * np.sum(r * r)))
    X0 = rng.random((n_particles, 2)) * side
    cut = 2.0 * r.max()

    def energy(flat):
        X = np.mod(flat.reshape(-1, 2), side)
        tree = cKDTree(X, boxsize=side)
        pr = tree.query_pairs(cut, output_type="ndarray")
        d = X[pr[:, 1]] - X[pr[:, 0]]
        d -= side * np.round(d / side)
        dist = np.linalg.norm(d, axis=1)
        eps = harmonic.overlap(r[pr[:, 0]] + r[pr[:, 1]], dist)
        on = eps > 0
        pr, d, dist, eps = pr[on], d[on], dist[on], eps[on]
        # the law at kn = 1: dE/dx_i = -f_c = -force(1, eps) n, dE/dx_j = -dE/dx_i
        g = -(harmonic.force(1.0, eps) / dist)[:, None] * d
        grad = np.zeros_like(X)
        np.add.at(grad, pr[:, 0], g)
        np.add.at(grad, pr[:, 1], -g)
        return harmonic.energy(1.0, 1.0) * float(np.sum(eps * eps)), grad.ravel()

    res = minimize(
        energy,
        X0.ravel(),
        jac=True,
        method="L-BFGS-B",
        options={"maxiter": 20000, "ftol": 1e-16, "gtol": 1e-14, "maxcor": 20},
    )
    X = np.mod(res.x.reshape(-1, 2), side)
    X[X >= side] -= side
    return RVE(
        X,
        r,
        H,
        kn,
        {"generator": "rve_gen.jammed", "seed": seed, "target_packing_fraction": packing_fraction},
    )
