"""Contact candidates over all periodic images (docs/theory.md (2)-(4)).

Under F, ``|F L| >= sigma_min(F) |L|``, so a pair/image can touch only if
its *reach* ``t = |L| / (r_i + r_j)`` satisfies ``t <= 1 / sigma_min(F)``.
A candidate list built for a stretch limit ``s`` holds every pair/image with
``t <= 1/s`` and is therefore complete for any F with ``sigma_min(F) >= s``.

The list is sorted by ``(t, i, j, image)``: a total order that does not
depend on ``s``.  For one F only the prefix ``t <= 1/sigma_min(F)`` matters,
and every candidate past it has negative overlap.  Summing contacts in list
order therefore gives bitwise the same result whatever ``s`` the list was
built for (docs/theory.md §1 "pure function of F").
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from coupler.errors import InadmissibleState, InputError
from coupler.micro.contact import keys
from coupler.rve import RVE

#: relative slack on the reach cut-off, far above the round-off of sigma_min
REACH_SLACK = 1e-9

#: refuse to build lists expected to exceed this many pair/images (memory)
MAX_CANDIDATES = 30_000_000
#: refuse searches expected to visit more particle/images than this (time): the search
#: builds and queries a k-d tree of the N particles per image of the cell, about
#: 17 us + 0.12 us per particle, i.e. ``N + IMAGE_COST`` particle visits an image
MAX_IMAGE_VISITS = 30_000_000
#: the fixed cost of one image of the search, in particle visits (see MAX_IMAGE_VISITS)
IMAGE_COST = 128


@dataclass(frozen=True)
class Candidates:
    """Pair/image candidates sorted by reach.

    Attributes
    ----------
    i, j : ndarray (K,) int
        Particle indices; each unordered pair/image appears once.
    image : ndarray (K, d) int
        Image n of particle j.
    branch : ndarray (K, d)
        Reference branch vectors ``L = X_j - X_i + H n`` [m] (docs/theory.md (2)).
    radius_sum : ndarray (K,)
        ``r_i + r_j`` [m].
    reach : ndarray (K,)
        ``|L| / (r_i + r_j)``, ascending.
    stretch_limit : float
        The list is complete for every F with ``sigma_min(F) >= stretch_limit``.
    """

    i: np.ndarray
    j: np.ndarray
    image: np.ndarray
    branch: np.ndarray
    radius_sum: np.ndarray
    reach: np.ndarray
    stretch_limit: float

    def __len__(self) -> int:
        return len(self.i)

    def count_for(self, sigma_min: np.ndarray) -> np.ndarray:
        """Length of the prefix that can touch under F with the given sigma_min."""
        sigma_min = np.asarray(sigma_min, dtype=float)
        if np.any(sigma_min < self.stretch_limit):
            raise ValueError("candidate list is not complete for this sigma_min")
        limit = (1.0 + REACH_SLACK) / sigma_min
        return np.searchsorted(self.reach, limit, side="right")


def _half_space_images(bounds: np.ndarray) -> list[tuple[int, ...]]:
    """Integer images n with |n_k| <= bounds[k], n = 0 or lexicographically > 0."""
    ranges = [range(-b, b + 1) for b in bounds]
    out = []
    for n in itertools.product(*ranges):
        nz = [v for v in n if v != 0]
        if not nz or nz[0] > 0:
            out.append(n)
    return out


@dataclass(frozen=True)
class SearchSize:
    """What a contact search over the images of a cell will meet (:func:`search_size`).

    Attributes
    ----------
    pairs : float
        Expected pair/images within the search distance: ``N^2 ball / (2 V)`` for pairs
        at random offsets, plus ``N/2`` times the lattice points within it of the origin
        (each particle's own images: ``2 c / w`` in a cell of width ``w << c``).
    visits : float
        Particle visits of the search, ``images (N + IMAGE_COST)``.
    bounds : ndarray (d,)
        Image bounds per cell vector, ``ceil(c / w_k + 1)`` (float: no overflow).
    width : float
        The cell's thinnest width [m] (distance between opposite faces).
    """

    pairs: float
    visits: float
    bounds: np.ndarray
    width: float

    def refusal(self) -> str | None:
        """Why the search is refused (the tail of the one-line message), or None."""
        if not self.pairs <= MAX_CANDIDATES:
            return (
                f"the contact search would visit about {self.pairs:.2g} pair/images "
                f"(limit {MAX_CANDIDATES:.0e})"
            )
        if not self.visits <= MAX_IMAGE_VISITS:
            return (
                f"the contact search would visit about {self.visits:.2g} particle/images "
                f"(limit {MAX_IMAGE_VISITS:.0e}): the cell is {self.width:.2g} m thin, "
                "far thinner than the contact distance"
            )
        return None


def search_size(cell: np.ndarray, n: int, cut: float) -> SearchSize:
    """The size of a search for pair/images within ``cut`` [m] among ``n`` particles of the
    periodic ``cell`` (columns = cell vectors [m]; the reference cell, or a deformed one).

    Both counts grow with the images the search must visit, ``cut`` over the cell's
    widths, not with its volume alone: a cell thinner than ``cut`` holds many images of
    each particle within it (e.g. ``diag(1e-8, 1e8)``: det F = 1, 1e9 self-images).
    """
    d = cell.shape[0]
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        reach = np.linalg.norm(np.linalg.inv(cell), axis=1) * cut  # cut / width_k
        bounds = np.ceil(reach + 1.0)
        images = 0.5 * (float(np.prod(2.0 * bounds + 1.0)) + 1.0)
        lattice = float(np.prod(2.0 * np.floor(reach) + 1.0)) - 1.0
        ball = np.pi * cut**2 if d == 2 else 4.0 / 3.0 * np.pi * cut**3
        pairs = 0.5 * n * n * ball / abs(float(np.linalg.det(cell))) + 0.5 * n * lattice
        width = cut / float(np.max(reach))
    return SearchSize(pairs, images * (n + IMAGE_COST), bounds, width)


def check_search(rve: RVE, stretch_limit: float) -> float:
    """The search radius of :func:`build_candidates` for ``stretch_limit``; raises
    :class:`InadmissibleState` (one line) where that search would visit more than
    ``MAX_CANDIDATES`` pair/images or ``MAX_IMAGE_VISITS`` particle/images
    (:func:`search_size`).  A function of the RVE's size and cell alone, so an
    engine that does not search (LAMMPS) can refuse the same F first."""
    if not stretch_limit >= 0.0:
        raise ValueError("stretch_limit must be >= 0")
    with np.errstate(divide="ignore", over="ignore"):
        radius_cut = 2.0 * rve.radii.max() * (1.0 + REACH_SLACK) / stretch_limit
    why = search_size(rve.cell, len(rve.positions), radius_cut).refusal()
    if why is not None:
        raise InadmissibleState(
            f"sigma_min(F) = {stretch_limit:.3g} is too extreme for this RVE: {why}"
        )
    return float(radius_cut)


def build_candidates(rve: RVE, stretch_limit: float) -> Candidates:
    """All pair/image candidates with reach ``t <= 1/stretch_limit``.

    Parameters
    ----------
    rve : RVE
    stretch_limit : float
        Lower bound s of sigma_min(F) the list must serve (0 < s).

    Raises
    ------
    InputError
        Two particles share a centre (the contact normal is undefined).
    InadmissibleState
        ``stretch_limit`` is so small that the search would exceed
        ``MAX_CANDIDATES`` pair/images (the F it serves cannot be evaluated).
    """
    radius_cut = check_search(rve, stretch_limit)
    X, H = rve.positions, rve.cell
    d = rve.dimension
    t_max = (1.0 + REACH_SLACK) / stretch_limit
    # |(H^-1 L)_k| <= |row k of H^-1| |L|; fractional differences lie in (-1, 1)
    bounds = search_size(H, len(X), radius_cut).bounds.astype(int)
    tree = cKDTree(X)
    chunks_i, chunks_j, chunks_n = [], [], []
    for n in _half_space_images(bounds):
        n_arr = np.array(n, dtype=float)
        if not any(n):
            pairs = tree.query_pairs(radius_cut, output_type="ndarray")
            ii, jj = pairs[:, 0], pairs[:, 1]
        else:
            shifted = cKDTree(X + H @ n_arr)
            sp = tree.sparse_distance_matrix(shifted, radius_cut, output_type="ndarray")
            ii, jj = sp["i"], sp["j"]
        if len(ii):
            chunks_i.append(ii.astype(np.int64))
            chunks_j.append(jj.astype(np.int64))
            chunks_n.append(np.tile(np.array(n, dtype=np.int64), (len(ii), 1)))
    if chunks_i:
        i = np.concatenate(chunks_i)
        j = np.concatenate(chunks_j)
        image = np.concatenate(chunks_n)
    else:
        i = j = np.zeros(0, dtype=np.int64)
        image = np.zeros((0, d), dtype=np.int64)
    return sorted_candidates(
        rve, i, j, image, float(stretch_limit), lambda reach, _: reach <= t_max
    )


def sorted_candidates(rve: RVE, i, j, image, stretch_limit: float, keep) -> Candidates:
    """Candidates from pair/images (each unordered one once), in the order (reach, i, j, image).

    ``keep(reach, branch)`` selects the pair/images to keep.  The order is a
    total order on pair/images that depends on nothing else, so any two lists
    sort their common entries alike (the native engine's bitwise purity).
    """
    X, r, H = rve.positions, rve.radii, rve.cell
    branch = branch_vectors(X, H, i, j, image)
    radius_sum = r[i] + r[j]
    length = np.linalg.norm(branch, axis=1)
    if np.any(length == 0.0):
        k = int(np.argmax(length == 0.0))
        raise InputError(f"particles {i[k]} and {j[k]} share a centre; contact normal undefined")
    reach = length / radius_sum
    mask = keep(reach, branch)
    i, j, image, branch, radius_sum, reach = (
        a[mask] for a in (i, j, image, branch, radius_sum, reach)
    )
    order = keys.order(i, j, image, first=reach)
    return Candidates(
        i=np.ascontiguousarray(i[order]),
        j=np.ascontiguousarray(j[order]),
        image=np.ascontiguousarray(image[order]),
        branch=np.ascontiguousarray(branch[order]),
        radius_sum=np.ascontiguousarray(radius_sum[order]),
        reach=np.ascontiguousarray(reach[order]),
        stretch_limit=stretch_limit,
    )


def branch_vectors(X, H, i, j, image) -> np.ndarray:
    """Reference branch vectors ``L = X_j - X_i + H n`` [m] (docs/theory.md (2)).

    Element-wise, in a fixed order (``(X_j - X_i) + n_0 H[:, 0] + n_1 H[:, 1] ...``,
    no BLAS, whose kernels may fuse or reorder): the LAMMPS engine repeats these
    operations bit for bit to decide exactly touching pairs as this engine does
    (``affine.lammps_kernels.touches``).
    """
    L = X[j] - X[i]
    n = image.astype(float)
    for c in range(H.shape[1]):
        L = L + n[:, c, None] * H[None, :, c]
    return L


def stretch_level(sigma_min: float, ratio: float = 0.9) -> float:
    """The stretch limit a candidate list is built for: the largest ``ratio**k <= sigma_min``.

    Quantising the limit lets successive batches reuse one list.
    """
    if sigma_min >= 1.0:
        return 1.0
    k = int(np.ceil(np.log(sigma_min) / np.log(ratio)))
    s = ratio**k
    while s > sigma_min:
        k += 1
        s = ratio**k
    return s


def current_branch_vectors(F: np.ndarray, L: np.ndarray) -> np.ndarray:
    """``l = F L`` row by row (docs/theory.md (3)), element-wise in the native kernel's order.

    ``l_a = F_a0 L_0 + F_a1 L_1 (+ F_a2 L_2)``, no BLAS: the overlaps, hence the
    contacts at eps = 0, come out bitwise as in the kernels.
    """
    d = F.shape[0]
    out = np.empty_like(L)
    for a in range(d):
        v = F[a, 0] * L[:, 0]
        for b in range(1, d):
            v = v + F[a, b] * L[:, b]
        out[:, a] = v
    return out
