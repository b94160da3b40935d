"""Limit-load search by bisection of the load factor (issue 12 item 6).

A load step that fails after its cuts (:class:`~coupler.macro.newton.LoadNotReached`)
leaves a bracket of the limit load of the run's path: the last converged load ``a``
(``reached``, its micro states committed) and the load ``b`` of the last failed attempt
(``failed``), which was tried from the state at ``a``.  :func:`bisect_limit` narrows
it: the midpoint ``m`` of [a, b] (every moving factor halfway,
:meth:`~coupler.macro.schedule.LoadState.towards`) is tried from the converged state at
``a`` in one Newton attempt (the run's Newton settings, no cuts);

- converged: the trial is committed (``solve_increment`` calls ``commit()``) and
  ``m`` becomes ``a``: the path goes on through it (a relaxed RVE's state depends on
  the path, so the next trial starts from this committed state);
- failed: the trial is discarded (``discard()``: the engine's trial states are
  dropped, the next trial starts from the state at ``a`` again) and ``m`` becomes ``b``;

until ``b - a`` is at most ``tolerance`` in every moving factor [-].  The limit of the
path then lies in [a, b]: equilibrium was found at ``a``, none was found from ``a`` at
``b``.  Each trial costs one Newton solve; from a bracket of width w the search makes
``ceil(log2(w / tolerance))`` trials.
"""

from __future__ import annotations

import dataclasses
import math

from coupler.errors import ConvergenceError, InadmissibleState
from coupler.macro.newton import (
    IncrementResult,
    LoadNotReached,
    NewtonSettings,
    describe_load,
    solve_increment,
)
from coupler.macro.schedule import LoadState
from coupler.macro.system import MacroSystem, State

MIN_TOLERANCE = 1e-12
"""Smallest bracket width accepted [-]: load factors are O(1), and below this the
midpoints of a bracket near 1 lose their last digits (a width of 2e-16 has no midpoint)."""


class LimitLoadBracketed(LoadNotReached):
    """A failed load step whose limit load was bracketed by bisection.

    The attributes of :class:`LoadNotReached`, with ``reached`` the largest converged
    load of the search (``a``), ``failed`` the smallest failed one (``b``) and ``limit``
    the converged state at ``a`` (None when no load beyond the step's start converged);
    ``search`` the record of :func:`search_record`.
    """

    def __init__(self, base: LoadNotReached, reached, failed, limit, reason, search):
        super().__init__(base.target, reached, base.cuts, reason, limit, base.moving, failed=failed)
        self.search = search
        width, names = search["width"], self.moving
        self.args = (
            f"{describe_load(base.target, names)} not reached after {base.cuts} cuts; "
            f"limit-load search by bisection ({len(search['trials'])} trials): the limit lies "
            f"between {_factors(reached, names)} (converged) and {_factors(failed, names)} "
            f"(failed), width {width:.3g} <= {search['tolerance']:.3g}; last failure: {reason}",
        )


def _factors(load: LoadState, names) -> str:
    return ", ".join(f"{n} {load[n]:.8g}" for n in names)


def bracket_width(a: LoadState, b: LoadState, names) -> float:
    """The largest ``|b[n] - a[n]|`` over the factors ``names`` [-]."""
    return max((abs(b[n] - a[n]) for n in names), default=0.0)


def search_record(a: LoadState, b: LoadState, names, tolerance: float, trials: list) -> dict:
    """The search as JSON-able data (``run.json``'s ``failure.limit_search``): ``converged``
    and ``failed`` (every factor of a and b), ``moving``, ``width``, ``tolerance`` and
    ``trials`` (each: ``load``, ``converged``, ``iterations`` or ``reason``)."""
    return {
        "converged": a.as_dict(),
        "failed": b.as_dict(),
        "moving": list(names),
        "width": bracket_width(a, b, names),
        "tolerance": float(tolerance),
        "trials": trials,
    }


def bisect_limit(
    system: MacroSystem,
    start: State,
    exc: LoadNotReached,
    settings: NewtonSettings,
    tolerance: float,
    progress=None,
) -> LimitLoadBracketed:
    """Narrow the bracket [``exc.reached``, ``exc.failed``] of a failed step by bisection.

    Parameters
    ----------
    system : MacroSystem
        The run's system; its engine's committed states are those at ``exc.reached``.
    start : State
        The converged state the failed step started from (used when no
        sub-increment of the step converged, ``exc.limit`` None).
    exc : LoadNotReached
        The failure of :func:`~coupler.macro.newton.solve_increment`.
    settings : NewtonSettings
        The run's Newton settings (each trial is one attempt: ``max_cuts`` is 0).
    tolerance : float
        Largest bracket width in every moving load factor [-].
    progress : callable(str) or None
        Receives one line per trial.

    Returns
    -------
    LimitLoadBracketed
        To be raised by the caller; the engine's committed states are those at its
        ``reached``.
    """
    names = exc.moving
    a, b = exc.reached, exc.failed if exc.failed is not None else exc.target
    limit, reason = exc.limit, exc.reason
    state = limit.state if limit is not None else start
    one_try = dataclasses.replace(settings, max_cuts=0)
    trials: list = []
    while bracket_width(a, b, names) > tolerance:
        m = a.towards(b, 0.5)
        if m == a or m == b:  # round-off: no load between a and b
            break
        try:
            res = solve_increment(system, state, m, one_try)
        except (LoadNotReached, ConvergenceError, InadmissibleState) as fail:
            reason = getattr(fail, "reason", str(fail))
            trials.append({"load": m.as_dict(), "converged": False, "reason": reason})
            b = m
        else:
            trials.append(
                {"load": m.as_dict(), "converged": True, "iterations": len(res.energy_norm)}
            )
            state, a = res.state, m
            limit = IncrementResult(
                res.state, res.energy_norm, exc.cuts, res.attempts, res.alphas, res.branch_changes
            )
        if progress is not None:
            verdict = "converged" if trials[-1]["converged"] else "failed"
            progress(
                f"limit search: {_factors(m, names)} {verdict}; bracket "
                f"[{_factors(a, names)}, {_factors(b, names)}]"
            )
    record = search_record(a, b, names, tolerance, trials)
    return LimitLoadBracketed(exc, a, b, limit, reason, record)


def trials_needed(width: float, tolerance: float) -> int:
    """Bisection trials that take a bracket of ``width`` to ``tolerance`` [-]."""
    return 0 if width <= tolerance else math.ceil(math.log2(width / tolerance))
