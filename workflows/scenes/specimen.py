"""Volume averages of a specimen's Gauss-point fields, in d = 2 (biaxial scene) and
d = 3 (triaxial scene): one home for what both scenes' analyses compute before their
material point."""

from __future__ import annotations

import numpy as np


def specimen_average(gauss_weight: np.ndarray, F: np.ndarray, P: np.ndarray):
    """Volume averages (d, d) of F and P over the Gauss points, and the Cauchy stress
    of the averages: ``(F_bar, P_bar, sigma_bar = P_bar F_bar^T / det F_bar)`` [-, Pa, Pa].

    F_bar is exactly the specimen's mean deformation (a boundary integral), P_bar the
    nominal stress that the boundary forces carry; for a homogeneous deformation all
    three equal the Gauss points' own.
    """
    d = F.shape[-1]
    w = np.asarray(gauss_weight, dtype=float).reshape(-1)
    Fb = np.einsum("g,gij->ij", w, F.reshape(-1, d, d)) / w.sum()
    Pb = np.einsum("g,gij->ij", w, P.reshape(-1, d, d)) / w.sum()
    return Fb, Pb, Pb @ Fb.T / np.linalg.det(Fb)


def specimen_means(gauss_weight: np.ndarray, steps, P0: np.ndarray):
    """The averages of the reference state (F = I, P = P0 = P(I)) and of ``steps``'
    fields: ``F_mean, P_mean, sigma_mean`` (n + 1, d, d) and the spread max |F - F_mean|
    over the Gauss points (n + 1,)."""
    w = gauss_weight
    d = P0.shape[-1]
    I = np.eye(d)
    fields = [(np.broadcast_to(I, w.shape + (d, d)), np.broadcast_to(P0, w.shape + (d, d)))]
    fields += [(s.F, s.P) for s in steps]
    means = [specimen_average(w, F, P) for F, P in fields]
    F_mean, P_mean, sigma_mean = (np.array([m[k] for m in means]) for k in range(3))
    spread = np.array(
        [np.abs(F.reshape(-1, d, d) - F_mean[k]).max() for k, (F, _) in enumerate(fields)]
    )
    return F_mean, P_mean, sigma_mean, spread
