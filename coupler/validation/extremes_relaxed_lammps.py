"""The LAMMPS relaxed engine in the relaxed extremes battery (issue 12, docs/extremes.md).

Each row of :mod:`coupler.validation.extremes_relaxed` is also relaxed by the LAMMPS relaxed
engine (:mod:`coupler.micro.relaxed.lammps_minimiser`), from the native row's start: the state
``w_s`` from which the native relaxation at F started (the RVE relaxed natively at
F = I, or the state before the last increment of the path that reached F); where the
native relaxation at F failed or was refused, from the F = I state (the direct jump).
Per row:

* the LAMMPS relaxation at F: converged, with its Newton iterations, FIRE steps and
  residual ``max|g| / (kn mean eps)``, or its one-line reason: "refused: ..." where the
  engine's limits of F alone refuse it (the box, neighbour pairs and ghost atoms,
  ``LammpsRelaxer.frame``), else the minimiser's :class:`~coupler.errors.InadmissibleState`;
* its agreement with the native relaxation at F from the same start
  (:func:`coupler.validation.crosscheck_relaxed.compare`): the relative deviations of P and
  A_rel, with the same load-bearing network and rattlers, against ``TOLERANCE_P`` = 1e-8
  and ``TOLERANCE_A`` = 1e-6.  Where both converged to minima with different networks
  after a rearrangement (FIRE in either engine) the row says "another minimum" with the
  energies and the network sizes: from one start, two minimisers through a
  rearrangement need not end in the same minimum.  There the native engine is then
  relaxed from LAMMPS's minimum (its w and contact set): where it stays in it (the same
  network and rattlers), the deviations of P and A of that pair say whether both engines
  agree on LAMMPS's minimum.  A different network without FIRE is a disagreement;
  Where the native relaxation at F has no answer, the native engine is relaxed (without
  the tangent) from LAMMPS's final state: where it leaves it (another network or rattlers,
  or W lower by more than 1e-8), the row says so;
* LAMMPS objectivity: relaxed in LAMMPS at ``QF`` from ``w_s Q^T`` against ``Q P(F)``
  and the rotated A (Q by 0.7 rad), while the row has run less than ``ROW_BUDGET_S``.

Bounded time (with a :class:`BudgetedRelaxer`, as ``validation.extremes_relaxed.RelaxedBattery``
uses): the LAMMPS relaxation at F stops, with that reason, at its first evaluation after
``ROW_BUDGET_S``; the objectivity check gets what is left of it.  A row whose native
relaxation at F has more than ``MAX_CONTACTS`` contacts is skipped with that reason
(J = 1e-3: 121 215 contacts, 2-5 minutes natively under load; LAMMPS reads and orders
its whole neighbour list at every evaluation).
"""

from __future__ import annotations

import multiprocessing
import time
from dataclasses import dataclass, replace
from multiprocessing import TimeoutError

import numpy as np

from coupler.errors import InadmissibleState, InputError
from coupler.micro.relaxed import lammps_minimiser as LR
from coupler.micro.relaxed.lammps_instance import LammpsRelaxer
from coupler.micro.state.store import MicroState
from coupler.tensors import rotate_first_piola, rotate_tangent
from coupler.validation.crosscheck import relative_deviation
from coupler.validation.crosscheck_relaxed import TOLERANCE_A, TOLERANCE_P, compare

#: the LAMMPS relaxation of a row stops at its first evaluation after this many seconds, and
#: the objectivity check is not run once the LAMMPS part of the row has run this long [s]
ROW_BUDGET_S = 60.0
#: rows whose native relaxation at F has more contacts than this are not relaxed in LAMMPS
MAX_CONTACTS = 20_000


class BudgetedRelaxer(LammpsRelaxer):
    """A :class:`~coupler.micro.relaxed.lammps_instance.LammpsRelaxer` whose evaluations (``at``)
    and
    FIRE runs (``fire``) raise :class:`~coupler.errors.InadmissibleState` once
    ``time.perf_counter()`` is past :attr:`deadline`: the battery's bound on one row (the
    minimiser's own bounds are its iteration and FIRE-step limits).  One FIRE run, once
    started, runs to its end."""

    deadline = float("inf")
    budget = ROW_BUDGET_S
    evaluations = fire_runs = 0

    def start_row(self, budget: float) -> None:
        self.budget, self.evaluations, self.fire_runs = budget, 0, 0
        self.deadline = time.perf_counter() + budget

    def _check(self) -> None:
        if time.perf_counter() > self.deadline:
            raise InadmissibleState(
                f"LAMMPS relaxation stopped at the row budget of {self.budget:g} s "
                f"({self.evaluations} evaluations and {self.fire_runs} FIRE runs by then)"
            )

    def at(self, fr, wp, held=None):
        self._check()
        self.evaluations += 1
        return super().at(fr, wp, held)

    def fire(self, *args, **kwargs):
        self._check()
        self.fire_runs += 1
        return super().fire(*args, **kwargs)


@dataclass(frozen=True)
class LammpsRow:
    """The LAMMPS relaxed engine's answer to one row (module docstring).

    ``failure``: the one-line reason where LAMMPS did not relax at F (None: converged);
    ``skipped``: why LAMMPS was not run.  ``dev_P``, ``dev_A``: relative deviations from
    the native relaxation at F (NaN without one); ``same_network``: the same load-bearing
    network and rattlers; ``fire``: FIRE steps in either engine; ``energies``: W of
    (native, LAMMPS) [Pa]; ``network``: load-bearing contacts of (native, LAMMPS);
    ``objectivity``: NaN where not run (``objectivity_note`` says why).  ``confirmed``: in
    another minimum, the native relaxation from LAMMPS's minimum stayed in it (same network
    and rattlers): its deviations (P, A) from LAMMPS; else None and ``confirm_note`` says
    what it did.
    """

    failure: str | None = None
    skipped: str | None = None
    iterations: int = 0
    fire_steps: int = 0
    residual: float = float("nan")
    contacts: int = 0
    rattlers: int = 0
    native: bool = False
    dev_P: float = float("nan")
    dev_A: float = float("nan")
    same_network: bool = False
    fire: bool = False
    energies: tuple[float, float] = (float("nan"), float("nan"))
    network: tuple[int, int] = (0, 0)
    objectivity: float = float("nan")
    objectivity_note: str = ""
    seconds: float = 0.0
    confirmed: tuple[float, float] | None = None
    confirm_note: str = ""

    @property
    def other_minimum(self) -> bool:
        """Both converged to minima with different networks after a rearrangement."""
        return self.failure is None and self.native and not self.same_network and self.fire

    @property
    def agrees(self) -> bool:
        """The same minimum as natively, within ``TOLERANCE_P`` in P and ``TOLERANCE_A`` in A."""
        return (
            self.failure is None
            and self.native
            and self.same_network
            and self.dev_P <= TOLERANCE_P
            and self.dev_A <= TOLERANCE_A
        )


def check_lammps(lmp, F: np.ndarray, start, native=None) -> LammpsRow:
    """Relax in LAMMPS at F from the state ``start``; compare with ``native`` (the native
    result at F from the same start, None where it failed).  Never raises for a failure of
    the relaxation: the row holds its one-line reason.

    ``lmp``: a :class:`~coupler.micro.relaxed.lammps_instance.LammpsRelaxer` of the RVE (in this
    process), or a :class:`Worker` handle of it (:meth:`LammpsWorker.bound`).
    """
    t0 = time.perf_counter()
    if native is not None and native.contacts > MAX_CONTACTS:
        return LammpsRow(
            skipped=f"not run: {native.contacts} contacts natively, over {MAX_CONTACTS} "
            "(a LAMMPS relaxation of that many would be far over the row budget)"
        )
    if isinstance(lmp, Worker):
        failure, b, fields = lmp(F, start)
    else:
        failure, b, fields = lammps_side(lmp, F, start)
    seconds = fields.pop("seconds", time.perf_counter() - t0)
    if failure is not None:
        return LammpsRow(failure=failure, seconds=seconds)
    fields.update(
        iterations=b.iterations,
        fire_steps=b.relaxation.fire_steps,
        residual=b.relaxation.residual,
        contacts=b.contacts,
        rattlers=b.rattlers,
    )
    if native is not None:
        c = compare("", F, native, b)
        fields.update(
            native=True,
            dev_P=c.first_piola,
            dev_A=c.tangent,
            same_network=c.same_network,
            fire=max(c.fire_steps) > 0,
            energies=(native.energy, b.energy),
            network=c.network,
        )
        if not c.same_network and max(c.fire_steps) > 0:
            fields.update(_confirm(lmp.rve, F, b))
    else:
        fields.update(_native_from(lmp.rve, F, b))
    return LammpsRow(seconds=seconds, **fields)


def lammps_side(lmp: LammpsRelaxer, F: np.ndarray, start):
    """The LAMMPS part of a row: ``(failure, result, fields)`` -- the one-line reason (None
    where the relaxation at F converged), the LAMMPS result at F, and the objectivity
    fields of :class:`LammpsRow` with ``"seconds"``, the time of this part [s]."""
    t0 = time.perf_counter()
    try:
        lmp.frame(F)  # the engine's limits of F alone (box, neighbour pairs, ghosts)
    except (InadmissibleState, InputError) as exc:
        return f"refused: {exc}", None, {"seconds": time.perf_counter() - t0}
    if isinstance(lmp, BudgetedRelaxer):
        lmp.start_row(ROW_BUDGET_S)
    try:
        b = LR.evaluate(lmp, F, start, tangent=True)
    except (InadmissibleState, InputError) as exc:
        return str(exc), None, {"seconds": time.perf_counter() - t0}
    fields = _objectivity(lmp, F, start, b, t0)
    return None, b, {**fields, "seconds": time.perf_counter() - t0}


#: a worker still in one LAMMPS call this long after ROW_BUDGET_S is ended [s]
KILL_MARGIN_S = 30.0


class Worker:
    """``(failure, result, fields)`` of :func:`lammps_side` for one RVE, in the process of a
    :class:`LammpsWorker`, ended where it has not answered ``ROW_BUDGET_S`` +
    ``KILL_MARGIN_S`` after the call (one LAMMPS call, a FIRE run of up to
    ``relaxed.lammps_minimiser.MAX_FIRE_STEPS`` steps, cannot be stopped from Python)."""

    def __init__(self, owner: LammpsWorker, rve):
        self.owner, self.rve = owner, rve

    def __call__(self, F, start):
        pool = self.owner.pool()
        job = pool.apply_async(_in_worker, (self.rve, F, dict(start.arrays)))
        limit = ROW_BUDGET_S + KILL_MARGIN_S
        try:
            failure, b, state, fields = job.get(timeout=limit)
        except TimeoutError:
            self.owner.end()
            return (
                f"LAMMPS relaxation stopped at the row budget: one LAMMPS call (a run or a "
                f"FIRE run of up to {LR.MAX_FIRE_STEPS} steps) still running after "
                f"{limit:g} s; its process was ended",
                None,
                {},
            )
        if b is not None:
            b = replace(b, state=MicroState(**state))
        return failure, b, fields


class LammpsWorker:
    """One spawned process that runs the LAMMPS side of the battery's rows (:class:`Worker`),
    started again after it was ended."""

    def __init__(self):
        self._pool = None

    def pool(self):
        if self._pool is None:
            self._pool = multiprocessing.get_context("spawn").Pool(1)
        return self._pool

    def bound(self, rve) -> Worker:
        return Worker(self, rve)

    def end(self) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None


def _in_worker(rve, F, arrays):
    lmp = BudgetedRelaxer(rve)
    try:
        failure, b, fields = lammps_side(lmp, F, MicroState(**arrays))
    finally:
        lmp.close()
    if b is None:
        return failure, None, None, fields
    return failure, replace(b, state=None), dict(b.state.arrays), fields


def _confirm(rve, F, b) -> dict:
    """Another minimum: relax natively at F from LAMMPS's minimum (its w and contact set);
    where the native engine stays in it, both engines agree on that minimum."""
    from coupler.micro.relaxed import native as relaxed

    try:
        a = relaxed.evaluate(rve, F, b.state, tangent=True)
    except (InadmissibleState, InputError) as exc:
        return {"confirm_note": f"native from LAMMPS's minimum: {exc}"}
    c = compare("", F, a, b)
    if not c.same_network:
        return {
            "confirm_note": f"native from LAMMPS's minimum left it (network {c.network[0]} "
            f"/ {c.network[1]} of LAMMPS's)"
        }
    return {"confirmed": (c.first_piola, c.tangent)}


def _native_from(rve, F, b) -> dict:
    """No native answer: relax natively at F from LAMMPS's final state (no tangent); where
    the native engine leaves it (another network, or E lower by more than 1e-8), LAMMPS's
    state is not a minimum the native engine accepts."""
    from coupler.micro.relaxed import native as relaxed
    from coupler.validation.crosscheck_relaxed import _network

    try:
        a = relaxed.evaluate(rve, F, b.state, tangent=False)
    except (InadmissibleState, InputError) as exc:
        return {"confirm_note": f"native from LAMMPS's state: {exc}"}
    na, nb = _network(a), _network(b)
    same = na == nb and np.array_equal(a.state["rattler"], b.state["rattler"])
    if same and abs(a.energy - b.energy) <= 1e-8 * abs(b.energy):
        return {"confirmed": (float("nan"), float("nan"))}
    ratio = f"{a.energy / b.energy:.3g}" if b.energy > 0 else f"{a.energy:.3g} Pa"
    return {
        "confirm_note": f"native from LAMMPS's state leaves it: W_native / W_LAMMPS = {ratio}, "
        f"network {len(na)} / {len(nb)}, rattlers {a.rattlers} / {b.rattlers}"
    }


def _objectivity(lmp, F, start, b, t0) -> dict:
    from coupler.validation.extremes import OBJECTIVITY_ANGLE, rotation

    elapsed = time.perf_counter() - t0
    if elapsed > ROW_BUDGET_S:
        return {"objectivity_note": f"not run (row over {ROW_BUDGET_S:g} s)"}
    Q = rotation(np.degrees(OBJECTIVITY_ANGLE))
    s = start.replace(fluctuation=np.asarray(start["fluctuation"]) @ Q.T)
    if isinstance(lmp, BudgetedRelaxer):
        lmp.start_row(ROW_BUDGET_S - elapsed)
    try:
        q = LR.evaluate(lmp, Q @ F, s, tangent=True)
    except (InadmissibleState, InputError) as exc:
        return {"objectivity_note": f"at QF: {exc}"}
    dev = max(
        relative_deviation(q.first_piola, rotate_first_piola(Q[None], b.first_piola[None])[0]),
        relative_deviation(q.tangent, rotate_tangent(Q[None], b.tangent[None])[0]),
    )
    return {"objectivity": dev}


def lammps_cells(row: LammpsRow | None) -> list[str]:
    """The table's LAMMPS cells: at F; vs native; objectivity; seconds."""
    if row is None:
        return ["not run", "", "", ""]
    if row.skipped:
        return [row.skipped, "", "", "0.0"]
    t = f"{row.seconds:.1f}"
    if row.failure:
        what = "" if row.failure.startswith("refused: ") else "failed: "
        return [what + row.failure, "", "", t]
    at_F = f"converged: {row.iterations} + {row.fire_steps}, {row.residual:.0e}"
    if not row.native:
        if row.confirmed is not None:
            versus = "no native answer; native from LAMMPS's state stays in it"
        else:
            versus = f"no native answer; **{row.confirm_note}**"
    elif row.other_minimum:
        Wn, Wl = row.energies
        ratio = f"{Wl / Wn:.6g}" if Wn > 0 else f"{Wl:.3g} Pa vs 0"
        if row.confirmed is not None:
            same = (
                f"native from LAMMPS's minimum stays in it: P {row.confirmed[0]:.1e}, "
                f"A {row.confirmed[1]:.1e}"
            )
            if max(row.confirmed[0] / TOLERANCE_P, row.confirmed[1] / TOLERANCE_A) > 1.0:
                same = f"**{same}**"
        else:
            same = f"**{row.confirm_note}**"
        versus = (
            f"another minimum (rearranged): W_LAMMPS / W_native = {ratio}, network "
            f"{row.network[1]} / {row.network[0]} (P {row.dev_P:.1e}, A {row.dev_A:.1e}); " + same
        )
    elif not row.same_network:
        versus = (
            f"**disagrees**: another network without FIRE ({row.network[1]} / "
            f"{row.network[0]}; P {row.dev_P:.1e}, A {row.dev_A:.1e})"
        )
    else:
        mark = "" if row.agrees else "**"
        versus = f"{mark}P {row.dev_P:.1e}, A {row.dev_A:.1e}{mark}"
    obj = row.objectivity_note or f"{row.objectivity:.1e}"
    return [at_F, versus, obj, t]


__all__ = [
    "BudgetedRelaxer",
    "KILL_MARGIN_S",
    "LammpsWorker",
    "MAX_CONTACTS",
    "ROW_BUDGET_S",
    "LammpsRow",
    "Worker",
    "check_lammps",
    "lammps_cells",
    "lammps_side",
]
