"""The LAMMPS micro engine: the RVE in a restricted-triclinic LAMMPS box.

For each deformation gradient F (docs/theory.md §4):

1. ``F H M = Q h`` (:mod:`coupler.lammps.box`): h is the LAMMPS box,
   M an integer cell map that keeps the tilt inside LAMMPS's limits (large
   shear), Q the rotation of the LAMMPS frame; LAMMPS evaluates ``F' = Q^T F``.
2. Every particle is placed affinely from its **reference** position
   (docs/theory.md (1)), wrapped into the box, and written into the LAMMPS position
   array by atom id, after ``change_box`` (``lammps_inputs/rve_box_2d.lmp``)
   and before ``run 0 post no`` (``rve_run.lmp``).  Nothing carries over from one
   evaluation to the next, so an evaluation is a pure function of F.
3. Extracted:

   (a) the virial pressure p -> ``sigma' = -p``, ``P' = J sigma' F'^-T``
       (docs/theory.md (11)), ``P = Q P'``; this is the engine's P;
   (b) per-contact pair data (``compute pair/local`` + ``property/local``):
       force, ``x_I - x_J`` with its image, ids -> :meth:`contacts` and the
       pair-data P (debug);
   (c) the pair style's neighbour list with ghost positions -> contacts
       (eps >= 0, docs/theory.md (4)) -> W (docs/theory.md (8); granular styles tally no
       energy) and A = A_geo + A_mat (docs/theory.md (10)) in the LAMMPS frame,
       rotated back with Q (``A = Q Q A'``).

Boxes, the virial-to-Piola conversion and the rotations are vectorised over
the batch; per F the LAMMPS calls remain, plus two compiled loops
(:mod:`coupler.micro.affine.lammps_kernels`: placing the atoms, summing over the
neighbour list).  In (c) the reference branch vector is ``L = F'^-1 l``;
:meth:`contacts` instead
rebuilds ``L = X_j - X_i + H n`` exactly as the native engine does, from the
image n that LAMMPS's branch vector implies.

With ``threads > 1`` a batch is shared by that many LAMMPS instances in one process,
one thread each (:mod:`coupler.micro.pool`): LAMMPS's library calls and the compiled
loops release the GIL, and since an evaluation is a pure function of F the pooled
response is bitwise the one instance's.
"""

from __future__ import annotations

import numpy as np

from coupler.lammps.box import LammpsBoxes
from coupler.lammps.instance import RveInBox
from coupler.lammps.runtime import run_command_list
from coupler.micro.affine.lammps_kernels import (
    neighbour_contact_sums,
    neighbour_touching_entries,
    place_affine_at,
)
from coupler.micro.contact import ContactLaw, harmonic
from coupler.micro.engine import ContactSet, MicroResponse, deformation_batch
from coupler.micro.geometry.candidates import branch_vectors, current_branch_vectors
from coupler.micro.pool import InstancePool, check_threads, own_self_communicator, pool_size
from coupler.rve import RVE
from coupler.tensors import rotate_first_piola, rotate_tangent

#: neighbour-list skin as a fraction of the largest radius sum; the list is
#: rebuilt at every evaluation, so the skin only has to cover round-off
SKIN_FRACTION = 0.01
# lammps.constants values (LAMMPS itself is imported only by open_lammps)
_STYLE_GLOBAL, _STYLE_LOCAL = 0, 2
_TYPE_VECTOR, _TYPE_ARRAY = 1, 2


#: entries with LAMMPS's overlap above -RULE_BAND x the largest radius sum are decided by
#: the shared contact rule (far beyond the round-off of LAMMPS's absolute coordinates)
RULE_BAND = 1e-6


def rule_band(h: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Per box, the overlap band [m] in which the shared contact rule decides (RULE_BAND).

    Widened by 1e-12 of the box extent, above the round-off of absolute coordinates.
    """
    extent = np.abs(h).sum(axis=(1, 2))
    return RULE_BAND * 2.0 * float(np.max(radii)) + 1e-12 * extent


class LammpsEngine:
    """The LAMMPS engine (module docstring); implements ``MicroEngine``.

    Parameters
    ----------
    rve : RVE
    comm : mpi4py communicator, optional
        Communicator of the LAMMPS instance (default ``MPI.COMM_SELF``).  One
        RVE runs on one rank; parallelism is over Gauss points.
    debug : bool
        Also extract the pair data at every evaluation and record the P of each F
        from the virial (a), the pair data (b) and the neighbour list (c) in
        :attr:`debug_records` (dicts with keys F, virial, pair, neighbour).
    log : str, optional
        LAMMPS log file (default: none).
    neigh_one : int
        ``neigh_modify one``: most neighbours per atom at the start; raised from
        each batch's F as needed (``coupler/lammps/limits.py``).
    threads : int, optional
        LAMMPS instances (one thread each) sharing a batch's Gauss points (default:
        ``parallel.gauss_point_threads()``, the cores this process may use, per MPI rank);
        1 is one instance.  The response is bitwise the same for any number.
    """

    name = "lammps"
    #: neighbour-list skin as a fraction of the largest radius sum
    skin_fraction = SKIN_FRACTION
    #: the pair style (rve_setup.lmp) whose neighbour list the engine reads
    pair_list = "granular"

    def __init__(
        self,
        rve: RVE,
        *,
        comm=None,
        debug: bool = False,
        log: str | None = None,
        neigh_one: int = 2000,
        threads: int | None = None,
    ):
        threads = check_threads(threads, "lammps engine")
        self.rve = rve
        #: the contact law (docs/theory.md (6)-(7)), rendered into rve_setup.lmp
        self.law = ContactLaw.from_rve(rve)
        self.debug = bool(debug)
        self.debug_records: list[dict] = []
        #: the LAMMPS instance with the RVE (coupler/lammps/instance.py)
        self.box = RveInBox(
            rve, self.law, skin_fraction=self.skin_fraction, pair_list=self.pair_list,
            comm=comm, log=log, neigh_one=neigh_one,
        )  # fmt: skip
        # (H, H^-1, X, S) of the contact rule shared with the native engine
        self._rule = (
            rve.cell,
            np.linalg.inv(rve.cell),
            rve.positions,
            np.ascontiguousarray(self.box.reference_fractional),
        )
        #: the communicator this engine made and frees (a pool's helper: its own duplicate)
        self._own_comm = None
        self.threads = pool_size(threads, "lammps engine")
        #: the helpers sharing a batch with this instance (None: one instance)
        self.pool = None
        if self.threads > 1:
            self.pool = InstancePool(
                self, lambda: _helper(rve, debug, neigh_one), self.threads, "_evaluate_here"
            )

    # -- lifecycle --------------------------------------------------------
    def close(self) -> None:
        """Close the LAMMPS instances (idempotent); a later evaluation starts fresh ones."""
        if self.pool is not None:
            self.pool.close()
        self.box.close()
        comm, self._own_comm = self._own_comm, None
        if comm is not None:
            comm.Free()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- LAMMPS side of one F ----------------------------------------------
    def _run(
        self,
        box_commands: list[str],
        h: np.ndarray,
        cell_map_inverse: np.ndarray,
        plain_binsize: float = 0.0,
    ) -> None:
        """Box h (with the binning of ``plain_binsize``, ``RveInBox.set_bins``), affine
        positions from the reference ones, then ``run 0 post no``; the caller restores the
        RVE's own binning afterwards (``RveInBox.restore_bins``)."""
        box = self.box
        box.set_bins(plain_binsize)
        run_command_list(box.lmp, box_commands)
        ptr = box.pointers
        place_affine_at(
            box.fractional,
            cell_map_inverse,
            h,
            self.rve.n_particles,
            ptr.atom(b"x"),
            ptr.atom(b"id"),
        )
        box.run()

    def _single(self, boxes: LammpsBoxes, plain_binsize: np.ndarray, extract):
        """``_run`` for a batch of one F, then ``extract()``; the bins restored after it."""
        h = boxes.h[0]
        self._run(
            self.box.box_commands(h), h, boxes.cell_map_inverse[0].astype(float),
            plain_binsize[0],
        )  # fmt: skip
        out = extract()
        if plain_binsize[0] != 0.0:
            self.box.restore_bins()
        return out

    def _contact_sums(self, Fp_inverse: np.ndarray, F: np.ndarray, band: float, tangent, P, A):
        """(c): W', P', A' in the LAMMPS frame from the neighbour list (docs/theory.md (8)-(10)).

        ``P`` and ``A`` (unscaled) are filled in place; returns ``(W', contacts)``
        with W' unscaled too (multiply all by kn/V).  Whether an entry is a
        contact is decided as in the native engine (``affine.lammps_kernels.touches``)
        from F (frame of the RVE) for entries with ``eps >= -band``.
        """
        return neighbour_contact_sums(
            *self.box.neighbour_list(),
            self.rve.radii,
            Fp_inverse,
            tangent,
            P,
            A,
            (F, *self._rule),
            band,
        )

    def _pair_contacts(self, Fp: np.ndarray) -> ContactSet:
        """(b): contacts from ``compute pair/local`` and ``property/local``, LAMMPS frame.

        ``L = X_j - X_i + H n`` with the image n implied by LAMMPS's branch vector.
        """
        lmp = self.box.lmp
        rve = self.rve
        d = rve.dimension
        rows = lmp.numpy.extract_compute("pl", _STYLE_LOCAL, _TYPE_ARRAY)
        pairs = lmp.numpy.extract_compute("pp", _STYLE_LOCAL, _TYPE_ARRAY)
        rows = np.zeros((0, 7)) if rows is None else np.array(rows, dtype=float).reshape(-1, 7)
        pairs = np.zeros((0, 2)) if pairs is None else np.array(pairs).reshape(-1, 2)
        i = pairs[:, 0].astype(np.int64) - 1
        j = pairs[:, 1].astype(np.int64) - 1
        l = -rows[:, 4 : 4 + d]  # p10.. = x_I - x_J; the branch runs from I to J
        S = self.box.reference_fractional
        fractional_branch = np.linalg.solve(rve.cell, np.linalg.solve(Fp, l.T)).T
        image = np.rint(fractional_branch - (S[j] - S[i])).astype(np.int64)
        branch = branch_vectors(rve.positions, rve.cell, i, j, image)
        eps = harmonic.overlap(rve.radii[i] + rve.radii[j], rows[:, 0])
        return ContactSet(i, j, image, branch, l, eps, rows[:, 0], force=rows[:, 1 : 1 + d])

    # -- interface --------------------------------------------------------
    def _prepare(self, F) -> tuple[np.ndarray, LammpsBoxes, np.ndarray, np.ndarray]:
        """F batch (checked, ``engine.deformation_batch``), its boxes, ``F' = Q^T F`` and the
        plain bin sizes (``RveInBox.plan``)."""
        return self.box.prepare(deformation_batch(F, self.rve))

    def evaluate(self, F, *, tangent: bool = True) -> MicroResponse:
        """W, P, optional A and contact count for a batch of F (docs/theory.md (8)-(11)).

        Shared by the pool's instances where there is one (:attr:`threads`)."""
        if self.pool is None:
            return self._evaluate_here(F, tangent=tangent)
        F = deformation_batch(F, self.rve)
        if len(F) < 2:
            return self._evaluate_here(F, tangent=tangent)
        self._prepare(F)  # the whole batch's refusals, naming F's index in it
        response = self.pool.evaluate(F, tangent=tangent)
        for helper in self.pool.helpers:
            self.debug_records.extend(helper.debug_records)
            helper.debug_records.clear()
        return response

    def _evaluate_here(self, F, *, tangent: bool = True) -> MicroResponse:
        """:meth:`evaluate` on this engine's own instance."""
        d = self.rve.dimension
        F, boxes, Fp, plain = self._prepare(F)
        M = len(F)
        Fp_inverse = np.linalg.inv(Fp)
        p6 = np.empty((M, 6))
        W = np.empty(M)
        Pn = np.empty((M, d, d))
        A = np.empty((M, d, d, d, d) if tangent else (M, 1, 1, 1, 1))
        count = np.empty(M, dtype=np.int64)
        Ppair = np.empty((M, d, d)) if self.debug else None

        box = self.box
        commands = [box.box_commands(h) for h in boxes.h]
        cell_maps = boxes.cell_map_inverse.astype(float)
        band = rule_band(boxes.h, self.rve.radii)

        def all_F():
            for m in range(M):
                self._run(commands[m], boxes.h[m], cell_maps[m], plain[m])
                p6[m] = box.pressure()
                W[m], count[m] = self._contact_sums(
                    Fp_inverse[m], F[m], band[m], tangent, Pn[m], A[m]
                )
                if self.debug:
                    Ppair[m] = self._pair_first_piola(Fp[m])
                if plain[m] != 0.0:
                    box.restore_bins()

        box.evaluate_guarded(all_F)
        scale = self.rve.kn / self.rve.volume
        P = box.virial_first_piola(Fp, p6, boxes)
        if self.debug:
            Q = boxes.rotation
            self._record(F, P, rotate_first_piola(Q, Ppair), rotate_first_piola(Q, scale * Pn))
        A = rotate_tangent(boxes.rotation, scale * A) if tangent else None
        return MicroResponse(scale * W, P, A, count)

    def _pair_first_piola(self, Fp) -> np.ndarray:
        """P' from the pair data (b): ``(1/V) sum f (x) L`` (docs/theory.md (9))."""
        cs = self._pair_contacts(Fp)
        return np.einsum("ci,cJ->iJ", cs.force, cs.branch) / self.rve.volume

    def _record(self, F, P_virial, P_pair, P_neighbour) -> None:
        for m in range(len(F)):
            self.debug_records.append(
                {"F": F[m], "virial": P_virial[m], "pair": P_pair[m], "neighbour": P_neighbour[m]}
            )

    def first_piola_sources(self, F) -> dict:
        """P of one F from (a) the virial and (b) the pair data; they agree to round-off.

        Returns ``{"F", "virial", "pair"}`` (arrays (d, d)).
        """
        F, boxes, Fp, plain = self._prepare(F)
        if len(F) != 1:
            raise ValueError("first_piola_sources() takes a single F")

        def sources():
            return self._single(
                boxes, plain, lambda: (self.box.pressure(), self._pair_first_piola(Fp[0]))
            )

        p6, Pp = self.box.evaluate_guarded(sources)
        P = self.box.virial_first_piola(Fp, p6[None], boxes)[0]
        return {"F": F[0], "virial": P, "pair": boxes.rotation[0] @ Pp}

    def contacts(self, F) -> ContactSet:
        """Per-contact data for one F, in the frame of F, by the contact rule of ``evaluate``.

        The contacts are the neighbour-list entries that the rule shared with the
        native engine selects (``affine.lammps_kernels.touches``, docs/theory.md (4)), so
        ``contacts()`` names the same pairs and images as ``evaluate`` counts and as
        the native engine; branch vectors and overlaps are computed as the native
        engine does.  The forces are LAMMPS's own (``compute pair/local``, rotated
        into the frame of F); a pair at eps = 0 that LAMMPS omits (its rule is
        r < r_i + r_j) has force exactly zero, which is its force by docs/theory.md (6).
        """
        F, boxes, Fp, plain = self._prepare(F)
        if len(F) != 1:
            raise ValueError("contacts() takes a single F")
        band = float(rule_band(boxes.h, self.rve.radii)[0])
        Fp_inverse = np.linalg.inv(Fp[0])

        def pair_data():
            return self._single(
                boxes,
                plain,
                lambda: (self._pair_contacts(Fp[0]), self._touching(Fp_inverse, F[0], band)),
            )

        lammps_pairs, (i, j, L) = self.box.evaluate_guarded(pair_data)
        rve = self.rve
        Q = boxes.rotation[0]
        S = self.box.reference_fractional
        image = np.rint(np.linalg.solve(rve.cell, L.T).T - (S[j] - S[i])).astype(np.int64)
        branch = branch_vectors(rve.positions, rve.cell, i, j, image)
        l = current_branch_vectors(F[0], branch)
        dist = np.sqrt(np.sum(l * l, axis=1))
        eps = harmonic.overlap(rve.radii[i] + rve.radii[j], dist)
        ours = ContactSet(i, j, image, branch, l, eps, dist).canonical()
        theirs = lammps_pairs.canonical()
        row = {
            (a, b, *n): k
            for k, (a, b, n) in enumerate(
                zip(theirs.i.tolist(), theirs.j.tolist(), theirs.image.tolist(), strict=True)
            )
        }
        force = np.zeros_like(ours.branch)
        for k, (a, b, n) in enumerate(
            zip(ours.i.tolist(), ours.j.tolist(), ours.image.tolist(), strict=True)
        ):
            m = row.get((a, b, *n))
            if m is not None:
                force[k] = theirs.force[m] @ Q.T
        return ContactSet(
            ours.i, ours.j, ours.image, ours.branch, ours.current_branch, ours.overlap,
            ours.distance, force=force,
        )  # fmt: skip

    def _touching(self, Fp_inverse: np.ndarray, F: np.ndarray, band: float):
        """``(i, j, L)`` of the neighbour-list contacts by the shared rule (``contacts()``)."""
        return neighbour_touching_entries(
            *self.box.neighbour_list(),
            self.rve.radii,
            Fp_inverse,
            (F, *self._rule),
            band,
        )


def _helper(rve: RVE, debug: bool, neigh_one: int) -> LammpsEngine:
    """A single-instance engine of a pool, on its own duplicate of ``MPI.COMM_SELF``."""
    comm = own_self_communicator()
    try:
        helper = LammpsEngine(rve, comm=comm, debug=debug, neigh_one=neigh_one, threads=1)
    except BaseException:
        comm.Free()
        raise
    helper._own_comm = comm
    return helper
