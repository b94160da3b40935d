"""Neighbour (Verlet) lists for relaxed kinematics (docs/theory.md (12)-(13)).

With fluctuations ``w`` a pair/image (i, j, n) has ``l = F L + w_j - w_i``, so
the affine reach bound of ``geometry/candidates.py`` no longer applies.  A list built at
``(F_b, w_b)`` holds every pair/image whose current distance was within
``r_i + r_j + gap``; it stays complete while ``(F, w)`` is close enough to the
build state (:meth:`NeighbourList.covers`).  The search reuses the affine
machinery on the pulled-back positions ``X' = X + F^-1 w`` (then
``l = F L'``).

Rows are canonical (``contact_order.py``: image lexicographically positive, or
n = 0 and i < j; sorted by (i, j, n)), so the contacts a state selects from the
list, and their order, do not depend on which complete list was used: results
stay a pure function of (F, w).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from coupler.micro.contact import keys
from coupler.micro.geometry.candidates import build_candidates, check_search
from coupler.rve import RVE
from coupler.tensors import smallest_singular_value


@dataclass(frozen=True)
class NeighbourList:
    """Pair/images that may touch near the build state ``(F_b, w_b)``.

    Attributes
    ----------
    i, j : ndarray (K,) int
        Particles (canonical orientation); ``i == j`` is a self-image pair.
    image : ndarray (K, d) int
        Image n of j.
    branch : ndarray (K, d)
        Reference branch ``L = X_j - X_i + H n`` [m] (docs/theory.md (2)).
    radius_sum : ndarray (K,)
        ``r_i + r_j`` [m].
    gap : float
        Distance margin of the list [m].
    F_b, w_b : ndarray
        Build state.
    """

    i: np.ndarray
    j: np.ndarray
    image: np.ndarray
    branch: np.ndarray
    radius_sum: np.ndarray
    gap: float
    F_b: np.ndarray
    w_b: np.ndarray
    rsum_max: float
    _memo: dict = field(default_factory=dict, compare=False, repr=False)

    def __len__(self) -> int:
        return len(self.i)

    def slack(self, F: np.ndarray) -> float:
        """``gap - |G| (rs_max + gap + 2 max|w_b|)``: the list covers (F, w) while
        ``2 max |w - w_b| < slack`` (:meth:`covers`); -inf where ``|G| >= 1``."""
        key = F.tobytes()
        memo = self._memo
        if memo.get("F") != key:
            G = (F - self.F_b) @ np.linalg.inv(self.F_b)
            g = float(np.linalg.norm(G, 2))
            if "wb" not in memo:
                memo["wb"] = float(np.max(np.linalg.norm(self.w_b, axis=1), initial=0.0))
            out = (
                -np.inf if g >= 1.0 else self.gap - g * (self.rsum_max + self.gap + 2 * memo["wb"])
            )
            memo["F"], memo["slack"] = key, out
        return memo["slack"]

    def covers(self, F: np.ndarray, w: np.ndarray) -> bool:
        """Whether every pair/image that touches at (F, w) is in the list.

        A pair absent from the list had ``d_b = |F_b L + dw_b| > rs + gap``.
        With ``G = (F - F_b) F_b^-1`` and ``delta = max |w - w_b|``,
        ``|F L + dw| >= d_b (1 - |G|) - |G| 2 max|w_b| - 2 delta``, which exceeds
        ``rs`` for every pair when
        ``|G| (rs_max + gap + 2 max|w_b|) + 2 delta < gap`` (and ``|G| < 1``).
        The F-dependent part is kept for the last F (:meth:`slack`).
        """
        F = np.asarray(F, dtype=float)
        delta = max_distance(np.ascontiguousarray(w, dtype=float), self.w_b)
        return 2.0 * delta < self.slack(F)


@njit(cache=True, nogil=True)
def max_distance(a: np.ndarray, b: np.ndarray) -> float:
    """``max_p |a_p - b_p|`` over the rows of two (N, d) arrays (0 for N = 0); the same
    bits as ``np.linalg.norm(a - b, axis=1).max()`` (a sum of d squares, then sqrt)."""
    out = 0.0
    for p in range(a.shape[0]):
        s = 0.0
        for k in range(a.shape[1]):
            x = a[p, k] - b[p, k]
            s += x * x
        out = max(out, np.sqrt(s))
    return out


def relaxed_reach(rve: RVE, F: np.ndarray, gap: float) -> float:
    """The stretch limit the list's candidate search serves at F: ``sigma_min(F)`` reduced
    by the gap, ``sigma_min(F) / (1 + gap / (2 r_min))``."""
    rs_min = 2.0 * float(rve.radii.min())
    return float(smallest_singular_value(np.asarray(F, dtype=float)[None])[0]) / (
        1.0 + gap / rs_min
    )


def check_relaxed_reach(rve: RVE, F: np.ndarray, gap: float) -> None:
    """Refuse, in one line (:class:`~coupler.errors.InadmissibleState`), an F whose list
    :func:`build_neighbours` could not build (``geometry.candidates.check_search``): a limit of F
    alone, which the LAMMPS relaxed engine applies too, so both relaxed engines answer the
    same F."""
    check_search(rve, relaxed_reach(rve, F, gap))


def build_neighbours(rve: RVE, F: np.ndarray, w: np.ndarray, gap: float) -> NeighbourList:
    """Every pair/image with ``|F L + w_j - w_i| <= r_i + r_j + gap``.

    Parameters
    ----------
    rve : RVE
    F : ndarray (d, d)
        Deformation gradient (det F > 0).
    w : ndarray (N, d)
        Fluctuations, current frame [m].
    gap : float
        Margin [m] (> 0).
    """
    H = rve.cell
    X1 = rve.positions + np.linalg.solve(F, w.T).T  # pulled back: F X1 = F X + w
    frac = np.linalg.solve(H, X1.T).T
    shift = np.floor(frac).astype(np.int64)
    frac = frac - shift
    # round-off at the upper face (floor of -1e-21 gives 1.0 after the subtraction): the
    # wrapped position is the lower face, one cell on, and the image shift must say so
    upper = frac >= 1.0
    frac[upper] = 0.0
    shift[upper] += 1
    Xw = frac @ H.T
    pulled = RVE(Xw, rve.radii, H, rve.kn)
    cand = build_candidates(pulled, relaxed_reach(rve, F, gap))
    # L' = Xw_j - Xw_i + H n'  ==  X1_j - X1_i + H (n' - k_j + k_i)
    image = cand.image - shift[cand.j] + shift[cand.i]
    i, j = cand.i, cand.j
    Lp = cand.branch
    dist = np.linalg.norm(Lp @ F.T, axis=1)
    keep = dist <= cand.radius_sum + gap
    i, j, image = i[keep], j[keep], image[keep]
    i, j, image, _ = keys.orient(i, j, image)
    order = keys.order(i, j, image)
    i, j, image = i[order], j[order], image[order]
    branch = rve.positions[j] - rve.positions[i] + image.astype(float) @ H.T
    radius_sum = rve.radii[i] + rve.radii[j]
    return NeighbourList(
        i=np.ascontiguousarray(i),
        j=np.ascontiguousarray(j),
        image=np.ascontiguousarray(image),
        branch=np.ascontiguousarray(branch),
        radius_sum=np.ascontiguousarray(radius_sum),
        gap=float(gap),
        F_b=np.array(F, dtype=float),
        w_b=np.array(w, dtype=float),
        rsum_max=2.0 * float(rve.radii.max()),
    )
