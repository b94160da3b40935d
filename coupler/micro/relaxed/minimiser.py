"""The algorithm both relaxations share: one skeleton, two backends (docs/relaxed.md).

A relaxation (docs/theory.md (14)) drives a *model* of the RVE at the current iterate
(its contacts ``c``, residual ``res = max_p |g_p|``) to a strict local minimum of E:

* :meth:`Minimiser.solve` -- Newton steps (the backend's :meth:`~Minimiser._newton_step`)
  until the residual meets the target, with FIRE (:meth:`~Minimiser._fire`) after
  ``NEWTON_BEFORE_FIRE`` iterations without convergence while the residual is above
  ``FIRE_HANDOVER`` of the force scale; at a converged iterate w is centred (mean zero)
  and checked to be a strict minimum (:meth:`~Minimiser._strict_minimum`, which leaves a
  saddle and returns False);
* :meth:`Minimiser.warm` -- the warm start from the committed state: Newton on the smooth
  model E_S of a held contact set S (each held set solved to ``WARM_LOOSE`` of the force
  scale and ``WARM_REDUCTION`` of the residual it starts from), then S becomes the true
  contact set at the held minimum; when they agree the held solve is tightened.  A set met
  before (cycling), a held model that is indefinite more than ``WARM_INDEFINITE`` times or
  ``WARM_ITERATIONS`` iterations end it, and the usual path starts from the committed
  state (the iterations spent count).

The native backend (``relaxed/newton.py``) evaluates the model from its own neighbour
lists; the LAMMPS backend (``relaxed/lammps_minimiser.py``) from LAMMPS's forces and
neighbour list, with its round-off floor.  What differs between them is the backends'
hooks; the order of the steps is this module's.
"""

from __future__ import annotations

from coupler.errors import InadmissibleState

#: Newton iterations without convergence after which FIRE takes over (rearranging increments)
NEWTON_BEFORE_FIRE = 10
#: FIRE runs only while the residual is above this fraction of the force scale ...
FIRE_HANDOVER = 1e-6
#: ... and hands back to Newton at this fraction
FIRE_TARGET = 1e-7
MAX_FIRE_STEPS = 100_000
#: warm start: Newton iterations at most, and the residual (of the force scale) to which a
#: held set is solved before the set is updated
WARM_ITERATIONS = 20
WARM_LOOSE = 0.1
#: ... and at most this fraction of the held set's residual where it starts (so every held
#: set gets at least one Newton step)
WARM_REDUCTION = 0.3
#: ... and the held models that may be indefinite (a shifted step, as on the usual path)
#: before the warm start gives up: one lets a 1e-4 increment of the 700-disc default RVE
#: whose second held set is indefinite converge in 9 iterations instead of 15 and 1954
#: FIRE steps; the 1e-3 increments stay indefinite and leave at once
WARM_INDEFINITE = 1


class Minimiser:
    """The shared skeleton (module docstring).  A backend sets ``model``, ``scale``,
    ``target``, ``it``, ``last_fire``, ``max_iterations``, ``kn``, ``N``, ``d``, ``order``
    and ``name``, and defines the hooks below.  ``centred`` is True from centring w until
    the iterate moves (the backend clears it on every move)."""

    name = "relaxation"
    centred = False

    # -- the usual path --------------------------------------------------------
    def solve(self):
        """Relax from the current iterate; returns the backend's result (``_result``)."""
        while True:
            if self.model.res <= self.target:
                if not self.centred:  # mean(w) = 0 before the final checks
                    self._centre()
                    self.centred = True
                    continue
                if self._strict_minimum():
                    break
                continue  # left a saddle: the iterate moved
            if self.it >= self.max_iterations:
                raise InadmissibleState(
                    f"{self.name} did not converge in {self.max_iterations} Newton "
                    f"iterations: force residual {self.model.res / self.scale:.2e} of "
                    f"kn*mean(overlap) (tolerance {self.tol:.0e})"
                )
            if self._fire_due():
                self._fire()
                continue
            self._newton_step()
        return self._result()

    def _fire_due(self) -> bool:
        return (
            self.it - self.last_fire >= NEWTON_BEFORE_FIRE
            and self.model.res > FIRE_HANDOVER * self.scale
        )

    # -- the warm start --------------------------------------------------------
    def warm(self, key) -> None:
        """The warm start from the committed contact set ``key`` (rows (i, j, n)); on
        success the converged iterate is the backend's and ``warm_start`` is True, else the
        iterate is where it started and ``warm_failure`` says why."""
        its, tight, seen, indefinite = 0, False, set(), 0
        try:
            held = self._warm_begin(key)
            while its < self.warm_iterations:
                loose = min(WARM_LOOSE * self.scale, WARM_REDUCTION * held.res)
                tol = self._warm_tolerance(tight, loose)
                while held.res > tol:
                    if its >= self.warm_iterations:
                        raise InadmissibleState("warm start: iteration budget")
                    its += 1
                    p, mu = self._held_direction(held)
                    indefinite += mu > 2e-10 * self.kn
                    if indefinite > WARM_INDEFINITE:  # not an elastic increment: the usual path
                        raise InadmissibleState("warm start: held model not positive definite")
                    held = self._held_step(held, p)
                true = self._true_of(held)
                if self._warm_converged(held, true):
                    self._warm_accept(true)
                    self.warm_start = True
                    break
                if self._same_set(true):
                    tight = True
                    continue
                new = self._set_key(true)
                if new in seen:
                    raise InadmissibleState("warm start: the contact set cycles")
                seen.add(new)
                held, tight = self._next_held(true), False
            else:
                self._warm_budget()
        except self.warm_failures as exc:
            self._warm_fail(exc)
        self.it += its
        self.warm_its = its
        self.last_fire = self.it

    #: the exceptions that end a warm start and start the usual path
    warm_failures: tuple = (InadmissibleState,)
    warm_iterations = WARM_ITERATIONS

    def _warm_budget(self) -> None:
        """``WARM_ITERATIONS`` spent without a converged held minimum (the usual path
        follows; a backend may raise to record it as a failure)."""
