"""The minimiser of the relaxed RVE: E(F, w) over w at fixed F (docs/theory.md (14)).

Newton on the fluctuations with the sparse K_ww of the current contact set:

* **Unknowns**: particles with at least one contact to another particle; the
  others (no contact) carry no force and keep their w.  The translations are
  pinned by holding one particle (the one with most contacts) in the linear
  solves; the result is shifted to mean(w) = 0 at the end.
* **Rattlers** (fewer than d + 1 contacts to non-rattlers, found iteratively,
  relaxed.py) stay unknowns, but their contacts enter K with the Gauss-Newton
  part ``kn n n`` only: their compressed contacts push them out of contact
  without the negative curvature of the -eps/|l| term.
* **Descent-safe direction**: ``(K + mu I) p = -g``, factorised as a symmetric
  LDL^T without pivoting (relaxed/ldl.py, so the pivots give the inertia).
  ``mu = 1e-10 kn`` (it only lifts the null directions of floppy particles;
  Newton stays quadratic in practice) while that is positive definite;
  otherwise the smallest of a short list of shifts up to a Gershgorin bound of
  the negative part that makes it so (``newton_direction``).
* **Line search** on E (Armijo, backtracking), no particle moving more than
  a quarter of the neighbour-list gap per step (a trial step stays inside the
  list); a full step from a shifted system is extended while E falls.  Where
  the predicted decrease is below what E resolves in floating point, a step is
  accepted when it lowers the force residual instead.
* **Contact onset** (E is only C^1: its Hessian jumps where eps = 0): every
  iterate uses the one-sided Hessian of its own contact set, i.e. the Newton
  step of the quadratic model of that set, and the set is updated at the next
  iterate; the line search on the true E keeps every step a descent step.
  There is no explicit anti-cycling rule beyond that: a set that keeps
  switching ends in the iteration limit or in FIRE (below).
* **Saddles**: where g = 0 but K_ww of the non-rattlers has a negative
  eigenvalue, a step along its eigenvector (sign fixed by the geometry, so
  objectivity holds) leaves the saddle and Newton goes on.
* **Rearrangements**: after ``NEWTON_BEFORE_FIRE`` iterations without
  convergence FIRE (relaxed/fire.py) takes the state to ``FIRE_TARGET`` of the
  force scale and Newton finishes.
* **Stop** when ``max_p |g_p| <= tol * kn * mean(eps)`` (the force scale of the
  start), or, where no step can lower E or the residual any more, when the
  residual is within the round-off floor of the force sums (``ROUNDOFF_FLOOR``);
  otherwise :class:`~coupler.errors.InadmissibleState` says why (iteration
  limit, failed line search, residual stalled above the round-off floor).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse.linalg as spla
from numba import njit

from coupler.errors import InadmissibleState
from coupler.micro.contact import harmonic
from coupler.micro.contact.keys import member
from coupler.micro.geometry.neighbours import max_distance
from coupler.micro.relaxed import ldl
from coupler.micro.relaxed import model as rk
from coupler.micro.relaxed.fire import fire
from coupler.micro.relaxed.minimiser import (  # noqa: F401 (names of this module's API)
    FIRE_HANDOVER,
    FIRE_TARGET,
    MAX_FIRE_STEPS,
    NEWTON_BEFORE_FIRE,
    WARM_INDEFINITE,
    WARM_ITERATIONS,
    WARM_LOOSE,
    WARM_REDUCTION,
    Minimiser,
)

#: force residual relative to the force scale kn * mean(eps) at which Newton stops
RESIDUAL_TOLERANCE = 1e-12
MAX_ITERATIONS = 200
#: where E cannot resolve the Newton decrease and the residual no longer falls, the
#: relaxation counts as converged if the residual is below this many ulps of
#: kn * (r_i + r_j)_max: the round-off of one contact force eps = r_i + r_j - |l|
#: (on the 700-disc default RVE that is 6e-13 of kn * mean(eps), so 1e-12 is not
#: always reachable in double precision)
ROUNDOFF_FLOOR = 8.0


class _RoundOff(Exception):
    """The line search is below what E and the residual resolve."""


class _Onset(Exception):
    """Near convergence the Newton step of the current set raises E (a contact closes
    under it): the set is to be held (``_active_set``)."""


ARMIJO = 1e-4
#: a negative curvature v.K v above -FLAT_CURVATURE kn along which no step lowers E is
#: round-off of a singular K_ww, not a saddle (``_Minimiser._strict_minimum``)
FLAT_CURVATURE = 1e-11
#: Newton iterations without the residual halving, below the round-off floor, after which
#: the relaxation counts as converged at that floor (``_Minimiser._stalled``)
STALL_WINDOW = 5
#: ... in units of the round-off floor: a particle's force sums up to ~8 contact forces,
#: each with a round-off of a few ulps of kn (r_i + r_j)
STALL_FLOOR = 4.0
#: Newton iterations without the residual halving, below ``FIRE_HANDOVER`` and above the
#: round-off floor, after which FIRE takes it to that floor, once per relaxation (a packing
#: unjamming: contacts switching by the hundred at eps ~ 0, as the LAMMPS engine's rule)
STAGNATION_WINDOW = 10
#: a line search near convergence (residual below ``ONSET_RESIDUAL`` of the force scale)
#: that has to go below this step is at contact onset (``_line_search``)
ONSET_STEP = 1.0 / 64.0
ONSET_RESIDUAL = 1e-6
#: relative size of the smallest pivot of a factorisation taken as positive definite
PIVOT_FLOOR = 1e-12


@dataclass(frozen=True)
class Relaxation:
    """Result of one minimisation.

    Attributes
    ----------
    fluctuation : ndarray (N, d)
        The relaxed w [m], mean zero.
    contacts : rk.Contacts
        Contacts at the relaxed state.
    iterations : int
        Newton iterations.
    residual : float
        max_p |g_p| / force_scale at the end.
    force_scale : float
        kn * mean(eps) of the start [N per unit thickness].
    fire_steps : int
        FIRE steps taken (relaxed/fire.py), 0 where Newton converged alone.
    onset_iterations : int
        Of ``iterations``, those taken with the contact set held (contact onset).
    factor : relaxed_ldl.Factor or None
        The factorisation of K_ww of the non-rattlers (one pinned) at the relaxed
        state (from the check for a strict minimum), for the tangent.
    warm_iterations : int
        Of ``iterations``, those of the warm start (the committed contact set held).
    warm_start : bool
        Whether the warm start converged (else the usual path finished).
    """

    fluctuation: np.ndarray
    contacts: rk.Contacts
    iterations: int
    residual: float
    force_scale: float
    fire_steps: int = 0
    onset_iterations: int = 0
    factor: tuple | None = None
    warm_iterations: int = 0
    warm_start: bool = False


def system_dofs(c: rk.Contacts, n_particles: int, hold=None) -> tuple[np.ndarray, int, int]:
    """Block index per particle (-1: held out), the number of blocks, and the pinned particle.

    Particles with a contact to another particle are unknowns (minus ``hold``,
    a boolean mask of particles held out); the one with most such contacts
    (lowest index among ties) is pinned against the translations.
    """
    dof, n_dof, pinned = _system_dofs(
        np.ascontiguousarray(c.i, dtype=np.int64),
        np.ascontiguousarray(c.j, dtype=np.int64),
        int(n_particles),
        np.zeros(n_particles, dtype=np.bool_) if hold is None else np.asarray(hold, np.bool_),
    )
    return dof, int(n_dof), int(pinned)


@njit(cache=True, nogil=True)
def _system_dofs(i, j, n_particles, hold):
    count = np.zeros(n_particles, dtype=np.int64)
    for c in range(len(i)):
        if i[c] != j[c]:
            count[i[c]] += 1
            count[j[c]] += 1
    pinned, best = -1, -1
    for p in range(n_particles):
        if count[p] > 0 and not hold[p] and count[p] > best:
            pinned, best = p, count[p]
    dof = np.full(n_particles, -1, dtype=np.int64)
    if pinned < 0:
        return dof, 0, -1
    n = 0
    for p in range(n_particles):
        if count[p] > 0 and not hold[p] and p != pinned:
            dof[p] = n
            n += 1
    return dof, n, pinned


class _Model:
    """E, g, K of one iterate (F fixed)."""

    def __init__(self, kn, nb, F, w, n_particles, keep=None):
        self.c, self.E, self.g, self.res = rk.contact_model(kn, nb, F, w, n_particles, keep)
        self.kn = kn


def newton_direction(
    model: _Model, n_particles: int, d: int, mu0: float = 0.0, rattler=None, order=None
):
    """p with (K + mu I) p = -g on the unknowns, K + mu I positive definite.

    Contacts of rattlers (mask ``rattler``) enter K with their Gauss-Newton
    part ``kn n n`` only: a rattler's compressed contacts push it out of contact
    without the negative -eps/|l| curvature that would make K indefinite.

    Tries ``max(mu0, 1e-10 kn)`` first (Newton up to a shift that only lifts the
    null directions of floppy particles and rattlers, whose contacts enter
    with ``kn n n`` alone), then 1 %, 10 % and 100 % of
    ``mu_bound``, a Gershgorin bound of the negative part: ``K + mu I`` is
    positive definite for ``mu > max_p sum_{c at p} 2 kn eps_c / |l_c|``
    (K = Gauss-Newton part (positive semidefinite) + geometric part).
    ``order``: particle positions of the fill-reducing order (relaxed/ldl.py;
    from the contacts if None).  Returns (p, mu).
    """
    c = model.c
    if order is None:
        order = ldl.particle_order(n_particles, c.i, c.j)
    rattler = np.zeros(n_particles, dtype=np.bool_) if rattler is None else rattler
    if d == 2:  # all of it compiled (the same operations as below, so the same bits)
        p, mu, ok, mu_bound = _newton_direction2(
            float(model.kn),
            c.current_branch,
            c.distance,
            c.overlap,
            np.ascontiguousarray(c.i, dtype=np.int64),
            np.ascontiguousarray(c.j, dtype=np.int64),
            np.ascontiguousarray(rattler, dtype=np.bool_),
            np.ascontiguousarray(model.g, dtype=float),
            np.ascontiguousarray(order, dtype=np.int64),
            float(mu0),
            ldl.PIVOT_FLOOR,
        )
        if ok:
            return p, mu
        raise InadmissibleState(
            f"relaxation: K_ww + mu I is not positive definite even at the bound mu = "
            f"{mu_bound / model.kn:.3g} kn"
        )
    return _newton_direction(model, n_particles, d, mu0, rattler, order)


def _newton_direction(model, n_particles, d, mu0, rattler, order):
    """:func:`newton_direction` in numpy and the factorisation's wrappers (any d; the
    reference of the compiled d = 2 path, ``_newton_direction2``)."""
    c = model.c
    dof, n_dof, _ = system_dofs(c, n_particles)
    p = np.zeros((n_particles, d))
    if n_dof == 0:
        return p, 0.0
    k, row_max = _newton_stiffness(
        float(model.kn),
        c.current_branch,
        c.distance,
        c.overlap,
        c.i,
        c.j,
        rattler,
    )
    mu_bound = 2.0 * model.kn * row_max * (1.0 + 1e-6) + 1e-10 * model.kn
    held = dof < 0
    rhs = -model.g.ravel()
    first = max(mu0, 1e-10 * model.kn)
    tries = [first] + [x for x in (1e-2 * mu_bound, 1e-1 * mu_bound, mu_bound) if x > first]
    for mu in tries:
        f = ldl.factorise(k, c.i, c.j, held, order, model.kn, mu)
        if f.positive_definite:
            rhs.reshape(n_particles, d)[held] = 0.0
            return f.solve(rhs).reshape(n_particles, d), mu
    raise InadmissibleState(
        f"relaxation: K_ww + mu I is not positive definite even at the bound mu = "
        f"{mu_bound / model.kn:.3g} kn"
    )


@njit(cache=True, nogil=True)
def _newton_direction2(kn, l, dist, eps, i, j, rattler, g, pos, mu0, pivot_floor):
    """:func:`newton_direction` for d = 2 in one compiled call: (p, mu, ok, mu_bound); ok
    False where no shift up to the bound gives a positive definite K + mu I."""
    n_particles = len(rattler)
    dof, n_dof, _ = _system_dofs(i, j, n_particles, np.zeros(n_particles, dtype=np.bool_))
    p = np.zeros((n_particles, 2))
    if n_dof == 0:
        return p, 0.0, True, 0.0
    k, row_max = _newton_stiffness(kn, l, dist, eps, i, j, rattler)
    mu_bound = 2.0 * kn * row_max * (1.0 + 1e-6) + 1e-10 * kn
    held = dof < 0
    first = max(mu0, 1e-10 * kn)
    tries = [first]
    for x in (1e-2 * mu_bound, 1e-1 * mu_bound, mu_bound):
        if x > first:
            tries.append(x)
    for mu in tries:
        _, _, _, Lp, Li, Lx, Lk, D, pd = ldl._factorise(k, i, j, held, pos, kn, mu, pivot_floor)
        if pd:
            rhs = np.empty((2 * n_particles, 1))
            for q in range(n_particles):
                for a in range(2):
                    rhs[2 * q + a, 0] = 0.0 if held[q] else -g[q, a]
            x = ldl._solve2(Lp, Li, Lx, Lk, D, pos, held, rhs)
            for q in range(n_particles):
                for a in range(2):
                    p[q, a] = x[2 * q + a, 0]
            return p, mu, True, mu_bound
    return p, 0.0, False, mu_bound


@njit(cache=True, nogil=True)
def _newton_stiffness(kn, l, dist, eps, i, j, rattler):
    """k_c (rk.contact_stiffness), with the Gauss-Newton part ``kn n n`` alone on contacts of
    rattlers, and the largest sum over a particle's pair contacts of ``b = eps/|l|`` (the
    geometric stiffness per unit kn, non-rattler contacts): the Gershgorin bound of
    ``newton_direction``."""
    k = rk._contact_stiffness(kn, l, dist, eps)
    n_particles = len(rattler)
    row = np.zeros(n_particles)
    C, d = l.shape
    for c in range(C):
        if rattler[i[c]] or rattler[j[c]]:
            q = harmonic.gauss_newton(dist[c])
            for a in range(d):
                for b in range(d):
                    k[c, a, b] = kn * (l[c, a] * l[c, b] * q)
        elif i[c] != j[c]:
            geo = harmonic.geometric_bound(eps[c], dist[c])
            row[i[c]] += geo
            row[j[c]] += geo
    return k, max(0.0, row.max()) if n_particles > 0 else 0.0


def negative_curvature(kn, c, n_particles, d, hold, order=None):
    """Whether K_ww on the non-held particles is positive definite; if not, its most
    negative curvature direction, over the contacts between non-held particles (the
    factor records them: ``Factor.network``; the tangent reuses it where its network is
    the same).

    Returns ``(None, factor)`` at a strict local minimum, ``factor`` the
    :class:`~coupler.micro.relaxed.ldl.Factor` of that K_ww (one particle pinned,
    the held ones out; reused by the tangent (16)), or ``((v, lam), None)`` with
    ``v`` (N, d) unit-norm and ``lam = v.K v < 0``, or ``(None, None)`` where
    K_ww is singular but has no negative eigenvalue.
    """
    if hold is not None:  # contacts of held particles are left out
        c = rk.subset(c, ~(hold[c.i] | hold[c.j]))
    dof, n_dof, _ = system_dofs(c, n_particles, hold=hold)
    held = dof < 0
    if order is None:
        order = ldl.particle_order(n_particles, c.i, c.j)
    k = rk.contact_stiffness(kn, c)
    f = ldl.factorise(k, c.i, c.j, held, order, kn)
    f.network = c.index
    if n_dof == 0 or f.positive_definite:
        return None, f
    mu = 1e-10 * kn
    while True:
        fs = ldl.factorise(k, c.i, c.j, held, order, kn, mu)
        if fs.positive_definite:
            break
        mu *= 10.0
        if mu > 1e3 * kn:
            raise InadmissibleState("relaxation: K_ww + mu I is not positive definite")
    free = np.flatnonzero(~np.repeat(held, d))
    K = f.matrix()[free][:, free]  # K_ww on the unknowns (unshifted)

    def inverse(x):
        full = np.zeros(n_particles * d)
        full[free] = x
        return fs.solve(full)[free]

    op = spla.LinearOperator(K.shape, matvec=inverse, dtype=float)
    theta, vec = spla.eigsh(op, k=1, which="LA", tol=1e-10, v0=np.ones(K.shape[0]))
    lam = 1.0 / float(theta[0]) - mu
    if not lam < 0.0:
        return None, None
    v = np.zeros(n_particles * d)
    v[free] = vec[:, 0]
    vf = vec[:, 0]  # the unknowns only (held and pinned particles have none)
    return (v.reshape(n_particles, d), float(vf @ (K @ vf))), None


def relax(
    kn: float,
    nb_provider,
    F: np.ndarray,
    w0: np.ndarray,
    *,
    tol=RESIDUAL_TOLERANCE,
    max_iterations=MAX_ITERATIONS,
    rattlers=None,
    positions=None,
    order=None,
    held=None,
) -> Relaxation:
    """Minimise E(F, w) over w from ``w0`` (docs/theory.md (14)).

    Parameters
    ----------
    kn : float
        Contact stiffness.
    nb_provider : callable (F, w) -> NeighbourList
        A neighbour list complete at (F, w).
    F : ndarray (d, d)
    w0 : ndarray (N, d)
        Start [m] (the committed state).
    rattlers : callable (Contacts) -> bool (N,), optional
        Rattler detection; with it, a point where g = 0 but K_ww of the
        non-rattlers has a negative eigenvalue (a saddle) is left along that
        direction and the minimisation goes on.
    positions : ndarray (N, d), optional
        Reference centres X (with ``rattlers``): they fix the sign of an escape
        direction.
    order : ndarray (N,) int, optional
        Position of each particle in the fill-reducing order of K_ww
        (relaxed/ldl.py; a function of the RVE, e.g. ``NeighbourCache.order``);
        from the contacts of the start if None.
    held : ndarray (C, 2 + d) int, optional
        The committed contact set as rows (i, j, image) (``contact_keys``): the
        warm start holds it first (module docstring, "Warm start").

    Raises
    ------
    InadmissibleState
        No convergence; the message names why.
    """
    run = _Minimiser(kn, nb_provider, F, w0, tol, max_iterations, rattlers, positions, order)
    if held is not None and run.model.res > run.target:
        run.warm(held)
    return run.solve()


def bearing(c: rk.Contacts) -> np.ndarray:
    """Mask of the contacts whose overlap is above its round-off (``ROUNDOFF_FLOOR`` ulps of
    r_i + r_j): the others sit at eps = 0 within what double precision resolves, carry
    no force and open under a perturbation of either sign, so the strict-minimum check,
    the rattler flags and the tangent (16) leave them out (a dilated default RVE ended
    with E ~ 1e-27 J on such contacts and a K_ww singular to round-off)."""
    rs = c.overlap + c.distance
    return c.overlap > ROUNDOFF_FLOOR * np.finfo(float).eps * rs


def stall_floor(kn: float, nb, c: rk.Contacts, n_particles: int) -> float:
    """The residual below which a relaxation that no step improves counts as converged:
    ``ROUNDOFF_FLOOR`` ulps of ``kn (r_i + r_j)_max`` (one contact force's round-off)
    times ``max(STALL_FLOOR, z_max / 2)``, z_max the most contacts on one particle
    (its force is a sum of that many)."""
    m = c.pair
    z = np.bincount(c.i[m], minlength=n_particles) + np.bincount(c.j[m], minlength=n_particles)
    factor = max(STALL_FLOOR, 0.5 * float(z.max(initial=0)))
    return factor * ROUNDOFF_FLOOR * np.finfo(float).eps * kn * nb.rsum_max


def force_free(c: rk.Contacts, n_particles: int, floor: float | None = None) -> np.ndarray:
    """Mask of the particles without a contact to another particle above round-off
    (:func:`bearing`, or an overlap above ``floor`` [m] where the overlaps carry a larger
    round-off, as LAMMPS's from absolute coordinates): they carry no force."""
    m = c.pair & (bearing(c) if floor is None else c.overlap > floor)
    count = np.bincount(c.i[m], minlength=n_particles) + np.bincount(c.j[m], minlength=n_particles)
    return count == 0


def contact_keys(c: rk.Contacts) -> np.ndarray:
    """The contact set as rows (i, j, image...) (C, 2 + d) int64, in list (canonical) order."""
    return c.key()


def _rows_of(nb, key: np.ndarray) -> np.ndarray:
    """Rows of the list ``nb`` whose (i, j, image) is among ``key``'s (others skipped)."""
    return member(nb.i, nb.j, nb.image, key)


class _Minimiser(Minimiser):
    """The state of one relaxation (see :func:`relax` and the module docstring): the native
    backend of the shared skeleton (``relaxed/minimiser.py``)."""

    warm_failures = (InadmissibleState, _RoundOff)

    def __init__(self, kn, nb_provider, F, w0, tol, max_iterations, rattlers, positions, order):
        self.kn, self.provider, self.F = kn, nb_provider, F
        self.N, self.d = w0.shape
        self.tol, self.max_iterations = tol, max_iterations
        self.rattlers, self.positions = rattlers, positions
        self.w = np.array(w0, dtype=float)
        self.nb = nb_provider(F, self.w)
        self.model = _Model(kn, self.nb, F, self.w, self.N)
        c = self.model.c
        self.order = ldl.particle_order(self.N, c.i, c.j) if order is None else order
        self.scale = kn * float(np.mean(c.overlap)) if len(c) else 0.0
        self.target = tol * self.scale
        self.it = self.last_fire = self.fire_steps = self.onset = self.warm_its = 0
        self.warm_start = False
        self.warm_failure = ""
        self.onset_fire = False
        self.mu = 0.0
        self.factor = None
        self.centred = False
        self.history: list[float] = []

    def _result(self) -> Relaxation:
        res = self.model.res / self.scale if self.scale > 0 else 0.0
        return Relaxation(
            self.w,
            self.model.c,
            self.it,
            res,
            self.scale,
            self.fire_steps,
            self.onset,
            self.factor,
            self.warm_its,
            self.warm_start,
        )

    # -- the warm start's hooks (``Minimiser.warm``): from w_n, Newton on the smooth model
    # E_S of the held set S (``_Model`` with ``keep``, rows of the list); the true model
    # at its minimum; S becomes the true set; accepted at the tolerance, or where the true
    # set differs from S only by contacts at the round-off of eps (``_onset_roundoff``)
    def _warm_begin(self, held_keys):
        self._wkeys = np.asarray(held_keys, dtype=np.int64)
        self._wnb, self._ww = self.nb, self.w
        self._wkeep = _rows_of(self._wnb, self._wkeys)
        return _Model(self.kn, self._wnb, self.F, self._ww, self.N, self._wkeep)

    def _warm_tolerance(self, tight: bool, loose: float) -> float:
        return self.target if tight else max(self.target, loose)

    def _held_direction(self, held):
        hold = None if self.rattlers is None else self.rattlers(held.c)
        return newton_direction(held, self.N, self.d, 0.0, hold, self.order)

    def _held_step(self, held, p):
        w, held, nb_new = _line_search(
            self.kn, self.provider, self._wnb, self.F, self._ww, p, held, self.N, self.scale,
            keep=self._wkeep, keys=self._wkeys,
        )  # fmt: skip
        if nb_new is not self._wnb:
            self._wnb, self._wkeep = nb_new, _rows_of(nb_new, self._wkeys)
        self._ww = w
        return held

    def _true_of(self, held):
        true = _Model(self.kn, self._wnb, self.F, self._ww, self.N)
        self._wnew = true.c.index
        return true

    def _warm_converged(self, held, true) -> bool:
        return true.res <= self.target or self._onset_roundoff(held, true, self._wkeep, self._wnew)

    def _warm_accept(self, true) -> None:
        self._moved(self._ww, true, self._wnb)

    def _same_set(self, true) -> bool:
        return np.array_equal(self._wnew, self._wkeep)

    def _set_key(self, true) -> bytes:
        self._wkeys = contact_keys(true.c)
        return self._wkeys.tobytes()

    def _next_held(self, true):
        self._wkeep = self._wnew
        return true  # the held model of the new set at w is the true model

    def _warm_fail(self, exc) -> None:
        self.warm_failure = str(exc) or "round-off"

    def _stalled(self) -> None:
        """Where the residual is below ``STALL_FLOOR`` round-off floors and has not halved
        over ``STALL_WINDOW`` Newton iterations (contacts at eps = 0 switching within the
        round-off of eps, E not resolving the steps: seen on a dilated default RVE, about
        10 contacts switching per iteration at 3-4.5e-12 of the force scale for 150
        iterations), take it as converged there."""
        self.history.append(self.model.res)
        floor = stall_floor(self.kn, self.nb, self.model.c, self.N)
        h = self.history
        if (
            len(h) > STALL_WINDOW
            and h[-1] <= floor
            and min(h[-STALL_WINDOW:]) > 0.5 * h[-STALL_WINDOW - 1]
        ):
            self.target = max(self.target, floor)

    def _onset_roundoff(self, held, true, keep, new) -> bool:
        """Accept a held minimum whose true set differs only by contacts at the round-off of
        eps (a contact at eps = 0 within a few ulps of r_i + r_j: its sign is not resolved,
        and the true residual is below the round-off floor of the force sums)."""
        floor = ROUNDOFF_FLOOR * np.finfo(float).eps * self.kn * self.nb.rsum_max
        if not (true.res <= floor and held.res <= self.target):
            return False
        ulps = ROUNDOFF_FLOOR * np.finfo(float).eps * self.nb.rsum_max
        added = true.c.overlap[~np.isin(new, keep)]
        dropped = held.c.overlap[~np.isin(keep, new)]
        if np.abs(added).max(initial=0.0) > ulps or np.abs(dropped).max(initial=0.0) > ulps:
            return False
        self.target = max(self.target, floor)  # as far as double precision resolves
        return True

    def _moved(self, w, model=None, nb=None):
        self.w, self.centred = w, False
        if nb is not None:
            self.nb = nb
        elif not self.nb.covers(self.F, w):
            self.nb = self.provider(self.F, w)
        self.model = model if model is not None else _Model(self.kn, self.nb, self.F, w, self.N)

    def _centre(self) -> None:
        """mean(w) = 0 before the final checks, so they see the final w."""
        self._moved(self.w - self.w.mean(axis=0))

    def _strict_minimum(self) -> bool:
        """At a converged, centred iterate: a strict minimum (True), or a saddle left along
        its negative curvature (False: w moved and the residual must be checked again)."""
        if self.rattlers is None:
            return True
        # the stability check holds out only force-free particles (no contact above
        # round-off): a particle with one or two bearing contacts counts as a rattler for
        # the tangent, but where it carries force (a compressed chain link) it is a saddle
        # to leave, not a particle to hold (a touching lattice under shear 1.3 was taken
        # for a minimum at w = 0 with every disc such a "rattler")
        nc, self.factor = negative_curvature(
            self.kn, self.model.c, self.N, self.d, force_free(self.model.c, self.N), self.order
        )
        if nc is None:
            return True
        x = self.positions @ self.F.T + self.w
        try:
            w, model, nb = _escape(
                self.kn,
                self.provider,
                self.nb,
                self.F,
                self.w,
                self.model,
                self.N,
                nc,
                x - x.mean(0),
            )
        except InadmissibleState:
            # no step along v lowers E: where the curvature is within the pivot floor of
            # zero that is round-off of a singular K (a nearly unjammed packing: -1e-14 kn
            # on a dilated default RVE, E rising along v), not a saddle; a larger one is
            # reported.  (Genuine saddles of tiny curvature, as a touching lattice under
            # shear, are left along v: E falls there.)
            if nc[1] >= -FLAT_CURVATURE * self.kn:
                return True
            raise
        self._moved(w, model, nb)
        self.mu = 0.0
        return False

    def _fire(self, target=None):
        """FIRE to ``target`` (force, default ``FIRE_TARGET`` of the force scale)."""
        target = FIRE_TARGET * self.scale if target is None else target
        w, nb, steps = fire(self.provider, self.F, self.w, target / self.kn, MAX_FIRE_STEPS)
        self.fire_steps += steps
        self.last_fire, self.mu = self.it, 0.0
        self._moved(w, nb=nb)

    def _stagnant(self) -> bool:
        """Where the residual is below ``FIRE_HANDOVER`` of the force scale, above the
        round-off floor, and has not halved over ``STAGNATION_WINDOW`` Newton iterations,
        FIRE (no quadratic model of a switching set) takes it to that floor, once per
        relaxation (as after a failed contact-onset path).  Seen on the 700-disc n700_3
        RVE in simple shear at F12 = 0.03 and 0.06: the packing unjams, E falls from 1e-2
        to 1e-25 J over 170 Newton iterations with 5-180 contacts switching per
        iteration, steps cut to t = 1/16 and the residual creeping at 3e-11 to 5e-10 of the
        force scale, 10 round-off floors, until the 200-iteration limit.  Newton goes on
        from where FIRE stops (accepting FIRE's state at the floor ended the dilating
        1e-2 increment of the default RVE at E ~ 1e-23 J on a network whose K_ww is
        singular to round-off, so the tangent was refused; Newton unjams it fully)."""
        h, w = self.history, STAGNATION_WINDOW
        if self.onset_fire or self.it - self.last_fire <= w or len(h) <= w:
            return False
        if max(h[-w:]) > FIRE_HANDOVER * self.scale:
            return False
        floor = stall_floor(self.kn, self.nb, self.model.c, self.N)
        if h[-1] <= floor or min(h[-w:]) <= 0.5 * h[-w - 1]:
            return False
        self.onset_fire = True
        self._fire(max(self.target, floor))
        return True

    def _newton_step(self):
        self.it += 1
        self._stalled()
        if self._stagnant():
            return
        m = self.model
        hold = None if self.rattlers is None else self.rattlers(m.c)
        p, self.mu = newton_direction(m, self.N, self.d, 0.01 * self.mu, hold, self.order)
        search = (self.kn, self.provider, self.nb, self.F, self.w, p, m, self.N, self.scale)
        shifted = self.mu > 2e-10 * self.kn
        try:
            w, model, nb = _line_search(*search, shifted=shifted, onset=True)
        except _Onset:
            # a contact closes under the step near convergence: hold the set; where that
            # fails, take the short step the line search finds after all
            try:
                w, model, nb = self._onset(m)
            except InadmissibleState:
                w, model, nb = _line_search(*search, shifted=shifted)
        except _RoundOff:
            floor = ROUNDOFF_FLOOR * np.finfo(float).eps * self.kn * self.nb.rsum_max
            if m.res <= floor:
                self.target = max(self.target, floor)  # as far as double precision resolves
                return
            # contact onset: the set switches under the full step; hold it
            try:
                w, model, nb = self._onset(m)
            except InadmissibleState:
                if self.onset_fire:
                    raise
                # the held sets cycled or a held set stalled (seen on a 2800-disc RVE at
                # 1e-4 from a committed state): once per relaxation, FIRE on the true
                # forces (no quadratic model, so no kink to trip on) down to the round-off
                # floor, then Newton again (the LAMMPS engine does the same)
                self.onset_fire = True
                fl = stall_floor(self.kn, self.nb, m.c, self.N)
                self._fire(max(self.target, fl))
                if self.model.res <= fl:
                    self.target = max(self.target, self.model.res)
                return
        self._moved(w, model, nb)

    def _onset(self, m):
        """Active-set iterations from the iterate of ``m`` (``_active_set``)."""
        floor = ROUNDOFF_FLOOR * np.finfo(float).eps * self.kn * self.nb.rsum_max
        w, model, nb, used = _active_set(
            self.kn,
            self.provider,
            self.nb,
            self.F,
            self.w,
            m,
            self.N,
            self.d,
            max(self.target, floor),
            self.scale,
            self.rattlers,
            self.max_iterations - self.it,
            self.order,
        )
        self.it += used
        self.onset += used
        self.target = max(self.target, model.res)  # at most the round-off floor
        return w, model, nb


def _escape(kn, nb_provider, nb, F, w, model, N, nc, x):
    """A step along a negative-curvature direction (leaving a saddle), with backtracking on E.

    The sign makes ``v . x`` >= 0 summed over particles (x = current centres
    relative to their mean): a rule that rotates with F, so objectivity holds.
    """
    v, lam = nc
    if float(np.sum(v * x)) < 0.0:
        v = -v
    vmax = float(np.max(np.linalg.norm(v, axis=1)))
    t = 0.25 * nb.gap / vmax  # at most a quarter of the neighbour-list gap per particle
    for _ in range(60):
        w_new = w + t * v
        if not nb.covers(F, w_new):
            nb = nb_provider(F, w_new)
        new = _Model(kn, nb, F, w_new, N)
        if new.E < model.E + 0.25 * t * t * lam:
            return w_new, new, nb
        t *= 0.5
    raise InadmissibleState(
        "relaxation: at a saddle of E (K_ww has a negative eigenvalue) and no step along "
        "its direction lowers E"
    )


def _line_search(
    kn,
    nb_provider,
    nb,
    F,
    w,
    p,
    model,
    N,
    scale,
    shifted=False,
    keep=None,
    keys=None,
    onset=False,
):
    """Backtracking on E; where E cannot resolve the decrease, on the residual.

    ``shifted``: p came from a shifted (K + mu I, mu > 0) system, so it is
    shorter than the landscape allows; a full step that passes is then
    extended (t = 2, 4, ...) while E keeps falling (along negative curvature).
    ``keep``: rows of a held contact set (the smooth model E_S); the list is
    then never rebuilt (rows would move) and a step it does not cover fails,
    unless ``keys`` (the held set as ``contact_keys`` rows) is given: then the
    list is rebuilt and ``keep`` found again in it (the caller finds it from
    the returned list).  ``onset``: raise :class:`_Onset` where, near convergence,
    the step has to be cut below ``ONSET_STEP`` (true model only).
    """
    slope = float(np.sum(model.g * p))
    if not slope < 0.0:
        if slope == 0.0 and not np.any(p):
            raise InadmissibleState(
                f"relaxation stalled: zero Newton step at force residual "
                f"{model.res / scale:.2e} of kn*mean(overlap)"
            )
        raise InadmissibleState("relaxation: Newton direction is not a descent direction")
    resolvable = -slope > 1e-13 * max(model.E, np.finfo(float).tiny)
    # no particle moves more than a quarter of the list's gap in one step (a trust region
    # against long steps along nearly floppy directions)
    t_max = 0.25 * nb.gap / max_distance(p, np.zeros_like(p))
    t = min(1.0, t_max)
    for _ in range(50):
        w_new = w + t * p
        if not nb.covers(F, w_new):
            if keep is not None and keys is None:
                raise _RoundOff
            nb = nb_provider(F, w_new)
            if keep is not None:
                keep = _rows_of(nb, keys)
        new = _Model(kn, nb, F, w_new, N, keep)
        if resolvable:
            if onset and t < ONSET_STEP and model.res <= ONSET_RESIDUAL * scale:
                # near convergence only a contact closing under the step (E is C^1 there)
                # makes E rise along a Newton direction: hold the set (``_active_set``)
                # instead of creeping on with ever shorter steps
                raise _Onset
            if new.E <= model.E + ARMIJO * t * slope:
                if shifted and t == 1.0 and keep is None:
                    return _expand(kn, nb_provider, nb, F, w, p, new, N, t_max)
                return w_new, new, nb
        elif new.res < model.res and new.E <= model.E * (1.0 + 1e-12):
            return w_new, new, nb
        elif t < 0.1:
            raise _RoundOff
        t *= 0.5
    raise InadmissibleState(
        f"relaxation: line search failed at force residual {model.res / scale:.2e} of "
        f"kn*mean(overlap) (the energy does not decrease along the Newton direction)"
    )


def _expand(kn, nb_provider, nb, F, w, p, best, N, t_max):
    """From an accepted full step, double t while E falls (at most to ``t_max``)."""
    t, w_best = 1.0, w + p
    while 2.0 * t <= t_max:
        w_new = w + 2.0 * t * p
        if not nb.covers(F, w_new):
            nb = nb_provider(F, w_new)
        new = _Model(kn, nb, F, w_new, N)
        if not new.E < best.E:
            break
        t, w_best, best = 2.0 * t, w_new, new
    if not nb.covers(F, w_best):
        nb = nb_provider(F, w_best)
    return w_best, best, nb


def _active_set(
    kn, nb_provider, nb, F, w, model, N, d, target, scale, rattlers, budget, order=None
):
    """Active-set iterations at contact onset; returns (w, model, nb, iterations).

    Hold the contact set S of the iterate, minimise its smooth model E_S (every
    contact of S keeps ``kn eps^2 / 2`` on both sides of eps = 0) by Newton to
    the tolerance, then take the true contact set there.  Done when the true
    residual meets the tolerance; a set met before means cycling and raises.
    """
    seen = set()
    used = 0
    floor = stall_floor(kn, nb, model.c, N)
    while True:
        keys = contact_keys(model.c)
        key = keys.tobytes()
        if key in seen:
            raise InadmissibleState(
                f"relaxation: the contact set cycles at contact onset (force residual "
                f"{model.res / scale:.2e} of kn*mean(overlap))"
            )
        seen.add(key)
        keep = model.c.index
        held = _Model(kn, nb, F, w, N, keep)
        while held.res > target:
            if used >= budget:
                raise InadmissibleState(
                    f"relaxation did not converge at contact onset: force residual "
                    f"{held.res / scale:.2e} of kn*mean(overlap) with the contact set held"
                )
            used += 1
            hold = None if rattlers is None else rattlers(held.c)
            p, mu = newton_direction(held, N, d, 0.0, hold, order)
            try:
                w, held, nb_new = _line_search(
                    kn, nb_provider, nb, F, w, p, held, N, scale, mu > 0.0, keep, keys
                )
            except _RoundOff:
                if held.res <= floor:  # as far as double precision resolves
                    target = max(target, floor)
                    break
                raise InadmissibleState(
                    f"relaxation stalled at contact onset: force residual "
                    f"{held.res / scale:.2e} of kn*mean(overlap) with the contact set held "
                    f"(no step lowers E or the residual; round-off floor "
                    f"{floor / scale:.1e})"
                ) from None
            if nb_new is not nb:
                nb, keep = nb_new, _rows_of(nb_new, keys)
        if not nb.covers(F, w):
            nb = nb_provider(F, w)
        model = _Model(kn, nb, F, w, N)
        if model.res <= target:
            return w, model, nb, used
