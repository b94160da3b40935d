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
"""

from __future__ import annotations

import numpy as np

from coupler.errors import InputError, LammpsError
from coupler.lammps.box import LammpsBoxes, lammps_boxes
from coupler.lammps.data import write_lammps_data
from coupler.lammps.limits import neighbour_plan
from coupler.lammps.neighbours import LammpsPointers
from coupler.lammps.runtime import (
    lammps_folder,
    load_template,
    open_lammps,
    render_template,
    run_command_list,
    run_commands,
)
from coupler.micro.affine.lammps_kernels import (
    neighbour_contact_sums,
    neighbour_touching_entries,
    place_affine_at,
)
from coupler.micro.contact import ContactLaw, harmonic
from coupler.micro.engine import ContactSet, MicroResponse, deformation_batch
from coupler.micro.geometry.candidates import branch_vectors, current_branch_vectors
from coupler.rve import RVE, right_handed
from coupler.tensors import (
    cauchy_from_pressure,
    first_piola_from_cauchy,
    rotate_first_piola,
    rotate_tangent,
)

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


#: retries with 4x ``neigh_modify one`` after a "Neighbor list overflow"
OVERFLOW_RETRIES = 2

#: size ratio above which the neighbour lists bin by particle size ("neighbor multi")
MULTI_SIZE_RATIO = 2.0
#: number of size collections of "neighbor multi"
SIZE_COLLECTIONS = 3


def neighbour_binning(radii: np.ndarray) -> dict:
    """Template parameters of the neighbour binning (``rve_setup.lmp``).

    Plain binning uses bins for the largest pair; with a wide size
    distribution most bins then hold many small particles.  Above
    ``MULTI_SIZE_RATIO`` the particles are binned in ``SIZE_COLLECTIONS``
    collections by diameter (quantiles; the last bound covers the largest).
    """
    diameters = 2.0 * np.asarray(radii)
    if diameters.max() < MULTI_SIZE_RATIO * diameters.min():
        return {"neigh_style": "bin", "neigh_collections": ""}
    q = np.quantile(diameters, np.arange(1, SIZE_COLLECTIONS) / SIZE_COLLECTIONS)
    bounds = np.unique(np.append(q, diameters.max() * (1.0 + 1e-9)))
    text = " ".join([f"collection/interval {len(bounds)}"] + [repr(float(b)) for b in bounds])
    return {"neigh_style": "multi", "neigh_collections": text}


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
    """

    name = "lammps"
    #: neighbour-list skin as a fraction of the largest radius sum (subclasses may widen it)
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
    ):
        if comm is not None and comm.Get_size() != 1:
            raise InputError(
                f"the LAMMPS engine runs one RVE on one rank; got a communicator of size "
                f"{comm.Get_size()} (use one engine per rank on MPI.COMM_SELF)"
            )
        self.rve = rve
        #: the contact law (docs/theory.md (6)-(7)), rendered into rve_setup.lmp
        self.law = ContactLaw.from_rve(rve)
        self.debug = bool(debug)
        self.debug_records: list[dict] = []
        self._comm = comm
        self._log = log
        self._neigh_one = int(neigh_one)
        # LAMMPS sees the equivalent right-handed cell (the same lattice); the
        # images of contacts() are recovered in the RVE's own cell
        self._box_rve = right_handed(rve)
        self._fractional = np.linalg.solve(self._box_rve.cell, self._box_rve.positions.T).T
        self._reference_fractional = np.linalg.solve(rve.cell, rve.positions.T).T
        # (H, H^-1, X, S) of the contact rule shared with the native engine
        self._rule = (
            rve.cell,
            np.linalg.inv(rve.cell),
            rve.positions,
            np.ascontiguousarray(self._reference_fractional),
        )
        self._box = load_template(f"rve_box_{rve.dimension}d")
        self._run_commands = load_template("rve_run").render_commands()
        self._skin = float(self.skin_fraction * 2.0 * rve.radii.max())
        self._binning = neighbour_binning(rve.radii)
        self._own_bins = load_template("rve_own_bins").render_commands(
            skin=self._skin, **self._binning
        )
        self._lmp = None
        self._start()

    # -- lifecycle --------------------------------------------------------
    def _start(self) -> None:
        """A fresh LAMMPS instance with the RVE loaded (``rve_setup.lmp``)."""
        rve = self.rve
        lmp = open_lammps(self._comm, log=self._log)
        try:
            with lammps_folder(prefix="twoscale-rve-") as tmp:
                data = write_lammps_data(rve, tmp / "rve.data")
                setup = render_template(
                    "rve_setup",
                    dimension=rve.dimension,
                    data_file=str(data),
                    **self.law.lammps_pair("granular"),
                    skin=self._skin,
                    neigh_one=self._neigh_one,
                    neigh_page=max(100000, 20 * self._neigh_one),
                    **self._binning,
                )
                run_commands(lmp, setup)
            _set_exact_radii(lmp, rve)
            self._after_setup(lmp)
            if lmp.extract_atom_datatype("id") != 0:  # LAMMPS_INT: 32-bit tagint
                raise LammpsError("this LAMMPS build has 64-bit atom ids; the engine needs 32-bit")
            self._pointers = LammpsPointers(lmp)
        except BaseException:
            lmp.close()
            raise
        self._lmp = lmp
        self._list_index = None

    def _after_setup(self, lmp) -> None:
        """Further setup of a fresh instance (none here; the relaxed engine adds FIRE's)."""

    def _discard(self) -> None:
        """Drop the instance after a failure; the next call starts a fresh one."""
        lmp, self._lmp = self._lmp, None
        if lmp is not None:
            lmp.close()

    def close(self) -> None:
        """Close the LAMMPS instance (idempotent); a later evaluation starts a fresh one."""
        self._discard()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _guarded(self, fn, *args):
        """Run ``fn``; after any failure drop the instance, so the engine stays usable."""
        if self._lmp is None:
            self._start()
        try:
            return fn(*args)
        except BaseException:
            self._discard()
            raise

    # -- LAMMPS side of one F ----------------------------------------------
    def _box_commands(self, h: np.ndarray) -> list[str]:
        """The rendered box template for the upper-triangular box h."""
        box = {"lx": float(h[0, 0]), "ly": float(h[1, 1]), "xy": float(h[0, 1])}
        if self.rve.dimension == 3:
            box.update(lz=float(h[2, 2]), xz=float(h[0, 2]), yz=float(h[1, 2]))
        return self._box.render_commands(**box)

    def _plan(self, boxes: LammpsBoxes) -> np.ndarray:
        """Check the batch against the limits of ``lammps_limits``; size ``neigh_modify one``.

        Returns the plain bin size per F (0: the RVE's own binning).  A larger
        ``one`` than the instance has restarts it (on the next ``_guarded``).
        """
        rve = self.rve
        collections = SIZE_COLLECTIONS if self._binning["neigh_style"] == "multi" else 1
        smallest = 2.0 * float(rve.radii.min() if collections > 1 else rve.radii.max())
        plan = neighbour_plan(
            boxes.h, rve.radii, rve.volume, self._skin, smallest + self._skin, collections
        )
        if plan.neigh_one > self._neigh_one:
            self._neigh_one = plan.neigh_one
            self._discard()
        return plan.plain_binsize

    def _evaluate_guarded(self, fn):
        """``_guarded(fn)``; on "Neighbor list overflow" retry with 4x ``neigh_modify one``."""
        for attempt in range(OVERFLOW_RETRIES + 1):
            try:
                return self._guarded(fn)
            except LammpsError as exc:
                if "Neighbor list overflow" not in str(exc) or attempt == OVERFLOW_RETRIES:
                    raise
                self._neigh_one *= 4  # the instance was discarded; restarts with it

    def _run(
        self,
        box_commands: list[str],
        h: np.ndarray,
        cell_map_inverse: np.ndarray,
        plain_binsize: float = 0.0,
    ) -> None:
        """Box h, affine positions from the reference ones, then ``run 0 post no``.

        With ``plain_binsize > 0`` this F is evaluated with plain bins of that size
        (``rve_plain_bins.lmp``), with ``plain_binsize < 0`` (``lammps.limits.NSQ``)
        by an all-pairs search (``rve_nsq.lmp``); the caller restores the RVE's own
        binning afterwards (:meth:`_restore_bins`).
        """
        lmp = self._lmp
        if plain_binsize > 0.0:
            run_command_list(
                lmp,
                load_template("rve_plain_bins").render_commands(
                    skin=self._skin, binsize=float(plain_binsize)
                ),
            )
            self._list_index = None
        elif plain_binsize < 0.0:  # NSQ: a box much thinner than the cutoff
            run_command_list(lmp, load_template("rve_nsq").render_commands(skin=self._skin))
            self._list_index = None
        run_command_list(lmp, box_commands)
        ptr = self._pointers
        place_affine_at(
            self._fractional,
            cell_map_inverse,
            h,
            self.rve.n_particles,
            ptr.atom(b"x"),
            ptr.atom(b"id"),
        )
        run_command_list(lmp, self._run_commands)
        if self._list_index is None:
            self._list_index = lmp.find_pair_neighlist(self.pair_list)

    def _restore_bins(self) -> None:
        """The RVE's own binning again, after an F with plain bins or nsq (``rve_own_bins.lmp``)."""
        run_command_list(self._lmp, self._own_bins)
        self._list_index = None

    def _single(self, boxes: LammpsBoxes, plain_binsize: np.ndarray, extract):
        """``_run`` for a batch of one F, then ``extract()``; the bins restored after it."""
        h = boxes.h[0]
        self._run(
            self._box_commands(h), h, boxes.cell_map_inverse[0].astype(float), plain_binsize[0]
        )
        out = extract()
        if plain_binsize[0] != 0.0:
            self._restore_bins()
        return out

    def _pressure(self) -> np.ndarray:
        """(a): the virial pressure ``[xx, yy, zz, xy, xz, yz]`` [Pa].

        In 2D LAMMPS divides by the cell area and calls the unit N/m; with our forces
        per unit thickness (N/m) that is Pa (docs/theory.md, Units).
        """
        return self._pointers.compute_vector(b"p", 6)

    def _contact_sums(self, Fp_inverse: np.ndarray, F: np.ndarray, band: float, tangent, P, A):
        """(c): W', P', A' in the LAMMPS frame from the neighbour list (docs/theory.md (8)-(10)).

        ``P`` and ``A`` (unscaled) are filled in place; returns ``(W', contacts)``
        with W' unscaled too (multiply all by kn/V).  Whether an entry is a
        contact is decided as in the native engine (``affine.lammps_kernels.touches``)
        from F (frame of the RVE) for entries with ``eps >= -band``.
        """
        return neighbour_contact_sums(
            *self._neighbour_list(),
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
        lmp = self._lmp
        rve = self.rve
        d = rve.dimension
        rows = lmp.numpy.extract_compute("pl", _STYLE_LOCAL, _TYPE_ARRAY)
        pairs = lmp.numpy.extract_compute("pp", _STYLE_LOCAL, _TYPE_ARRAY)
        rows = np.zeros((0, 7)) if rows is None else np.array(rows, dtype=float).reshape(-1, 7)
        pairs = np.zeros((0, 2)) if pairs is None else np.array(pairs).reshape(-1, 2)
        i = pairs[:, 0].astype(np.int64) - 1
        j = pairs[:, 1].astype(np.int64) - 1
        l = -rows[:, 4 : 4 + d]  # p10.. = x_I - x_J; the branch runs from I to J
        S = self._reference_fractional
        fractional_branch = np.linalg.solve(rve.cell, np.linalg.solve(Fp, l.T)).T
        image = np.rint(fractional_branch - (S[j] - S[i])).astype(np.int64)
        branch = branch_vectors(rve.positions, rve.cell, i, j, image)
        eps = harmonic.overlap(rve.radii[i] + rve.radii[j], rows[:, 0])
        return ContactSet(i, j, image, branch, l, eps, rows[:, 0], force=rows[:, 1 : 1 + d])

    # -- interface --------------------------------------------------------
    def _prepare(self, F) -> tuple[np.ndarray, LammpsBoxes, np.ndarray, np.ndarray]:
        """F batch, its boxes, ``F' = Q^T F`` and the plain bin sizes (:meth:`_plan`)."""
        F = deformation_batch(F, self.rve)
        boxes = lammps_boxes(F, self._box_rve.cell)
        Fp = np.einsum("mai,maJ->miJ", boxes.rotation, F)  # F' = Q^T F
        return F, boxes, Fp, self._plan(boxes)

    def _virial_first_piola(self, Fp, p6, boxes) -> np.ndarray:
        """P = Q J sigma' F'^-T with sigma' = -p (docs/theory.md (11), §4), batched."""
        sigma = cauchy_from_pressure(p6, self.rve.dimension)
        return rotate_first_piola(boxes.rotation, first_piola_from_cauchy(Fp, sigma))

    def evaluate(self, F, *, tangent: bool = True) -> MicroResponse:
        """W, P, optional A and contact count for a batch of F (docs/theory.md (8)-(11))."""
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

        commands = [self._box_commands(h) for h in boxes.h]
        cell_maps = boxes.cell_map_inverse.astype(float)
        band = rule_band(boxes.h, self.rve.radii)

        def all_F():
            for m in range(M):
                self._run(commands[m], boxes.h[m], cell_maps[m], plain[m])
                p6[m] = self._pressure()
                W[m], count[m] = self._contact_sums(
                    Fp_inverse[m], F[m], band[m], tangent, Pn[m], A[m]
                )
                if self.debug:
                    Ppair[m] = self._pair_first_piola(Fp[m])
                if plain[m] != 0.0:
                    self._restore_bins()

        self._evaluate_guarded(all_F)
        scale = self.rve.kn / self.rve.volume
        P = self._virial_first_piola(Fp, p6, boxes)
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
                boxes, plain, lambda: (self._pressure(), self._pair_first_piola(Fp[0]))
            )

        p6, Pp = self._evaluate_guarded(sources)
        P = self._virial_first_piola(Fp, p6[None], boxes)[0]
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

        lammps_pairs, (i, j, L) = self._evaluate_guarded(pair_data)
        rve = self.rve
        Q = boxes.rotation[0]
        S = self._reference_fractional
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

    def _neighbour_list(self) -> tuple:
        """The pair style's neighbour list and the atom arrays, as the compiled readers take
        them: ``(fn, handle, list index, entries, x address, id address, local + ghosts)``."""
        ptr = self._pointers
        idx = self._list_index
        return (
            ptr.neighbours_fn,
            ptr.handle,
            idx,
            ptr.num_elements(idx),
            ptr.atom(b"x"),
            ptr.atom(b"id"),
            self.rve.n_particles + ptr.global_int(b"nghost"),
        )

    def _touching(self, Fp_inverse: np.ndarray, F: np.ndarray, band: float):
        """``(i, j, L)`` of the neighbour-list contacts by the shared rule (``contacts()``)."""
        return neighbour_touching_entries(
            *self._neighbour_list(),
            self.rve.radii,
            Fp_inverse,
            (F, *self._rule),
            band,
        )


def _set_exact_radii(lmp, rve: RVE) -> None:
    """Radii from the RVE itself, by atom id: LAMMPS writes data files with 16 digits,
    so the file's diameters can differ from ``2 r`` in the last bit."""
    n = rve.n_particles
    ids = np.asarray(lmp.numpy.extract_atom("id")[:n], dtype=np.int64)
    lmp.numpy.extract_atom("radius")[:n] = rve.radii[ids - 1]
