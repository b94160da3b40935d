"""Contact candidates of strongly distorted F, searched in the deformed, lattice-reduced cell.

The reference candidate list (``geometry/candidates.py``) bounds every F by its
smallest stretch: a pair/image can touch only if ``|L| <= (r_i + r_j) /
sigma_min(F)``.  Under simple shear by gamma, ``sigma_min ~ 1/gamma``, and
that ball holds ~gamma^2 times more pair/images than can touch: at gamma = 50
on the 700-disc default RVE the search was refused (3e7 pair/images
expected), and just inside the limit one evaluation took 3 GB and 11 s.

Below a *search floor* of sigma_min (:func:`search_floor`: the smallest
stretch level whose reference list stays within ``REFERENCE_BUDGET``) the
native engine searches each F where LAMMPS does (``lammps/box.py``): in the
deformed cell ``F H``, reduced to ``F H M`` (M integer, det M = 1, the same
lattice), with a k-d tree over the current positions and the few images a
reduced cell needs.  Every pair/image within ``2 r_max (1 + SEARCH_SLACK)``
of the current configuration is found; those with ``|F L| <= (r_i + r_j)(1 +
SEARCH_SLACK)`` are kept, a superset of the contacts (eps >= 0,
docs/theory.md (4)).  Memory and time then follow the pair/images within the
contact distance, ``N rho ball(2 r_max) / 2`` with the current density
``rho = N / (J V)``: F with more than ``geometry.candidates.MAX_CANDIDATES`` of them
(e.g. F = 1e-3 I) are refused (:class:`~coupler.errors.InadmissibleState`).

Bitwise purity (``native.py``): the union over the batch's distorted F is
sorted in the total order of ``geometry.candidates.sorted_candidates`` and each F
visits the prefix up to the largest reach among its own candidates; entries
that do not touch it add exact zeros.  So an F gives the same bits whatever
other F share its batch.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from coupler.errors import InadmissibleState
from coupler.lammps.box import pairwise_reduction
from coupler.micro.contact import keys
from coupler.micro.geometry import candidates as _candidates
from coupler.micro.geometry.candidates import (
    REACH_SLACK,
    Candidates,
    _half_space_images,
    current_branch_vectors,
    search_size,
    sorted_candidates,
)
from coupler.rve import RVE
from coupler.tensors import smallest_singular_value

#: most pair/images of the reference list below which the reference search serves an F
REFERENCE_BUDGET = 1_000_000
#: the reference list serves at least sigma_min >= 1/4 whatever the budget
REFERENCE_STRETCH = 0.25
#: relative margin of the deformed search over the contact distance (round-off)
SEARCH_SLACK = 1e-6
#: ratio of the stretch levels (``geometry.candidates.stretch_level``)
_LEVEL = 0.9


def _ball(radius: float, d: int) -> float:
    return np.pi * radius**2 if d == 2 else 4.0 / 3.0 * np.pi * radius**3


def reference_list_size(rve: RVE, stretch_limit: float) -> float:
    """Expected pair/images of the reference list for ``stretch_limit`` (``build_candidates``)."""
    cut = 2.0 * float(rve.radii.max()) * (1.0 + REACH_SLACK) / stretch_limit
    return 0.5 * rve.n_particles**2 * _ball(cut, rve.dimension) / rve.volume


def search_floor(rve: RVE) -> float:
    """The smallest stretch level (a power of 0.9) the reference list serves.

    The largest of: the level whose list holds at most ``REFERENCE_BUDGET``
    pair/images (or ``geometry.candidates.MAX_CANDIDATES`` if that is smaller), and no
    level above ``REFERENCE_STRETCH``'s, so that ordinary F never leave it.
    """
    budget = min(REFERENCE_BUDGET, _candidates.MAX_CANDIDATES)
    d = rve.dimension
    # reference_list_size scales as s^-d
    needed = (reference_list_size(rve, 1.0) / budget) ** (1.0 / d)
    needed = min(needed, REFERENCE_STRETCH)
    if needed >= 1.0:
        return 1.0
    k = int(np.floor(np.log(needed) / np.log(_LEVEL)))  # _LEVEL**k >= needed
    return float(_LEVEL**k)


def _pairs_of(rve: RVE, F: np.ndarray, index: int):
    """(i, j, reference image) of every pair/image within the search distance under F."""
    X, r, H = rve.positions, rve.radii, rve.cell
    d = rve.dimension
    C = F @ H
    M = pairwise_reduction(C[None])[0]
    B = C @ M  # the reduced deformed cell
    cut = 2.0 * float(r.max()) * (1.0 + SEARCH_SLACK)
    size = search_size(B, len(X), cut)
    why = size.refusal()
    if why is not None:
        smin = float(smallest_singular_value(F[None])[0])
        raise InadmissibleState(
            f"F[{index}] (det F = {np.linalg.det(F):.3g}, sigma_min(F) = {smin:.3g}) is too "
            f"extreme for this RVE: {why}"
        )
    M_inverse = np.rint(np.linalg.inv(M)).astype(np.int64)
    s = np.linalg.solve(H, X.T).T @ M_inverse.T  # fractional in the reduced cell
    w = np.floor(s)
    x = (s - w) @ B.T  # current positions, wrapped into the reduced cell
    w = w.astype(np.int64)
    bounds = size.bounds.astype(int)
    tree = cKDTree(x)
    out_i, out_j, out_n = [], [], []
    for m in _half_space_images(bounds):
        m = np.array(m, dtype=np.int64)
        if not m.any():
            pairs = tree.query_pairs(cut, output_type="ndarray")
            ii, jj = pairs[:, 0], pairs[:, 1]
            dist = np.linalg.norm(x[jj] - x[ii], axis=1)
        else:
            sp = tree.sparse_distance_matrix(cKDTree(x + B @ m), cut, output_type="ndarray")
            ii, jj, dist = sp["i"], sp["j"], sp["v"]
        # only pairs within their own radius sum (a superset of what _touching_under
        # keeps): with polydisperse radii most pairs within 2 r_max are farther apart
        # (25 M of them for 2.2 M contacts on the default RVE at diag(5e-4, 1))
        near = dist <= (r[ii] + r[jj]) * (1.0 + 2.0 * SEARCH_SLACK)
        ii, jj = ii[near], jj[near]
        if len(ii):
            # x_j + B m - x_i = F H (S_j - S_i + M (m - w_j + w_i)): reference image
            out_i.append(ii.astype(np.int64))
            out_j.append(jj.astype(np.int64))
            out_n.append((m[None, :] - w[jj] + w[ii]) @ M.T)
    if not out_i:
        z = np.zeros(0, dtype=np.int64)
        return z, z, np.zeros((0, d), dtype=np.int64)
    return np.concatenate(out_i), np.concatenate(out_j), np.concatenate(out_n)


def deformed_candidates(
    rve: RVE, F: np.ndarray, indices: np.ndarray | None = None
) -> tuple[Candidates, np.ndarray]:
    """Candidates for a batch of distorted F (M, d, d) and the prefix each F must visit.

    ``indices`` (M,) are the F's indices in the caller's batch, for messages
    (default ``0 .. M-1``).

    Returns
    -------
    candidates : Candidates
        The union of the F's pair/images, sorted as every candidate list; its
        ``stretch_limit`` is inf (it is complete for these F only).
    counts : ndarray (M,) int
        Entries F[m] must visit: the prefix up to the largest reach of its own.

    Raises
    ------
    InadmissibleState
        An F whose search would exceed ``geometry.candidates.MAX_CANDIDATES``.
    """
    d = rve.dimension
    indices = np.arange(len(F)) if indices is None else indices
    found, reach_max = [], []
    for m in range(len(F)):
        i, j, image, _ = keys.orient(*_pairs_of(rve, F[m], int(indices[m])))
        own = sorted_candidates(rve, i, j, image, np.inf, _touching_under(F[m], rve))
        if len(F) == 1:  # its own list is the union: no second sort (a copy less per entry)
            return own, np.array([len(own)], dtype=np.int64)
        found.append((own.i, own.j, own.image))
        reach_max.append(own.reach[-1] if len(own) else -np.inf)
    i = np.concatenate([f[0] for f in found])
    j = np.concatenate([f[1] for f in found])
    image = np.concatenate([f[2] for f in found]).reshape(-1, d)
    key = np.concatenate([i[:, None], j[:, None], image], axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    first = np.sort(first)
    cand = sorted_candidates(
        rve, i[first], j[first], image[first], np.inf, lambda reach, _: np.ones(len(reach), bool)
    )
    counts = np.searchsorted(cand.reach, np.array(reach_max), side="right").astype(np.int64)
    return cand, counts


def _touching_under(F: np.ndarray, rve: RVE):
    """``keep`` for :func:`sorted_candidates`: ``|F L| <= (r_i + r_j)(1 + SEARCH_SLACK)``."""

    def keep(reach, branch):
        l = current_branch_vectors(F, branch)
        dist = np.sqrt(np.sum(l * l, axis=1))
        radius_sum = np.linalg.norm(branch, axis=1) / reach
        return dist <= radius_sum * (1.0 + SEARCH_SLACK)

    return keep
