"""One RVE in a LAMMPS box: the instance both LAMMPS engines (affine and relaxed) use.

A fresh instance reads the RVE from a data file (``rve_setup.lmp``, the contact law's
``pair_style`` and ``pair_coeff`` from :meth:`~coupler.micro.contact.law.ContactLaw.lammps_pair`),
sets the radii exactly, and runs the owner's further setup (``after_setup``: the relaxed
engine's pair style, masses and FIRE).  For one F it sets the box of ``F H M = Q h``
(:mod:`coupler.lammps.box`) with the binning that F needs (:mod:`coupler.lammps.limits`),
and runs ``run 0 post no`` once the owner has placed the atoms.  Any failure drops the
instance; the next call starts a fresh one (:meth:`guarded`), and a "Neighbor list
overflow" is retried with 4x ``neigh_modify one`` (:meth:`evaluate_guarded`).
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
from coupler.rve import RVE, right_handed
from coupler.tensors import (
    cauchy_from_pressure,
    first_piola_from_cauchy,
    rotate_first_piola,
)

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


class RveInBox:
    """A LAMMPS instance holding one RVE (module docstring).

    Parameters
    ----------
    rve : RVE
    law : ContactLaw
        The contact law ``rve_setup.lmp`` renders.
    skin_fraction : float
        Neighbour skin as a fraction of the largest radius sum.
    pair_list : str
        The pair style whose neighbour list the owner reads (after ``after_setup``).
    after_setup : callable, optional
        ``after_setup(lmp)``: further setup of every fresh instance.
    comm : mpi4py communicator, optional
        Of size 1 (default ``MPI.COMM_SELF``): one RVE runs on one rank.
    log : str, optional
        LAMMPS log file (default: none).
    neigh_one : int
        ``neigh_modify one`` at the start; raised from each batch's F as needed.

    Attributes
    ----------
    lmp : lammps.lammps or None
        The instance (None between a failure and the next :meth:`guarded`).
    pointers : LammpsPointers
        Its arrays, for the compiled readers.
    list_index : int or None
        The pair style's neighbour list (None until the next run finds it).
    """

    def __init__(self, rve: RVE, law, *, skin_fraction: float, pair_list: str,
                 after_setup=None, comm=None, log: str | None = None,
                 neigh_one: int = 2000):  # fmt: skip
        if comm is not None and comm.Get_size() != 1:
            raise InputError(
                f"the LAMMPS engine runs one RVE on one rank; got a communicator of size "
                f"{comm.Get_size()} (use one engine per rank on MPI.COMM_SELF)"
            )
        self.rve, self.law = rve, law
        self.pair_list = pair_list
        self.after_setup = after_setup
        self.comm, self.log = comm, log
        self.neigh_one = int(neigh_one)
        # LAMMPS sees the equivalent right-handed cell (the same lattice); the
        # images of contacts() are recovered in the RVE's own cell
        self.box_rve = right_handed(rve)
        self.fractional = np.linalg.solve(self.box_rve.cell, self.box_rve.positions.T).T
        self.reference_fractional = np.linalg.solve(rve.cell, rve.positions.T).T
        self.box_template = load_template(f"rve_box_{rve.dimension}d")
        self.run_commands = load_template("rve_run").render_commands()
        self.skin = float(skin_fraction * 2.0 * rve.radii.max())
        self.binning = neighbour_binning(rve.radii)
        self.own_bins = load_template("rve_own_bins").render_commands(
            skin=self.skin, **self.binning
        )
        self.lmp = None
        self.pointers = None
        self.list_index = None
        self.start()

    # -- lifecycle --------------------------------------------------------
    def start(self) -> None:
        """A fresh LAMMPS instance with the RVE loaded (``rve_setup.lmp``)."""
        rve = self.rve
        lmp = open_lammps(self.comm, log=self.log)
        try:
            with lammps_folder(prefix="twoscale-rve-") as tmp:
                data = write_lammps_data(rve, tmp / "rve.data")
                setup = render_template(
                    "rve_setup",
                    dimension=rve.dimension,
                    data_file=str(data),
                    **self.law.lammps_pair("granular"),
                    skin=self.skin,
                    neigh_one=self.neigh_one,
                    neigh_page=max(100000, 20 * self.neigh_one),
                    **self.binning,
                )
                run_commands(lmp, setup)
            _set_exact_radii(lmp, rve)
            if self.after_setup is not None:
                self.after_setup(lmp)
            if lmp.extract_atom_datatype("id") != 0:  # LAMMPS_INT: 32-bit tagint
                raise LammpsError("this LAMMPS build has 64-bit atom ids; the engine needs 32-bit")
            self.pointers = LammpsPointers(lmp)
        except BaseException:
            lmp.close()
            raise
        self.lmp = lmp
        self.list_index = None

    def discard(self) -> None:
        """Drop the instance after a failure; the next call starts a fresh one."""
        lmp, self.lmp = self.lmp, None
        if lmp is not None:
            lmp.close()

    def close(self) -> None:
        """Close the instance (idempotent); a later evaluation starts a fresh one."""
        self.discard()

    def guarded(self, fn, *args):
        """Run ``fn``; after any failure drop the instance, so the owner stays usable."""
        if self.lmp is None:
            self.start()
        try:
            return fn(*args)
        except BaseException:
            self.discard()
            raise

    def evaluate_guarded(self, fn):
        """:meth:`guarded`; on "Neighbor list overflow" retry with 4x ``neigh_modify one``."""
        for attempt in range(OVERFLOW_RETRIES + 1):
            try:
                return self.guarded(fn)
            except LammpsError as exc:
                if "Neighbor list overflow" not in str(exc) or attempt == OVERFLOW_RETRIES:
                    raise
                self.neigh_one *= 4  # the instance was discarded; restarts with it

    # -- the box of one F ---------------------------------------------------
    def prepare(self, F: np.ndarray) -> tuple[np.ndarray, LammpsBoxes, np.ndarray, np.ndarray]:
        """For a checked F batch (M, d, d) (``coupler.micro.engine.deformation_batch``): F,
        its boxes, ``F' = Q^T F`` and the plain bin sizes (:meth:`plan`)."""
        boxes = lammps_boxes(F, self.box_rve.cell)
        Fp = np.einsum("mai,maJ->miJ", boxes.rotation, F)  # F' = Q^T F
        return F, boxes, Fp, self.plan(boxes)

    def plan(self, boxes: LammpsBoxes) -> np.ndarray:
        """Check the batch against the limits of ``coupler/lammps/limits.py``; size
        ``neigh_modify one``.

        Returns the plain bin size per F (0: the RVE's own binning).  A larger
        ``one`` than the instance has restarts it (on the next :meth:`guarded`).
        """
        rve = self.rve
        collections = SIZE_COLLECTIONS if self.binning["neigh_style"] == "multi" else 1
        smallest = 2.0 * float(rve.radii.min() if collections > 1 else rve.radii.max())
        plan = neighbour_plan(
            boxes.h, rve.radii, rve.volume, self.skin, smallest + self.skin, collections
        )
        if plan.neigh_one > self.neigh_one:
            self.neigh_one = plan.neigh_one
            self.discard()
        return plan.plain_binsize

    def box_commands(self, h: np.ndarray) -> list[str]:
        """The rendered box template for the upper-triangular box h."""
        box = {"lx": float(h[0, 0]), "ly": float(h[1, 1]), "xy": float(h[0, 1])}
        if self.rve.dimension == 3:
            box.update(lz=float(h[2, 2]), xz=float(h[0, 2]), yz=float(h[1, 2]))
        return self.box_template.render_commands(**box)

    def set_bins(self, plain_binsize: float) -> None:
        """The binning of one F: plain bins of ``plain_binsize > 0`` (``rve_plain_bins.lmp``),
        an all-pairs search for ``< 0`` (``limits.NSQ``, ``rve_nsq.lmp``), the RVE's own for 0;
        the caller restores the own binning afterwards (:meth:`restore_bins`)."""
        lmp = self.lmp
        if plain_binsize > 0.0:
            run_command_list(
                lmp,
                load_template("rve_plain_bins").render_commands(
                    skin=self.skin, binsize=float(plain_binsize)
                ),
            )
            self.list_index = None
        elif plain_binsize < 0.0:  # NSQ: a box much thinner than the cutoff
            run_command_list(lmp, load_template("rve_nsq").render_commands(skin=self.skin))
            self.list_index = None

    def restore_bins(self) -> None:
        """The RVE's own binning again, after an F with plain bins or nsq
        (``rve_own_bins.lmp``)."""
        run_command_list(self.lmp, self.own_bins)
        self.list_index = None

    def run(self) -> None:
        """``run 0 post no`` (``rve_run.lmp``) at the atoms' current places; the neighbour
        list is found after the first run since a rebinning."""
        run_command_list(self.lmp, self.run_commands)
        if self.list_index is None:
            self.list_index = self.lmp.find_pair_neighlist(self.pair_list)

    def pressure(self) -> np.ndarray:
        """The virial pressure ``[xx, yy, zz, xy, xz, yz]`` [Pa] of the last run.

        In 2D LAMMPS divides by the cell area and calls the unit N/m; with our forces
        per unit thickness (N/m) that is Pa (docs/theory.md, Units).
        """
        return self.pointers.compute_vector(b"p", 6)

    def virial_first_piola(self, Fp, p6, boxes) -> np.ndarray:
        """P = Q J sigma' F'^-T with sigma' = -p (docs/theory.md (11), §4), batched."""
        sigma = cauchy_from_pressure(p6, self.rve.dimension)
        return rotate_first_piola(boxes.rotation, first_piola_from_cauchy(Fp, sigma))

    def neighbour_list(self) -> tuple:
        """The pair style's neighbour list and the atom arrays, as the compiled readers take
        them: ``(fn, handle, list index, entries, x address, id address, local + ghosts)``."""
        ptr = self.pointers
        idx = self.list_index
        return (
            ptr.neighbours_fn,
            ptr.handle,
            idx,
            ptr.num_elements(idx),
            ptr.atom(b"x"),
            ptr.atom(b"id"),
            self.rve.n_particles + ptr.global_int(b"nghost"),
        )


def _set_exact_radii(lmp, rve: RVE) -> None:
    """Radii from the RVE itself, by atom id: LAMMPS writes data files with 16 digits,
    so the file's diameters can differ from ``2 r`` in the last bit."""
    n = rve.n_particles
    ids = np.asarray(lmp.numpy.extract_atom("id")[:n], dtype=np.int64)
    lmp.numpy.extract_atom("radius")[:n] = rve.radii[ids - 1]
