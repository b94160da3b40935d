"""One LAMMPS instance set up for relaxed evaluations (coupler/micro/relaxed/lammps_minimiser.py).

:class:`LammpsRelaxer` is the LAMMPS side of the relaxed RVE (docs/theory.md §7,
docs/relaxed.md "LAMMPS relaxed"): the box of one F (:meth:`~LammpsRelaxer.frame`,
:meth:`~LammpsRelaxer.enter`), one evaluation at the fluctuations w' — positions
scattered by atom id, ``run 0 post no``, LAMMPS's forces and the contacts of its
neighbour list in the canonical order (:meth:`~LammpsRelaxer.at`; with a held contact
set, the smooth model of that set) — and FIRE at the fixed box
(:meth:`~LammpsRelaxer.fire`, ``min_style fire`` with the native FIRE's parameters and
unit masses, ``lammps_inputs/rve_relaxed_setup.lmp``).  The minimiser that drives it is
:mod:`coupler.micro.relaxed.lammps_minimiser`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coupler.errors import InadmissibleState, LammpsError
from coupler.lammps.instance import RveInBox
from coupler.lammps.runtime import load_template, run_command_list
from coupler.micro.contact import ContactLaw, keys
from coupler.micro.contact.record import Contacts
from coupler.micro.engine import deformation_batch
from coupler.micro.relaxed import fire as fire_params
from coupler.micro.relaxed import model as rk
from coupler.micro.relaxed.lammps_kernels import (
    canonical_entries,
    fluctuations_at,
    forces_at,
    held_gradient,
    list_contacts,
    neighbour_overlaps,
    place_relaxed_at,
)
from coupler.micro.relaxed.native import NeighbourCache

#: largest FIRE move per step, in units of the smallest radius
FIRE_DMAX_RADII = 0.1
#: neighbour skin of the relaxed instance (fraction of the largest radius sum): FIRE checks
#: the list and rebuilds it after a move of half the skin
RELAXED_SKIN_FRACTION = 0.02


@dataclass(frozen=True)
class _Frame:
    """The LAMMPS box of one F: rotation Q, box h, M^-1 (float), F' = Q^T F."""

    F: np.ndarray
    Q: np.ndarray
    h: np.ndarray
    h_inverse: np.ndarray
    cell_map_inverse: np.ndarray
    Fp: np.ndarray
    Fp_inverse: np.ndarray
    boxes: object
    plain_binsize: float
    x_max: float


class _Model:
    """One LAMMPS evaluation at w' (LAMMPS frame): contacts, E, g = -f, residual."""

    def __init__(self, kn, wp, c, forces, pressure):
        self.kn = kn
        self.w = wp
        self.c = c
        self.E = rk.energy(kn, c)
        self.g = -forces
        self.res = float(np.max(np.sqrt(np.einsum("pa,pa->p", self.g, self.g)), initial=0.0))
        self.pressure = pressure
        #: the LAMMPS run it was read from (``LammpsRelaxer.again``)
        self.run = -1


class _NotCovered(Exception):
    """A held contact is not in LAMMPS's neighbour list (it opened beyond the skin)."""


class _HeldModel:
    """The smooth model E_S of a held contact set S at w' (LAMMPS frame): every contact of S
    keeps ``kn eps^2 / 2`` on both sides of eps = 0, summed over LAMMPS's branch vectors of
    those neighbour-list entries; g_S from the same sums (``relaxed.model.gradient``)."""

    def __init__(self, kn, wp, c, n_particles):
        self.kn = kn
        self.w = wp
        self.c = c
        self.E = rk.energy(kn, c)
        # rk.gradient's sums, compiled (bitwise the same)
        self.g = held_gradient(kn, c.i, c.j, c.current_branch, c.distance, c.overlap, n_particles)
        self.res = float(np.max(np.sqrt(np.einsum("pa,pa->p", self.g, self.g)), initial=0.0))
        self.run = -1


class LammpsRelaxer:
    """A LAMMPS instance set up for relaxed evaluations (module docstring, steps 1-3).

    Not an engine by itself: :class:`~coupler.micro.relaxed.lammps.RelaxedLammpsEngine`
    wraps it.  The RVE in its box is a :class:`~coupler.lammps.instance.RveInBox`, whose
    setup this adds the relaxed pair style, unit masses and FIRE to.

    Parameters
    ----------
    rve : RVE
    comm, log, neigh_one
        Of :class:`~coupler.lammps.instance.RveInBox`.
    """

    skin_fraction = RELAXED_SKIN_FRACTION
    #: the pair style of rve_relaxed_setup.lmp, whose neighbour list is read
    pair_list = "gran/hooke"
    #: LAMMPS runs (and box changes, FIRE) so far: a model read after run k has
    #: ``run == k``, and while ``runs`` is still k LAMMPS's arrays are those of that run
    runs = 0

    def __init__(self, rve, *, comm=None, log: str | None = None, neigh_one: int = 2000):
        self.rve = rve
        self.law = ContactLaw.from_rve(rve)
        self.box = RveInBox(
            rve, self.law, skin_fraction=self.skin_fraction, pair_list=self.pair_list,
            after_setup=self._after_setup, comm=comm, log=log, neigh_one=neigh_one,
        )  # fmt: skip

    def close(self) -> None:
        """Close the LAMMPS instance (idempotent); a later evaluation starts a fresh one."""
        self.box.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _after_setup(self, lmp) -> None:
        self.runs += 1
        rve = self.rve
        t_unit = float(np.sqrt(1.0 / rve.kn))
        commands = load_template("rve_relaxed_setup").render_commands(
            **self.law.lammps_pair(self.pair_list),
            dmax=FIRE_DMAX_RADII * float(rve.radii.min()),
            tmax=fire_params.DT_MAX / fire_params.DT_START,
            timestep=fire_params.DT_START * t_unit,
            alpha0=fire_params.ALPHA_START,
            alphashrink=fire_params.F_ALPHA,
            delaystep=fire_params.N_MIN,
            dtgrow=fire_params.F_INC,
            dtshrink=fire_params.F_DEC,
        )
        if rve.dimension == 2:
            commands += load_template("rve_enforce2d").render_commands()
        run_command_list(lmp, commands)
        S = np.linalg.solve(rve.cell, rve.positions.T).T
        self._image_rule = (np.linalg.inv(rve.cell), np.ascontiguousarray(S))
        #: the fill-reducing particle order of K_ww, fixed per RVE as natively (relaxed/ldl.py)
        self.order = NeighbourCache(rve).order

    def evaluate_guarded(self, fn):
        """Run ``fn`` on the instance (``RveInBox.evaluate_guarded``)."""
        return self.box.evaluate_guarded(fn)

    def virial_first_piola(self, Fp, p6, boxes):
        """P from LAMMPS's virial (docs/theory.md (11), ``RveInBox.virial_first_piola``)."""
        return self.box.virial_first_piola(Fp, p6, boxes)

    # -- one F ----------------------------------------------------------------
    def frame(self, F: np.ndarray) -> _Frame:
        """The box of one F (checked against the engine's limits, :meth:`_plan`)."""
        F1, boxes, Fp, plain = self.box.prepare(deformation_batch(F, self.rve))
        h = boxes.h[0]
        x_max = float(np.abs(h).sum(axis=1).max()) + 2.0 * 2.0 * float(self.rve.radii.max())
        return _Frame(
            F=F1[0],
            Q=boxes.rotation[0],
            h=h,
            h_inverse=np.linalg.inv(h),
            cell_map_inverse=boxes.cell_map_inverse[0].astype(float),
            Fp=Fp[0],
            Fp_inverse=np.linalg.inv(Fp[0]),
            boxes=boxes,
            plain_binsize=float(plain[0]),
            x_max=x_max,
        )

    def enter(self, fr: _Frame) -> None:
        """Set the box of ``fr`` (and plain bins or nsq where the F needs them)."""
        self.runs += 1
        self.box.set_bins(fr.plain_binsize)
        run_command_list(self.box.lmp, self.box.box_commands(fr.h))

    def leave(self, fr: _Frame) -> None:
        self.runs += 1
        if fr.plain_binsize != 0.0:
            self.box.restore_bins()

    def at(self, fr: _Frame, wp: np.ndarray, held: np.ndarray | None = None):
        """Scatter ``x = h wrap(M^-1 S) + w'``, ``run 0 post no``, read forces and contacts.

        With ``held`` (contact key rows, ``Contacts.key``): the
        :class:`_HeldModel` of that set instead (raises :class:`_NotCovered` where one of
        them is not in the neighbour list).
        """
        box = self.box
        ptr = box.pointers
        n = self.rve.n_particles
        wp = np.ascontiguousarray(wp)
        place_relaxed_at(
            box.fractional, fr.cell_map_inverse, fr.h, wp, n, ptr.atom(b"x"), ptr.atom(b"id")
        )
        self._moving(fr, box.run_commands)
        self.runs += 1
        if box.list_index is None:
            box.list_index = box.lmp.find_pair_neighlist(self.pair_list)
        return self._read(fr, wp, held)

    def current(self, fr: _Frame, wp: np.ndarray) -> _Model:
        """The true model at w' from LAMMPS's arrays as the last run left them (the caller
        knows that run was at w')."""
        return self._read(fr, wp, None)

    def again(self, fr: _Frame, model, held: np.ndarray | None = None):
        """The model at ``model.w`` (true, or with ``held`` the held set's), read from the
        LAMMPS run that gave ``model`` where no run has come since (LAMMPS's positions,
        forces, virial and neighbour list are still that run's: the same numbers a fresh
        run at ``model.w`` gives, bitwise), else from a fresh run (:meth:`at`).

        The warm start reads the true model at the end of each held solve, and the held
        model of a new set, this way: one run instead of three."""
        if model.run != self.runs:
            return self.at(fr, model.w, held)
        touching = getattr(model, "touching", None)
        if held is None and touching is not None:  # found by the held model's pass
            m = self._model(fr, model.w, touching)
            m.run = self.runs
            return m
        return self._read(fr, model.w, held)

    def held_of(self, model: _Model) -> _HeldModel:
        """The held model of ``model``'s own contact set at its w' (no run, no read: its
        contacts are exactly the rows :meth:`again` would find, in the same order)."""
        m = _HeldModel(self.rve.kn, model.w, model.c, self.rve.n_particles)
        m.run = model.run
        return m

    def _read(self, fr: _Frame, wp: np.ndarray, held):
        m = self._model(fr, wp) if held is None else self._held_model(fr, wp, held)
        m.run = self.runs
        return m

    def _held_model(self, fr: _Frame, wp: np.ndarray, held: np.ndarray) -> _HeldModel:
        n = self.rve.n_particles
        held = np.ascontiguousarray(held, dtype=np.int64)
        listed = self._listed(fr, wp, held) if len(held) else None
        if listed is None:  # the general path: every entry, canonical, then the held rows
            d = self.rve.dimension
            entries = neighbour_overlaps(*self.box.neighbour_list(), self.rve.radii, d, -np.inf)
            c = self._contacts(fr, wp, *entries)
            rows = keys.match_sorted(c.key(), held)
            if np.any(rows < 0):
                raise _NotCovered
            return _HeldModel(self.rve.kn, wp, rk.subset(c, rows), n)
        touching, c, found = listed
        if found < len(held):
            raise _NotCovered
        m = _HeldModel(self.rve.kn, wp, c, n)
        m.touching = touching  # the true contacts of the same run (``again``)
        return m

    def _model(self, fr: _Frame, wp: np.ndarray, c: Contacts | None = None) -> _Model:
        ptr = self.box.pointers
        n, d = self.rve.n_particles, self.rve.dimension
        forces = forces_at(n, d, ptr.atom(b"f"), ptr.atom(b"id"))
        if c is None:
            listed = self._listed(fr, wp, np.zeros((0, 2 + d), dtype=np.int64))
            c = None if listed is None else listed[0]
        if c is None:
            p, q, l, dist, eps = neighbour_overlaps(*self.box.neighbour_list(), self.rve.radii, d)
            c = self._contacts(fr, wp, p, q, l, dist, eps)
        return _Model(self.rve.kn, wp, c, forces, self.box.pressure())

    def _listed(self, fr, wp, held):
        """``(touching, held rows, found)`` as canonical contacts in one compiled pass over
        the list (``relaxed.lammps_kernels.list_contacts``; the same numbers as
        :meth:`_contacts`, bitwise); None where its packed codes do not fit (the general
        path)."""
        rve = self.rve
        Hinv, S = self._image_rule
        touching, rows, found = list_contacts(
            *self.box.neighbour_list(), rve.radii, wp, fr.Fp_inverse, rve.cell, Hinv,
            rve.positions, S, held,
        )  # fmt: skip
        if found < 0:
            return None

        def contacts(cols):
            i, j, image, L, l, dist, eps = cols
            return Contacts(i, j, image, L, l, eps, dist, index=np.arange(len(i)))

        return contacts(touching), contacts(rows), found

    def _contacts(self, fr, wp, p, q, l, dist, eps) -> Contacts:
        """Canonical contacts (LAMMPS frame) with the exact reference branch ``X_j - X_i + H n``
        (``relaxed.lammps_kernels.canonical_entries``), sorted by (i, j, n)."""
        rve = self.rve
        Hinv, S = self._image_rule
        i, j, image, L, l = canonical_entries(
            p, q, l, wp, fr.Fp_inverse, rve.cell, Hinv, rve.positions, S
        )
        order = keys.packed_order(i, j, image, rve.n_particles)
        i, j = i[order], j[order]
        return Contacts(
            i, j, image[order], L[order], l[order], eps[order], dist[order],
            index=np.arange(len(i)),
        )  # fmt: skip

    def _moving(self, fr: _Frame, commands: list[str]) -> None:
        """Run commands that move atoms (``run 0``, FIRE); LAMMPS's "Lost atoms" is refused
        in one line (:class:`~coupler.errors.InadmissibleState`).

        LAMMPS wraps an atom back into the box by one period only and loses one that moved
        farther between two neighbour-list builds.  FIRE caps a step by ``dmax`` before its
        velocity update, so where particles overlap many images of one much larger than the
        cell (a disc 6 cells across: stiffness of some hundred contacts against a step sized
        for one) a step can carry a particle across the box.  The native relaxed engine has
        no box to leave and evaluates such RVEs."""
        try:
            run_command_list(self.box.lmp, commands)
        except LammpsError as exc:
            if "Lost atoms" not in str(exc):
                raise
            width = 1.0 / float(np.max(np.linalg.norm(fr.h_inverse, axis=1)))
            diameter = 2.0 * float(self.rve.radii.max())
            raise InadmissibleState(
                f"LAMMPS relaxed: a particle moved farther than the box in one step and LAMMPS "
                f'lost it ("Lost atoms"): the largest particle is {diameter / width:.3g} box '
                f"widths across ({diameter:.3g} m, box {width:.3g} m thin); the native relaxed "
                f"engine evaluates this RVE"
            ) from None

    def fire(
        self, fr: _Frame, wp: np.ndarray, ftol: float, max_steps: int
    ) -> tuple[np.ndarray, int]:
        """LAMMPS FIRE from w' to a largest force norm of ``ftol`` or ``max_steps`` steps;
        returns (w', steps)."""
        box = self.box
        ptr = box.pointers
        n = self.rve.n_particles
        place_relaxed_at(
            box.fractional, fr.cell_map_inverse, fr.h, np.ascontiguousarray(wp), n,
            ptr.atom(b"x"), ptr.atom(b"id"),
        )  # fmt: skip
        self.runs += 1
        before = int(box.lmp.extract_global("ntimestep"))
        self._moving(
            fr,
            load_template("rve_relax_fire").render_commands(
                ftol=float(ftol), max_steps=int(max_steps)
            ),
        )
        steps = int(box.lmp.extract_global("ntimestep")) - before
        box.list_index = None
        w = fluctuations_at(
            box.fractional, fr.cell_map_inverse, fr.h, fr.h_inverse, n,
            ptr.atom(b"x"), ptr.atom(b"id"),
        )  # fmt: skip
        return w, steps
