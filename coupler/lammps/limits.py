"""What a LAMMPS evaluation of one F will need, estimated before LAMMPS runs (issue 9).

LAMMPS sizes its neighbour lists, ghost atoms and bins from the *current*
box.  Extreme F break its defaults: strong compression overflows
``neigh_modify one`` ("Neighbor list overflow"), strong tension creates more
bins than fit in memory ("Too many neighbor bins").  For each box ``h`` of
F (``coupler/lammps/box.py``) with current number density
``rho = N / det h`` and pair cutoff ``c`` (largest radius sum plus skin):

* neighbours of one atom (full count)   ``rho * ball_d(c)``
* entries of the half neighbour list    ``N * rho * ball_d(c) / 2``
* ghost atoms                           ``rho * prod_k (e_k + 2 c) - N``
  (``e_k`` the extents of the box's bounding box)
* bins of the default binning           ``prod_k (e_k + 2 c) / (c_bin / 2)^d``
  (``c_bin`` the smallest collection cutoff of ``neighbor multi``, or ``c``)

An F whose list or ghosts exceed the budgets below is refused with one line
(:class:`~coupler.errors.InadmissibleState`: to a macro solver an inadmissible trial,
to `rve eval` exit 2) naming the limit; the native engine has
the same budget for its contact search (``geometry.candidates.MAX_CANDIDATES``).
``neigh_modify one`` is sized from the largest neighbour count of the batch.
An F whose default bins exceed ``MAX_BINS`` (strong tension), or whose box is
thinner in some direction than the default bins allow (a stretch of about 5e-4
or less: LAMMPS says "Cannot use neighbor bins - box size << cutoff"), is
evaluated with plain bins (``neighbor ... bin``) sized from the box: at most
``BIN_TO_EXTENT`` times its thinnest extent, large enough to keep their number
below ``MAX_BINS``.  Where such bins would be too many or their stencil too long
(a box both very thin and very long), or more than LAMMPS counts along one
direction (``MAX_BINS_PER_DIRECTION``: a 2D RVE of discs of 1e-10 m in its box
1 m thick in z, where LAMMPS said "Domain too large for neighbor bins"), the F is
evaluated by an all-pairs search (``neighbor ... nsq``, cost N (N + ghosts) / 2
pair tests) up to ``MAX_NSQ_CHECKS``, and refused beyond it.
Each choice is a deterministic function of F, so an evaluation stays a pure
function of F.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coupler.errors import InadmissibleState

#: worst-case error of one LAMMPS overlap in units of eps_mach * x_max: rounding of the two
#: positions h s, their difference, |l| and r_i + r_j - |l| (LAMMPS computes overlaps from
#: absolute, wrapped coordinates; coupler/validation/crosscheck.py, the relaxed engine's
#: round-off floor)
LAMMPS_OVERLAP_ULPS = 4.0

#: most entries of the half neighbour list of one evaluation (memory: ~8 bytes each,
#: plus the contact sums); the same budget as the native candidate search
MAX_NEIGHBOUR_PAIRS = 30_000_000
#: most ghost atoms of one evaluation
MAX_GHOSTS = 10_000_000
#: most bins of one evaluation before the engine switches to larger plain bins
MAX_BINS = 1_000_000
#: safety factor of ``neigh_modify one`` over the mean neighbour count (local density
#: of a packing varies; the half list holds about half of the full count)
ONE_FACTOR = 2.0
#: added to ``neigh_modify one``
ONE_MARGIN = 100
#: LAMMPS refuses bins much larger than the box in any dimension
#: (``CUT2BIN_RATIO = 100`` in nbin_standard.cpp: "Cannot use neighbor bins - box size
#: << cutoff"); half of it is kept.  2D boxes are 1 m thick in z and LAMMPS does not
#: check z there
BIN_TO_EXTENT = 50.0
#: most stencil bins visited per evaluation by plain bins (atoms x stencil size):
#: bins sized from a thin box are small, so a thick extent needs a long stencil
MAX_STENCIL_VISITS = 30_000_000
#: most pair tests of an all-pairs (``neighbor nsq``) search: N (N + ghosts) / 2;
#: about a second of LAMMPS time per 1e9 (box much thinner than the cutoff)
MAX_NSQ_CHECKS = 2_000_000_000
#: ``plain_binsize`` of an F evaluated with ``neighbor nsq`` (no bins at all)
NSQ = -1.0
#: most bins along one box direction: LAMMPS counts them in an int and refuses more than
#: MAXSMALLINT = 2^31 - 1 ("Domain too large for neighbor bins", nbin_standard.cpp); half
#: of it is kept.  A 2D box is 1 m thick in z (``Z_SLAB_2D``), so bins of a few 1e-10 m
#: (discs of 1e-10 m: cell edges of 1e-9 m and less) are too many along z however small
#: the box is in x and y
MAX_BINS_PER_DIRECTION = 2**30
#: the z thickness of the 2D boxes [m] (rve_box_2d.lmp, data_write.lmp: z from -0.5 to 0.5)
Z_SLAB_2D = 1.0


@dataclass(frozen=True)
class NeighbourPlan:
    """LAMMPS settings of a batch, from :func:`neighbour_plan`.

    Attributes
    ----------
    neigh_one : int
        ``neigh_modify one`` that covers every F of the batch.
    plain_binsize : ndarray (M,)
        0 where the RVE's own binning serves F; ``NSQ`` (< 0) where F is evaluated
        by an all-pairs search (``neighbor ... nsq``); else the bin size [m] of the
        plain binning (``neighbor ... bin``) that F is evaluated with.
    """

    neigh_one: int
    plain_binsize: np.ndarray


def _ball(radius: float, d: int) -> float:
    return np.pi * radius**2 if d == 2 else 4.0 / 3.0 * np.pi * radius**3


def neighbour_plan(
    h: np.ndarray,
    radii: np.ndarray,
    reference_volume: float,
    skin: float,
    smallest_bin_cutoff: float,
    n_collections: int,
) -> NeighbourPlan:
    """Settings for the boxes ``h`` (M, d, d) of a batch (module docstring).

    Parameters
    ----------
    h : ndarray (M, d, d)
        Upper-triangular LAMMPS boxes [m].
    radii : ndarray (N,)
        Particle radii [m].
    reference_volume : float
        V = |det H| [m^d].
    skin : float
        Neighbour skin [m].
    smallest_bin_cutoff : float
        Cutoff of the smallest bins the RVE's binning creates [m].
    n_collections : int
        Number of bin sets (size collections of ``neighbor multi``, else 1).

    Raises
    ------
    InadmissibleState
        An F would need more than ``MAX_NEIGHBOUR_PAIRS`` list entries or
        ``MAX_GHOSTS`` ghost atoms; the message names F's index and the limit.
    """
    M, d = h.shape[0], h.shape[1]
    n = len(radii)
    c = 2.0 * float(np.max(radii)) + skin
    volume = np.prod(np.diagonal(h, axis1=1, axis2=2), axis=1)
    rho = n / volume
    extent = np.diagonal(h, axis1=1, axis2=2) + np.sum(np.abs(np.triu(h, 1)), axis=2)
    bbox = extent + 2.0 * c
    neighbours = rho * _ball(c, d)
    pairs = 0.5 * n * neighbours
    ghosts = rho * np.prod(bbox, axis=1) - n
    for m in range(M):
        if pairs[m] > MAX_NEIGHBOUR_PAIRS or ghosts[m] > MAX_GHOSTS:
            raise InadmissibleState(
                f"F[{m}] (det F = {volume[m] / reference_volume:.3g}) is too extreme for this RVE "
                f"in LAMMPS: about {pairs[m]:.2g} neighbour pairs "
                f"and {ghosts[m]:.2g} ghost atoms (limits {MAX_NEIGHBOUR_PAIRS:.0e} pairs, "
                f"{MAX_GHOSTS:.0e} ghosts)"
            )
    one = int(np.ceil(ONE_FACTOR * float(np.max(neighbours)))) + ONE_MARGIN
    default_bins = n_collections * np.prod(bbox / (0.5 * smallest_bin_cutoff), axis=1)
    # LAMMPS refuses bins of more than CUT2BIN_RATIO times a box extent ("box size <<
    # cutoff"); the largest bins of the RVE's own binning are half the cutoff
    # (2D: the z extent of 1 m counts too, as before)
    thinnest = np.minimum(extent.min(axis=1), Z_SLAB_2D) if d == 2 else extent.min(axis=1)
    thin = 0.5 * c > BIN_TO_EXTENT * thinnest
    # 2D: bins along the z slab; the RVE's own bins are half the smallest bin cutoff
    slab = Z_SLAB_2D if d == 2 else 0.0
    deep = slab / (0.5 * smallest_bin_cutoff) > MAX_BINS_PER_DIRECTION
    plain = np.zeros(M)
    for m in np.nonzero((default_bins > MAX_BINS) | thin | deep)[0]:
        limit = BIN_TO_EXTENT * float(thinnest[m])
        size = min(limit, max(0.5 * c, float(np.prod(bbox[m]) / MAX_BINS) ** (1.0 / d)))
        bin_width = np.minimum(size, extent[m])  # one bin across a thinner extent
        bins = float(np.prod(bbox[m] / bin_width))
        stencil = n * float(np.prod(2.0 * np.ceil(c / bin_width) + 1.0))
        nsq = n * (n + max(float(ghosts[m]), 0.0)) / 2.0
        if (
            bins <= MAX_BINS
            and stencil <= MAX_STENCIL_VISITS
            and slab / size <= MAX_BINS_PER_DIRECTION
        ):
            plain[m] = size
        elif nsq <= MAX_NSQ_CHECKS:
            plain[m] = NSQ
        else:
            raise InadmissibleState(
                f"F[{m}] is too extreme for this RVE in LAMMPS: its box (extents "
                f"{np.array2string(extent[m], precision=3)} m, pair cutoff {c:.3g} m) needs "
                f"more than {MAX_BINS:.0e} neighbour bins or a stencil of more than "
                f"{MAX_STENCIL_VISITS:.0e} bin visits, and an all-pairs (nsq) search would "
                f"test about {nsq:.2g} pairs (limit {MAX_NSQ_CHECKS:.0e})"
            )
    return NeighbourPlan(one, plain)
