"""The LAMMPS relaxed engine in the relaxed extremes battery (issue 12, docs/extremes.md).

Each row of :mod:`coupler.micro.extremes_relaxed` is also relaxed by the LAMMPS relaxed
engine (:mod:`coupler.micro.lammps_relaxed`), from the native row's start: the state
``w_s`` from which the native relaxation at F started (the RVE relaxed natively at
F = I, or the state before the last increment of the path that reached F); where the
native relaxation at F failed or was refused, from the F = I state (the direct jump).
Per row:

* the LAMMPS relaxation at F: converged, with its Newton iterations, FIRE steps and
  residual ``max|g| / (kn mean eps)``, or its one-line reason: "refused: ..." where the
  engine's limits of F alone refuse it (the box, neighbour pairs and ghost atoms,
  ``LammpsRelaxer.frame``), else the minimiser's :class:`~coupler.errors.InadmissibleState`;
* its agreement with the native relaxation at F from the same start
  (:func:`coupler.micro.crosscheck_relaxed.compare`): the relative deviations of P and
  A_rel, with the same load-bearing network and rattlers, against ``TOLERANCE_P`` = 1e-8
  and ``TOLERANCE_A`` = 1e-6.  Where both converged to minima with different networks
  after a rearrangement (FIRE in either engine) the row says "another minimum" with the
  energies and the network sizes: from one start, two minimisers through a
  rearrangement need not end in the same minimum.  A different network without FIRE is
  a disagreement;
* LAMMPS objectivity: relaxed in LAMMPS at ``QF`` from ``w_s Q^T`` against ``Q P(F)``
  and the rotated A (Q by 0.7 rad), while the row has run less than ``ROW_BUDGET_S``.

A row whose native relaxation at F has more than ``MAX_CONTACTS`` contacts is skipped
with that reason (J = 1e-3: 121 215 contacts, 5.4 minutes natively; LAMMPS reads and
orders its whole neighbour list at every evaluation).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from coupler.errors import InadmissibleState, InputError
from coupler.micro import lammps_relaxed as LR
from coupler.micro.crosscheck import relative_deviation
from coupler.micro.crosscheck_relaxed import TOLERANCE_A, TOLERANCE_P, compare
from coupler.tensors import rotate_first_piola, rotate_tangent

#: the LAMMPS objectivity check is not run once the LAMMPS part of a row has run this long [s]
ROW_BUDGET_S = 60.0
#: rows whose native relaxation at F has more contacts than this are not relaxed in LAMMPS
MAX_CONTACTS = 20_000


@dataclass(frozen=True)
class LammpsRow:
    """The LAMMPS relaxed engine's answer to one row (module docstring).

    ``failure``: the one-line reason where LAMMPS did not relax at F (None: converged);
    ``skipped``: why LAMMPS was not run.  ``dev_P``, ``dev_A``: relative deviations from
    the native relaxation at F (NaN without one); ``same_network``: the same load-bearing
    network and rattlers; ``fire``: FIRE steps in either engine; ``energies``: W of
    (native, LAMMPS) [Pa]; ``network``: load-bearing contacts of (native, LAMMPS);
    ``objectivity``: NaN where not run (``objectivity_note`` says why).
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


def check_lammps(lmp: LR.LammpsRelaxer, F: np.ndarray, start, native=None) -> LammpsRow:
    """Relax in LAMMPS at F from the state ``start``; compare with ``native`` (the native
    result at F from the same start, None where it failed).  Never raises for a failure of
    the relaxation: the row holds its one-line reason."""
    t0 = time.perf_counter()
    if native is not None and native.contacts > MAX_CONTACTS:
        return LammpsRow(
            skipped=f"not run: {native.contacts} contacts natively, over {MAX_CONTACTS} "
            "(a LAMMPS relaxation of that many would be far over the row budget)"
        )
    try:
        lmp.frame(F)  # the engine's limits of F alone (box, neighbour pairs, ghosts)
    except (InadmissibleState, InputError) as exc:
        return LammpsRow(failure=f"refused: {exc}", seconds=time.perf_counter() - t0)
    try:
        b = LR.evaluate(lmp, F, start, tangent=True)
    except (InadmissibleState, InputError) as exc:
        return LammpsRow(failure=str(exc), seconds=time.perf_counter() - t0)
    fields = dict(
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
    fields.update(_objectivity(lmp, F, start, b, t0))
    return LammpsRow(seconds=time.perf_counter() - t0, **fields)


def _objectivity(lmp, F, start, b, t0) -> dict:
    from coupler.micro.extremes import OBJECTIVITY_ANGLE, rotation

    elapsed = time.perf_counter() - t0
    if elapsed > ROW_BUDGET_S:
        return {"objectivity_note": f"not run (row over {ROW_BUDGET_S:g} s)"}
    Q = rotation(np.degrees(OBJECTIVITY_ANGLE))
    s = start.replace(fluctuation=np.asarray(start["fluctuation"]) @ Q.T)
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
        versus = "no native answer"
    elif row.other_minimum:
        Wn, Wl = row.energies
        ratio = f"{Wl / Wn:.6g}" if Wn > 0 else f"{Wl:.3g} Pa vs 0"
        versus = (
            f"another minimum (rearranged): W_LAMMPS / W_native = {ratio}, network "
            f"{row.network[1]} / {row.network[0]} (P {row.dev_P:.1e}, A {row.dev_A:.1e})"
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


__all__ = ["MAX_CONTACTS", "ROW_BUDGET_S", "LammpsRow", "check_lammps", "lammps_cells"]
