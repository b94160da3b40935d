"""The relaxed RVE in LAMMPS: the local minimum of E(F, w) at the fixed box of F (§7).

For one F and a start w_n (the committed fluctuations, docs/theory.md (12)-(16)):

1. The box of F as in the affine engine (``F H M = Q h``, :mod:`coupler.micro.affine.lammps`);
   LAMMPS works in the frame ``F' = Q^T F``, where the fluctuations are ``w' = Q^T w``.
   Positions ``x = h wrap(M^-1 S) + w'`` are scattered by atom id after the box
   (``relaxed.lammps_kernels.place_relaxed_at``) and every evaluation is
   ``run 0 post no`` (``rve_run.lmp``): ``pre no`` would return stale forces.
2. **Warm start** where the state holds its committed contact set (``state["contacts"]``,
   as natively): Newton on the smooth model of that set (its contacts keep
   ``kn eps^2 / 2`` on both sides of eps = 0; branch vectors of those neighbour-list
   entries from LAMMPS's positions), then the true set there, as
   ``relaxed.newton._Minimiser.warm`` (each held set solved to ``min(WARM_LOOSE scale,
   WARM_REDUCTION res at its start)``; the tight held solve is taken to the round-off
   floor of LAMMPS's forces).  LAMMPS runs only for the line-search trials: the true
   model at a held minimum is read from the run of that iterate
   (``LammpsRelaxer.again``), and the next held set is its own contacts
   (``LammpsRelaxer.held_of``).  On the default RVE from a committed state at an increment of 1e-4
   it cut 15-27 iterations with 700-1200 FIRE steps to 9-15 iterations without FIRE in 3
   of 4 directions.  A failure starts the usual path from w_n.
3. **Newton** steps with LAMMPS's forces and neighbour list: g = -f (LAMMPS's per-atom
   forces), the contacts (eps >= 0 from LAMMPS's positions, ghosts included) give
   K_ww (relaxed_kernels, one-sided Hessian of the set; rattlers with ``kn n n`` only)
   and the descent-safe direction of the native minimiser
   (``relaxed.newton.newton_direction``); a backtracking line search on E (summed from
   LAMMPS's overlaps) scatters every trial back and runs LAMMPS again.
4. **FIRE** (``min_style fire``, ``rve_relax_fire.lmp``, the native FIRE's parameters and
   unit masses: granular styles tally no energy, so CG stops at once) at the fixed box
   where a rearrangement defeats Newton: after ``NEWTON_BEFORE_FIRE`` iterations without
   convergence, from above ``FIRE_HANDOVER`` down to ``FIRE_TARGET`` of the force scale,
   and once at contact onset (no step lowers E or the residual, above the round-off
   floor) down to that floor.  FIRE first, from every start, was tried: on the 700-disc
   default RVE an increment of 1e-5 then took 23 000 FIRE steps (2.4 s) where Newton
   alone needs 5-10 iterations.
5. Stop when ``max_p |g_p| <= 1e-12 kn mean(eps)`` (eps of the start), as natively, or
   when LAMMPS's forces cannot resolve more: below the round-off floor
   (``ROUNDOFF_FLOOR`` x ``kn 4 eps_mach x_max``: LAMMPS computes overlaps from absolute
   coordinates, docs/lammps_engine.md) a Newton step that lowers the residual by less than
   ``STALL_RATIO`` (or none at all) ends the relaxation.  On the default RVE the floor is
   1.4e-10 to 3e-10 of kn mean(eps) and LAMMPS stops at 1e-11 to 4e-11; on the 70-disc
   example RVE below 1e-12.  w is centred (mean zero) and checked to be a strict minimum
   (K_ww of the non-rattlers' network positive definite; a saddle is left along its
   negative-curvature direction; a flat one, within ``FLAT_CURVATURE`` kn, along which no
   step lowers E, goes once to FIRE down to one contact force's round-off).
6. P from LAMMPS's virial (11) (equal to (15) at force balance), W from the overlaps,
   A_rel (16) from the contacts of the neighbour list: A_w, B and K_ww in the LAMMPS
   frame over the network (``relaxed.network_contacts``), one factorisation (that of the
   strict-minimum check; ``relaxed.condensed_tangent``), rotated back with Q.

The LAMMPS side (the box, one evaluation, FIRE) is :mod:`coupler.micro.relaxed.lammps_instance`;
this module is the minimiser that drives it and the pure evaluation.

Contacts are put in the canonical order (``contact_order``: image lexicographically
positive, or n = 0 and i < j; sorted by (i, j, n)) with the exact reference branch
``L = X_j - X_i + H n``, so sums do not depend on LAMMPS's list order.  Nothing carries
over between evaluations: each is a pure function of the state (w_n and its contact set)
and F, bitwise; the trial state holds the contact set of its own minimum.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from coupler.errors import InadmissibleState, InputError
from coupler.lammps.limits import LAMMPS_OVERLAP_ULPS
from coupler.micro.engine import deformation_batch
from coupler.micro.geometry.neighbours import check_relaxed_reach
from coupler.micro.relaxed import model as rk
from coupler.micro.relaxed.lammps_instance import LammpsRelaxer, _Frame, _Model, _NotCovered
from coupler.micro.relaxed.minimiser import Minimiser
from coupler.micro.relaxed.native import (
    GAP_RADII,
    RelaxedResult,
    condensed_tangent,
    find_rattlers,
)
from coupler.micro.relaxed.newton import (
    ARMIJO,
    FLAT_CURVATURE,
    MAX_ITERATIONS,
    RESIDUAL_TOLERANCE,
    Relaxation,
    contact_keys,
    force_free,
    negative_curvature,
    newton_direction,
)
from coupler.micro.state.store import MicroState
from coupler.tensors import as_deformation_batch, rotate_tangent

#: after NEWTON_BEFORE_FIRE Newton iterations without convergence, FIRE runs while the
#: force residual is above this fraction of kn * mean(eps) ... (as relaxed/newton.py)
FIRE_HANDOVER = 1e-6
#: ... down to this fraction, then Newton finishes
FIRE_TARGET = 1e-7
MAX_FIRE_STEPS = 100_000
#: no particle moves more than this many smallest radii in one Newton step (trust region;
#: a quarter of the native list's gap of half a radius)
STEP_RADII = 0.125
#: converged, where nothing lowers E or the residual, below this many units of
#: kn x 4 eps_mach x_max: the round-off of one LAMMPS contact force
ROUNDOFF_FLOOR = 8.0
#: Newton iterations over which a residual that has not halved (below FIRE_HANDOVER) counts
#: as stalled: FIRE then takes it to the round-off floor, once per relaxation
STALL_WINDOW = 10
#: below that floor, a Newton step that lowers the residual by less than this factor is in
#: the noise of LAMMPS's forces: converged
STALL_RATIO = 0.1
#: FIRE runs at a stalled contact onset after the first one (where it used to be refused):
#: the 128-sphere 3D packing of tests/test_micro_3d_relaxed.py sheared from its LAMMPS start
#: stalled at 3x the floor after a Newton step from the first FIRE's iterate
ONSET_RETRIES = 2
#: ... each to this fraction of the round-off floor (LAMMPS's force residual at the native
#: minimum of that packing: 0.1 of the floor, as in 2D)
ONSET_RETRY_TARGET = 0.25


class _RoundOff(Exception):
    """The line search is below what E and the residual resolve."""


def _floor(kn: float, x_max: float) -> float:
    return ROUNDOFF_FLOOR * LAMMPS_OVERLAP_ULPS * np.finfo(float).eps * x_max * kn


def roundoff_floor(lmp: LammpsRelaxer, F) -> float:
    """The force residual [N; 2D: N/m] below which a stalled relaxation at F counts as
    converged: ``ROUNDOFF_FLOOR`` x the round-off of one LAMMPS contact force,
    ``kn 4 eps_mach x_max`` (x_max: the box extent plus the ghost cutoff)."""
    F = as_deformation_batch(F, lmp.rve.dimension)[0]
    return _floor(lmp.rve.kn, lmp.frame(F).x_max)


class _Minimiser(Minimiser):
    """One relaxation in LAMMPS at a fixed box (module docstring, steps 2-4): the LAMMPS
    backend of the shared skeleton (``relaxed/minimiser.py``)."""

    name = "LAMMPS relaxation"
    warm_failures = (InadmissibleState, _RoundOff, _NotCovered)

    def __init__(self, lmp: LammpsRelaxer, fr: _Frame, w0p: np.ndarray, tol: float, keys=None):
        self.lmp, self.fr = lmp, fr
        rve = lmp.rve
        self.kn, self.N, self.d = rve.kn, rve.n_particles, rve.dimension
        #: the held model of the committed set ``keys`` at w0, from the same run and pass
        #: as the true model (the warm start's first held model)
        self.held0 = None
        if keys is None:
            self.model = lmp.at(fr, w0p)
        else:
            try:
                self.held0 = lmp.at(fr, w0p, keys)
            except _NotCovered:  # the warm start will fail on it again; the true model
                self.model = lmp.current(fr, w0p)
            else:
                self.model = lmp.again(fr, self.held0)
        c = self.model.c
        self.scale = self.kn * float(np.mean(c.overlap)) if len(c) else 0.0
        self.tol = tol
        self.target = tol * self.scale
        self.floor = _floor(rve.kn, fr.x_max)
        self.step_max = STEP_RADII * float(rve.radii.min())
        self.max_iterations = MAX_ITERATIONS
        self.it = self.last_fire = self.fire_steps = 0
        self.mu = 0.0
        self.factor = None
        self.onset_fire = False
        self.onset_retries = 0
        self.flat_fire = False
        self.warm_its, self.warm_start, self.warm_failure = 0, False, ""
        self.history: list[float] = []

    def _rattlers(self, c):
        return find_rattlers(c, self.N, self.d)

    def _result(self) -> tuple[Relaxation, np.ndarray]:
        """The relaxation and LAMMPS's virial pressure at its final state."""
        Q = self.fr.Q
        w = self.model.w @ Q.T
        res = self.model.res / self.scale if self.scale > 0 else 0.0
        rel = Relaxation(
            w, self.model.c, self.it, res, self.scale, self.fire_steps, 0, self.factor,
            self.warm_its, self.warm_start,
        )  # fmt: skip
        return rel, self.model.pressure

    # -- the warm start's hooks (``Minimiser.warm``): the held model of LAMMPS's branch
    # vectors of the held set's list entries (:class:`_HeldModel`), the true model read
    # from the same run (``LammpsRelaxer.again``); accepted at the tolerance or the
    # round-off floor of LAMMPS's forces
    def _warm_begin(self, keys):
        self._w0, self._wkeys = self.model, keys
        return self.held0 if self.held0 is not None else self.lmp.again(self.fr, self._w0, keys)

    def _warm_tolerance(self, tight: bool, loose: float) -> float:
        # tight: as far as LAMMPS's forces resolve (the round-off floor); else to
        # WARM_LOOSE of the force scale and WARM_REDUCTION of the residual the held set
        # starts from (every held set gets a Newton step, as natively)
        return max(self.target, self.floor if tight else loose)

    def _held_direction(self, held):
        return newton_direction(held, self.N, self.d, 0.0, self._rattlers(held.c), self.lmp.order)

    def _held_step(self, held, p):
        return self._backtrack(held, p, False, self._wkeys)

    def _true_of(self, held):
        return self.lmp.again(self.fr, held)

    def _warm_converged(self, held, true) -> bool:
        return true.res <= max(self.target, self.floor)

    def _warm_accept(self, true) -> None:
        self.model = true
        # converged as far as LAMMPS's forces resolve (as natively,
        # ``relaxed.newton._Minimiser._onset_roundoff``): no Newton step after
        self.target = max(self.target, self.floor)

    def _same_set(self, true) -> bool:
        self._wnew = contact_keys(true.c)
        return np.array_equal(self._wnew, self._wkeys)

    def _set_key(self, true) -> bytes:
        return self._wnew.tobytes()

    def _next_held(self, true):
        self._wkeys = self._wnew
        return self.lmp.held_of(true)  # the new set is true's contacts

    def _warm_budget(self) -> None:
        raise InadmissibleState("warm start: iteration budget")

    def _warm_fail(self, exc) -> None:
        self.warm_failure = str(exc) or type(exc).__name__
        self.model = self._w0

    def _fire(self, ftol: float | None = None):
        self.centred = False
        ftol = FIRE_TARGET * self.scale if ftol is None else ftol
        wp, steps = self.lmp.fire(self.fr, self.model.w, ftol, MAX_FIRE_STEPS)
        self.fire_steps += steps
        self.last_fire, self.mu = self.it, 0.0
        self.model = self.lmp.at(self.fr, wp)

    def _centre(self):
        """mean(w) = 0 in the frame of the RVE (as natively), then evaluate there."""
        Q = self.fr.Q
        w = self.model.w @ Q.T
        w = w - w.mean(axis=0)
        self.model = self.lmp.at(self.fr, w @ Q)

    def _strict_minimum(self) -> bool:
        """K_ww of the non-rattlers positive definite (keeps the factorisation for the
        tangent); at a saddle, a step along the negative curvature and False."""
        c = self.model.c
        # as natively (``relaxed.newton._Minimiser._finished``), only force-free particles
        # are held out: a rattler that carries force (a link of a compressed chain) is a
        # saddle to leave, not a particle to hold (holding the rattlers, the touching
        # lattice under shear 1.3, every disc such a link, was taken for a minimum at w = 0
        # with 2.2x the energy of the state native relaxation leaves it for); the tangent
        # reuses the factor where its network is the same (``relaxed.condensed_tangent``).
        # Force-free as far as LAMMPS resolves an overlap (its round-off from absolute
        # coordinates, ``self.floor / kn``): a contact at eps ~ 1e-18 m is no force
        hold = force_free(c, self.N, self.floor / self.kn)
        nc, self.factor = negative_curvature(self.kn, c, self.N, self.d, hold, self.lmp.order)
        if nc is None:
            return True
        v, lam = nc
        x = self.lmp.rve.positions @ self.fr.Fp.T + self.model.w  # current centres
        if float(np.sum(v * (x - x.mean(0)))) < 0.0:
            v = -v
        t = self.step_max / float(np.max(np.linalg.norm(v, axis=1)))
        for _ in range(60):
            new = self.lmp.at(self.fr, self.model.w + t * v)
            if new.E < self.model.E + 0.25 * t * t * lam:
                self.model, self.mu, self.centred = new, 0.0, False
                return False
            t *= 0.5
        if lam >= -FLAT_CURVATURE * self.kn:
            # a curvature within FLAT_CURVATURE kn of zero along which no step lowers E: the
            # -eps/|l| term of contacts at eps ~ 0, E rising along v as gaps close (the
            # default RVE dilated by 1e-2 from its committed state, benchmarks/bench_relaxed.py
            # direction 2: E = 2e-21 J, overlaps up to 1.5e-15 m, lam = -3.8e-12 kn, the
            # one-sided K_ww of the network indefinite, so no tangent).  The packing is
            # unjamming below what E resolves: FIRE on LAMMPS's forces, once, down to the
            # round-off of one contact force (there: E = 2.5e-24 J, every particle a rattler,
            # as natively); where it is still flat, it is round-off of a singular K_ww, as
            # natively (``relaxed.newton._Minimiser._finished``)
            if not self.flat_fire:
                self.flat_fire = True
                self._fire(self.floor / ROUNDOFF_FLOOR)
                return False
            return True
        raise InadmissibleState(
            "LAMMPS relaxation: at a saddle of E (K_ww has a negative eigenvalue) and no "
            "step along its direction lowers E"
        )

    def _newton_step(self):
        self.centred = False
        self.it += 1
        m = self.model
        p, self.mu = newton_direction(
            m, self.N, self.d, 0.01 * self.mu, self._rattlers(m.c), self.lmp.order
        )
        try:
            self.model = self._line_search(m, p, shifted=self.mu > 2e-10 * self.kn)
            if self.model.res <= self.floor and self.model.res > STALL_RATIO * m.res:
                self.target = max(self.target, self.floor)  # in the noise of LAMMPS's forces
            self.history.append(self.model.res)
            h = self.history
            if (
                not self.onset_fire
                and len(h) > STALL_WINDOW
                and min(h[-STALL_WINDOW:]) > 0.5 * h[-STALL_WINDOW - 1]
                and h[-1] <= FIRE_HANDOVER * self.scale
            ):
                # contacts switching at eps = 0 at every iteration (a packing near unjamming:
                # 1150-1160 contacts for 150 iterations at 1e-9 of the force scale on the
                # dilated default RVE); FIRE takes the residual to the round-off floor
                self.onset_fire = True
                self._fire(self.floor)
                self.target = max(self.target, self.floor)
        except _RoundOff:
            if m.res <= self.floor:
                self.target = max(self.target, self.floor)  # as far as LAMMPS resolves
                return
            if not self.onset_fire or self.onset_retries < ONSET_RETRIES:
                # contact onset: the contact set switches along every Newton step and E no
                # longer resolves the decrease; FIRE (first order, no model of the set) takes
                # the residual to the round-off floor of LAMMPS's forces.  Again (at most
                # ``ONSET_RETRIES`` times) where a Newton step from FIRE's iterate, just
                # below the floor and centred just above it, switched the set again: then
                # to ``ONSET_RETRY_TARGET`` of the floor, clear of it
                retry = self.onset_fire
                self.onset_retries += retry
                self.onset_fire = True
                self._fire(ONSET_RETRY_TARGET * self.floor if retry else self.floor)
                self.target = max(self.target, self.floor)
                return
            raise InadmissibleState(
                f"LAMMPS relaxation stalled at force residual {m.res / self.scale:.2e} of "
                f"kn*mean(overlap) (neither E nor the residual decreases along the Newton "
                f"step: contact onset; round-off floor {self.floor / self.scale:.1e})"
            ) from None

    def _line_search(self, m: _Model, p: np.ndarray, shifted: bool) -> _Model:
        """Backtracking on E (Armijo); where E cannot resolve the decrease, on the residual."""
        return self._backtrack(m, p, shifted, None)

    def _backtrack(self, m, p, shifted: bool, held):
        """:meth:`_line_search` on E, or on E_S of the ``held`` contact keys."""
        slope = float(np.sum(m.g * p))
        if not slope < 0.0:
            raise InadmissibleState(
                "LAMMPS relaxation: Newton direction is not a descent direction "
                f"(force residual {m.res / self.scale:.2e} of kn*mean(overlap))"
            )
        resolvable = -slope > 1e-13 * max(m.E, np.finfo(float).tiny)
        t_max = self.step_max / float(np.max(np.linalg.norm(p, axis=1)))
        t = min(1.0, t_max)
        for _ in range(50):
            new = self.lmp.at(self.fr, m.w + t * p, held)
            if resolvable:
                if new.E <= m.E + ARMIJO * t * slope:
                    if shifted and t == 1.0 and held is None:
                        return self._expand(m, p, new, t_max)
                    return new
            elif new.res < m.res and new.E <= m.E * (1.0 + 1e-12):
                return new
            elif t < 0.1:
                raise _RoundOff
            t *= 0.5
        raise InadmissibleState(
            f"LAMMPS relaxation: line search failed at force residual {m.res / self.scale:.2e} "
            f"of kn*mean(overlap) (the energy does not decrease along the Newton direction)"
        )

    def _expand(self, m, p, best, t_max):
        """From an accepted full step of a shifted system, double t while E falls."""
        t = 1.0
        while 2.0 * t <= t_max:
            new = self.lmp.at(self.fr, m.w + 2.0 * t * p)
            if not new.E < best.E:
                break
            t, best = 2.0 * t, new
        return best


def evaluate(
    lmp: LammpsRelaxer, F, state: MicroState, *, tangent: bool = True, tol=RESIDUAL_TOLERANCE
) -> RelaxedResult:
    """Relax in LAMMPS from ``state`` at F; W, P (15), A_rel (16) and the trial state.

    A pure function of (F, ``state["fluctuation"]``): the instance keeps nothing
    between calls that enters the result, and ``state`` is not modified.
    """
    rve = lmp.rve
    d = rve.dimension
    F = deformation_batch(F, rve)[0]
    w0 = np.asarray(state["fluctuation"], dtype=float)
    if w0.shape != (rve.n_particles, d) or not np.all(np.isfinite(w0)):
        raise InputError(
            f"relaxed state: fluctuation must be a finite ({rve.n_particles}, {d}) array "
            f"for this RVE, got shape {w0.shape}"
        )

    # the native relaxed engine's limit of F alone (its contact search cannot serve F), so
    # that both relaxed engines answer the same F: LAMMPS's own limits took the thin box
    # diag(5e-4, 2), whose FIRE run had not ended after 6 minutes
    check_relaxed_reach(rve, F, GAP_RADII * float(rve.radii.min()))
    # the box and its limits first: a larger "neigh_modify one" than the instance has
    # restarts it, which the guarded run then does before it uses the instance
    fr = lmp.frame(F)

    def run():
        lmp.enter(fr)
        keys = np.asarray(state["contacts"], dtype=np.int64) if "contacts" in state else None
        m = _Minimiser(lmp, fr, w0 @ fr.Q, tol, keys)
        if "contacts" in state and m.model.res > m.target:
            m.warm(keys)
        rel, p6 = m.solve()
        lmp.leave(fr)
        return rel, p6

    rel, p6 = lmp.evaluate_guarded(run)
    return _result(lmp, fr, rel, p6, state, tangent)


def _result(lmp, fr, rel, p6, state, tangent) -> RelaxedResult:
    rve = lmp.rve
    V = rve.volume
    c = rel.contacts
    # the rattlers and the tangent over the contacts that bear as far as LAMMPS resolves an
    # overlap (its round-off from absolute coordinates, not the native few ulps of r_i + r_j:
    # a contact at eps ~ 1e-18 m carries no force; counted, it stiffened the touching lattice
    # under shear 1.3 into a tangent with A_1212 < 0 where the native engine, which leaves
    # such contacts out, finds no strict minimum)
    resolved = c.overlap > _floor(rve.kn, fr.x_max) / rve.kn
    cb = c if resolved.all() else rk.subset(c, resolved)
    rattler = find_rattlers(cb, rve.n_particles, rve.dimension)
    A_rel = A_w = None
    if tangent:
        A_rel, A_w = condensed_tangent(rve.kn, cb, rattler, V, rel.factor, lmp.order)
        Q = fr.Q[None]
        A_rel, A_w = rotate_tangent(Q, A_rel[None])[0], rotate_tangent(Q, A_w[None])[0]
    P = lmp.virial_first_piola(fr.Fp[None], p6[None], fr.boxes)[0]
    # the record's contacts in the frame of the RVE
    c_rve = replace(c, current_branch=c.current_branch @ fr.Q.T)
    rel = replace(rel, contacts=c_rve, factor=None)
    return RelaxedResult(
        energy=rk.energy(rve.kn, c) / V,
        first_piola=P,
        tangent=A_rel,
        tangent_fixed_w=A_w,
        contacts=len(c),
        state=state.replace(fluctuation=rel.fluctuation, rattler=rattler, contacts=contact_keys(c)),
        relaxation=rel,
    )
