"""The micro stability battery (issue 9) for the relaxed RVE (docs/theory.md §7).

Each case of :func:`coupler.validation.extremes.micro_cases` is relaxed as the
relaxed engine does it: first at F = I from the file positions (the start
state, once per RVE), then at the case's F from that state.  Where that direct
jump does not converge, F is reached along a path of ``n`` increments
(``PATHS``): ``F_t = R(t theta) (I + t (U - I))`` from the polar decomposition
``F = R U``, each increment relaxed from the previous state with its
fluctuations rotated by the rotation increment.  The last increment's start
``w_s`` is the start of every check:

* finite: W, P, A contain no NaN or inf;
* objectivity (docs/theory.md §7): relaxed at ``QF`` from ``w_s Q^T`` against
  ``Q P(F)`` and the rotated A, for Q by 0.7 rad;
* tangent: ``dev(A_rel, central differences of relaxed P)``, each perturbed F
  relaxed from ``w_s``, step ``FD_STEP |F|`` (docs/theory.md §7); and, as a
  diagnostic, the same with each perturbed F relaxed from the relaxed state at
  F (the tangent of the branch of minima reached: where the jump from ``w_s``
  rearranges, perturbed F can land in other minima and only this one is a
  derivative);
* energy: ``W_rel <= E(F, w_s)/V`` (relaxation only lowers E), as the ratio.

A tangent check across a kink: E is only C^1 (its Hessian jumps where a contact
opens or closes), so relaxed P is not differentiable where a contact of the
relaxed state at F sits within the difference step of eps = 0.  The battery
counts the pairs of the relaxed state with ``|eps| <= KINK_REACH h |L|`` (h the
step, L the reference branch: the affine change of eps under F +- h is at most
``h |L|``; the factor covers the relaxation's own change of w).  Where there are
such pairs the central differences are not a derivative and cannot match A: a
relaxation at F +- h that fails there does not fail the row; the tangent cells
say "not differentiable" with the count and what the perturbed relaxations
gave (docs/extremes.md, "Relaxed RVE").  Elsewhere such a failure fails the row.

A relaxation that cannot converge raises
:class:`~coupler.errors.InadmissibleState` (relaxed/newton.py: at most
``MAX_ITERATIONS`` Newton iterations, ``MAX_FIRE_STEPS`` FIRE steps per
FIRE phase); the row records its one-line reason and where it happened.
Paths are not tried once a row has run ``ROW_BUDGET_S`` seconds (the time of
one relaxation is bounded only by those limits), nor where the relaxed
neighbour list refuses F itself (a limit of F alone: every path ends there).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from coupler.errors import InadmissibleState, InputError
from coupler.micro.engine import deformation_batch
from coupler.micro.geometry.neighbours import build_neighbours
from coupler.micro.relaxed import model as rk
from coupler.micro.relaxed import native as relaxed
from coupler.rve import RVE
from coupler.tensors import rotate_first_piola, rotate_tangent
from coupler.validation.crosscheck import relative_deviation
from coupler.validation.extremes import FD_STEP, OBJECTIVITY_ANGLE, _perturbed, rotation

#: increments of the paths tried after a failed direct jump, in order
PATHS = (10, 50)
#: a row tries no further path after this many seconds [s]
ROW_BUDGET_S = 20.0
#: pairs with |eps| <= KINK_REACH * h * |L| make the tangent check straddle a kink of E
KINK_REACH = 10.0


@dataclass(frozen=True)
class RelaxedRow:
    """The relaxed RVE's answer to one case (``refusal`` set, or the checks).

    ``path``: "direct" or "path of n"; ``iterations``, ``fire_steps``,
    ``residual`` (max |g| / force scale) and ``rattlers`` are those of the
    relaxation at F; ``energy_ratio`` is ``W_rel / (E(F, w_s)/V)`` (<= 1).
    """

    refusal: str | None = None
    path: str = "direct"
    contacts: int = 0
    iterations: int = 0
    fire_steps: int = 0
    rattlers: int = 0
    residual: float = 0.0
    finite: bool = True
    objectivity: float = 0.0
    tangent_fd: float = 0.0
    tangent_fd_branch: float = 0.0
    energy_ratio: float = 0.0
    seconds: float = 0.0
    kink_pairs: int = 0
    tangent_note: str = ""
    branch_note: str = ""
    lammps: object = None


def polar(F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """F = R U with R a rotation and U symmetric positive definite (det F > 0)."""
    u, s, vt = np.linalg.svd(F)
    R = u @ vt
    if np.linalg.det(R) < 0:  # det F > 0 but u, vt both reflections
        u[:, -1] *= -1.0
        s[-1] *= -1.0
        R = u @ vt
    return R, vt.T @ np.diag(s) @ vt


def path_points(F: np.ndarray, n: int) -> list[np.ndarray]:
    """F_t, t = 1/n, ..., 1 (module docstring); F_1 = F."""
    R, U = polar(F)
    theta = float(np.arctan2(R[1, 0], R[0, 0]))
    d = F.shape[0]
    out = [
        rotation(np.degrees(k / n * theta)) @ (np.eye(d) + k / n * (U - np.eye(d)))
        for k in range(1, n)
    ]
    return out + [np.array(F, dtype=float)]


def _rotated(state, Q):
    return state.replace(fluctuation=np.asarray(state["fluctuation"]) @ Q.T)


def _along(rve: RVE, F: np.ndarray, start, n: int):
    """Relax along the path of n increments; returns (state before the last, result)."""
    state, F_prev = start, np.eye(rve.dimension)
    points = path_points(F, n)
    for k, Fk in enumerate(points):
        dR = polar(Fk)[0] @ polar(F_prev)[0].T
        s = _rotated(state, dR)
        try:
            r = relaxed.evaluate(rve, Fk, s, tangent=k == n - 1)
        except InadmissibleState as exc:
            raise InadmissibleState(f"increment {k + 1} of {n}: {exc}") from None
        state, F_prev = r.state, Fk
    return s, r


def _refused_at(rve: RVE, F, state, failures):
    """Raise where F itself is refused (the engines' limits of F, ``deformation_batch``, or
    the neighbour list's candidate search, a limit of F alone): every path ends at that F,
    so none is tried."""
    w = np.asarray(state["fluctuation"])
    try:
        deformation_batch(F, rve)
        build_neighbours(rve, F, w, relaxed.GAP_RADII * float(rve.radii.min()))
    except InadmissibleState:
        raise InadmissibleState(
            "; ".join(failures) + " (F itself is refused: no path tried)"
        ) from None


def _checked(what: str, rve: RVE, F, state, tangent=False):
    """relaxed.evaluate, its failure prefixed with ``what`` (F relaxed fine, a check did not)."""
    try:
        return relaxed.evaluate(rve, F, state, tangent=tangent)
    except InadmissibleState as exc:
        raise InadmissibleState(f"{what}: {exc}") from None


def check_relaxed(rve: RVE, F: np.ndarray, start=None, lammps=None) -> RelaxedRow:
    """The relaxed checks of one case, or its refusal (module docstring).

    ``start``: the relaxed F = I result of this RVE (computed if None).  ``lammps``: a
    :class:`~coupler.micro.relaxed.lammps_instance.LammpsRelaxer` of this RVE, to relax F in LAMMPS
    too, from the same start (:mod:`coupler.validation.extremes_relaxed_lammps`; the row's
    ``lammps``).
    """
    at: dict = {}
    row = _check_native(rve, F, start, at)
    if lammps is None:
        return row
    from coupler.validation.extremes_relaxed_lammps import LammpsRow, check_lammps

    if "start" not in at:
        lrow = LammpsRow(failure="no start state (the native relaxation at F = I failed)")
    else:
        lrow = check_lammps(lammps, F, at["start"], at.get("result"))
    return replace(row, lammps=lrow)


def _check_native(rve: RVE, F: np.ndarray, start, at: dict) -> RelaxedRow:
    """:func:`check_relaxed` natively; ``at`` receives the start of the relaxation at F
    (``"start"``) and its result (``"result"``) where there are such."""
    t0 = time.perf_counter()
    try:
        if start is None:
            try:
                start = relaxed.evaluate(rve, np.eye(rve.dimension), relaxed.initial_state(rve))
            except InadmissibleState as exc:
                raise InadmissibleState(f"at F = I: {exc}") from None
        path = "direct"
        at["start"] = start.state
        try:
            s, r = start.state, relaxed.evaluate(rve, F, start.state)
        except InadmissibleState as direct:
            failures, r = [f"direct: {direct}"], None
            _refused_at(rve, F, start.state, failures)
            for n in PATHS:
                if time.perf_counter() - t0 > ROW_BUDGET_S:
                    failures.append(f"path of {n} not tried (row over {ROW_BUDGET_S:g} s)")
                    break
                try:
                    s, r = _along(rve, F, start.state, n)
                    path = f"path of {n}"
                    break
                except InadmissibleState as exc:
                    failures.append(f"path of {n}: {exc}")
            if r is None:
                raise InadmissibleState("; ".join(failures)) from None
        at["start"], at["result"] = s, r
        Q = rotation(np.degrees(OBJECTIVITY_ANGLE))
        rq = _checked("objectivity check at QF", rve, Q @ F, _rotated(s, Q), True)
        plus_minus, h = _perturbed(F)
        kinks = kink_pairs(rve, F, r.state, h)
        fd, note = _differences(
            "tangent check at F +- h", rve, plus_minus, s, h, kinks, r.tangent.shape
        )
        br, bnote = _differences(
            "branch tangent check at F +- h", rve, plus_minus, r.state, h, kinks, r.tangent.shape
        )
    except (InadmissibleState, InputError) as exc:
        return RelaxedRow(refusal=str(exc), seconds=time.perf_counter() - t0)
    w_s = np.asarray(s["fluctuation"])
    nb = build_neighbours(rve, F, w_s, relaxed.GAP_RADII * float(rve.radii.min()))
    E_s = rk.energy(rve.kn, rk.touching(nb, F, w_s)) / rve.volume
    finite = bool(
        np.isfinite(r.energy)
        and np.all(np.isfinite(r.first_piola))
        and np.all(np.isfinite(r.tangent))
    )
    objectivity = max(
        relative_deviation(rq.first_piola, rotate_first_piola(Q[None], r.first_piola[None])[0]),
        relative_deviation(rq.tangent, rotate_tangent(Q[None], r.tangent[None])[0]),
    )
    return RelaxedRow(
        path=path,
        contacts=r.contacts,
        iterations=r.iterations,
        fire_steps=r.relaxation.fire_steps,
        rattlers=r.rattlers,
        residual=r.relaxation.residual,
        finite=finite,
        objectivity=objectivity,
        tangent_fd=np.nan if note else relative_deviation(r.tangent, fd),
        tangent_fd_branch=np.nan if bnote else relative_deviation(r.tangent, br),
        energy_ratio=r.energy / E_s if E_s > 0 else (0.0 if r.energy == 0 else np.inf),
        seconds=time.perf_counter() - t0,
        kink_pairs=kinks,
        tangent_note=note,
        branch_note=bnote,
    )


def kink_pairs(rve: RVE, F: np.ndarray, state, h: float) -> int:
    """Pairs of the relaxed state (F, w) with ``|eps| <= KINK_REACH h |L|`` (module docstring).

    Parameters
    ----------
    rve : RVE
    F : ndarray (d, d)
    state
        The relaxed state at F (its ``fluctuation`` w [m]).
    h : float
        The difference step of the tangent check (a component of F).
    """
    w = np.asarray(state["fluctuation"])
    nb = build_neighbours(rve, F, w, relaxed.GAP_RADII * float(rve.radii.min()))
    rows = np.arange(len(nb.i))
    c = rk.contact_model(0.0, nb, F, w, 0, rows=rows)[0]
    L = np.linalg.norm(c.branch, axis=1)
    return int(np.count_nonzero(np.abs(c.overlap) <= KINK_REACH * h * L))


def _differences(what, rve, plus_minus, state, h, kinks, shape):
    """Central differences of relaxed P from ``state`` at the 8 perturbed F, and a note.

    A failed relaxation fails the row, except where ``kinks`` > 0 (the check straddles a
    kink of E): then the note says so in one line and the differences are NaN.
    """
    P, failed = [], []
    for Fp in plus_minus:
        try:
            P.append(relaxed.evaluate(rve, Fp, state).first_piola)
        except InadmissibleState as exc:
            if not kinks:
                raise InadmissibleState(f"{what}: {exc}") from None
            failed.append(str(exc))
    if failed:
        return np.full(shape, np.nan), (
            f"not differentiable: {kinks} pairs within the step of eps = 0; "
            f"{len(failed)} of {len(plus_minus)} relaxations at F +- h failed ({failed[0]})"
        )
    fd = np.empty(shape)
    for n, (k, L) in enumerate((k, L) for k in range(2) for L in range(2)):
        fd[:, :, k, L] = (P[2 * n] - P[2 * n + 1]) / (2.0 * h)
    return fd, ""


class RelaxedBattery:
    """:func:`check_relaxed` over cases, relaxing each RVE at F = I once (cached by id).

    ``lammps=True``: each row is also relaxed by the LAMMPS relaxed engine from the same
    start (one :class:`~coupler.validation.extremes_relaxed_lammps.BudgetedRelaxer` per RVE,
    cached by id; ``isolated``: in a spawned worker process instead, ended where one LAMMPS
    call overruns the row budget, ``validation.extremes_relaxed_lammps.LammpsWorker``;
    :meth:`close` ends them).
    """

    def __init__(self, lammps: bool = False, isolated: bool = False):
        self._starts: dict[int, object] = {}
        self._lammps: dict[int, object] | None = {} if lammps else None
        self._worker = None
        if lammps and isolated:
            from coupler.validation.extremes_relaxed_lammps import LammpsWorker

            self._worker = LammpsWorker()

    def start(self, rve: RVE):
        key = id(rve)
        if key not in self._starts:
            try:
                self._starts[key] = relaxed.evaluate(
                    rve, np.eye(rve.dimension), relaxed.initial_state(rve), tangent=False
                )
            except (InadmissibleState, InputError) as exc:
                self._starts[key] = f"at F = I: {exc}"
        return self._starts[key]

    def relaxer(self, rve: RVE):
        """The LAMMPS relaxer of ``rve`` (None without ``lammps``)."""
        if self._lammps is None:
            return None
        if self._worker is not None:
            return self._worker.bound(rve)
        key = id(rve)
        if key not in self._lammps:
            from coupler.validation.extremes_relaxed_lammps import BudgetedRelaxer

            self._lammps[key] = (rve, BudgetedRelaxer(rve))  # rve kept: its id stays unique
        return self._lammps[key][1]

    def __call__(self, case) -> RelaxedRow:
        t0 = time.perf_counter()
        start = self.start(case.rve)
        if isinstance(start, str):
            row = RelaxedRow(refusal=start, seconds=time.perf_counter() - t0)
            if self._lammps is not None:
                from coupler.validation.extremes_relaxed_lammps import LammpsRow

                row = replace(row, lammps=LammpsRow(failure=f"no start state ({start})"))
            return row
        return check_relaxed(case.rve, case.F, start, self.relaxer(case.rve))

    def close(self) -> None:
        for _, lmp in (self._lammps or {}).values():
            lmp.close()
        if self._lammps:
            self._lammps.clear()
        if self._worker is not None:
            self._worker.end()


__all__ = [
    "FD_STEP",
    "PATHS",
    "KINK_REACH",
    "ROW_BUDGET_S",
    "RelaxedBattery",
    "RelaxedRow",
    "check_relaxed",
    "kink_pairs",
    "path_points",
]
