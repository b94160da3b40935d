"""The micro stability battery (issue 9): extreme F and degenerate RVEs on both engines.

Each case is an RVE and an F.  For every engine a row records either a
refusal (the one-line message of :class:`~coupler.errors.InadmissibleState`
or :class:`~coupler.errors.InputError`) or the answer's checks:

* finite: W, P, A contain no NaN or inf;
* objectivity: ``dev(P(QF), Q P(F))`` and ``dev(A(QF), Q Q A(F))`` for a
  rotation Q by 0.7 rad (docs/theory.md §3);
* tangent: ``dev(A, central differences of P)`` with steps ``FD_STEP |F|``;
* the engines' agreement: the cross-check deviation beyond the LAMMPS
  round-off bound (``crosscheck.CrosscheckRow.worst``), and the contact counts.

``dev`` is :func:`coupler.validation.crosscheck.relative_deviation`.  The table of
docs/extremes.md is made by ``python benchmarks/extremes_table.py``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from coupler.errors import InadmissibleState, InputError
from coupler.rve import RVE
from coupler.tensors import rotate_first_piola, rotate_tangent
from coupler.validation.crosscheck import crosscheck, relative_deviation

#: relative step of the central differences of the tangent check
FD_STEP = 1e-7
#: rotation of the objectivity check [rad]
OBJECTIVITY_ANGLE = 0.7


def rotation(degrees: float) -> np.ndarray:
    t = np.radians(degrees)
    return np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])


def shear(gamma: float) -> np.ndarray:
    return np.array([[1.0, gamma], [0.0, 1.0]])


def touching_lattice(nx=4, ny=4, a=1e-3, kn=2.8e7) -> RVE:
    """Triangular lattice of discs of radius a/2: every neighbour pair touches at F = I."""
    X = [((i + 0.5 * (j % 2)) * a, j * a * np.sqrt(3) / 2) for j in range(ny) for i in range(nx)]
    H = np.diag([nx * a, ny * a * np.sqrt(3) / 2])
    return RVE(np.array(X), np.full(nx * ny, 0.5 * a), H, kn)


def tiny_cell() -> RVE:
    """Two discs in a cell smaller than a disc: self-image contacts."""
    X = np.array([[0.1, 0.2], [0.62, 0.55]])
    return RVE(X, [0.56, 0.41], np.array([[1.0, 0.15], [0.0, 0.9]]), 3.0)


def scaled(rve: RVE, factor: float) -> RVE:
    """The same RVE with every length times ``factor`` (the same W, P, A)."""
    return RVE(factor * rve.positions, factor * rve.radii, factor * rve.cell, rve.kn)


def with_big_disc(rve: RVE, radius_in_edges: float) -> RVE:
    """``rve`` with its first disc's radius set to ``radius_in_edges`` cell edges."""
    radii = rve.radii.copy()
    radii[0] = radius_in_edges * float(np.max(np.abs(rve.cell)))
    return RVE(rve.positions, radii, rve.cell, rve.kn)


def mirrored(rve: RVE) -> RVE:
    """The same periodic system with a left-handed cell ``H diag(1, -1)``."""
    return RVE(rve.positions, rve.radii, rve.cell @ np.diag([1.0, -1.0]), rve.kn)


def with_kn(rve: RVE, kn: float) -> RVE:
    return RVE(rve.positions, rve.radii, rve.cell, kn)


def tiled(rve: RVE, k: int) -> RVE:
    """``rve`` repeated k x k times: a periodic RVE of k^2 N particles, the same response."""
    shifts = np.array([(a, b) for a in range(k) for b in range(k)], dtype=float) @ rve.cell.T
    X = (rve.positions[None, :, :] + shifts[:, None, :]).reshape(-1, 2)
    return RVE(X, np.tile(rve.radii, k * k), rve.cell * k, rve.kn)


@dataclass(frozen=True)
class Case:
    label: str
    rve: RVE
    F: np.ndarray


def micro_cases(base: RVE, large: RVE | None = None) -> list[Case]:
    """The battery on ``base`` (2D), plus a large RVE row if given (module docstring)."""
    squeeze = 0.9 * np.eye(2)
    cases = [Case(f"J = {J:g}", base, np.sqrt(J) * np.eye(2)) for J in (0.3, 0.1, 1e-3, 1e-6)]
    cases += [Case(f"shear gamma = {g:g}", base, shear(g)) for g in (5.0, 10.0, 50.0)]
    cases += [
        Case(f"rotation {a:g} deg x 0.9 I", base, rotation(a) @ squeeze)
        for a in (90.0, 179.9, 180.0, 270.0)
    ]
    cases.append(
        Case("rotation 30 deg x shear 2 x 0.9 I", base, rotation(30.0) @ shear(2.0) @ squeeze)
    )
    cases.append(Case("tension 1.5 I (opens every contact)", base, 1.5 * np.eye(2)))
    for kn in (1e-3, 1e12):
        cases.append(Case(f"kn = {kn:g} at 0.9 I", with_kn(base, kn), squeeze))
    cases.append(Case("elongated diag(10, 0.1)", base, np.diag([10.0, 0.1])))
    cases.append(Case("elongated diag(0.1, 10)", base, np.diag([0.1, 10.0])))
    cases.append(
        Case("thin box diag(5e-4, 2) (thinner than the cutoff)", base, np.diag([5e-4, 2.0]))
    )
    lattice = touching_lattice()
    for overlap in (1e-9, 1e-14):
        cases.append(
            Case(
                f"lattice, overlap {overlap:g} of r_i + r_j",
                lattice,
                (1.0 - overlap) * rotation(17.0),
            )
        )
    cases.append(Case("lattice, exactly touching, shear 1.3", lattice, shear(1.3)))
    cases.append(Case("cell smaller than a particle, 0.95 I", tiny_cell(), 0.95 * np.eye(2)))
    cases.append(Case("left-handed cell, shear 0.3 x 0.9 I", mirrored(base), shear(0.3) @ squeeze))
    # issue 27: F beyond the searches and beyond double precision, degenerate RVEs, kn's bound
    for s in (1e-8, 1e-20):
        cases.append(Case(f"stretch diag({s:g}, {1 / s:g}) (det F = 1)", base, np.diag([s, 1 / s])))
    cases.append(Case("1e308 I", base, 1e308 * np.eye(2)))
    cases.append(Case("shear gamma = 1e18", base, shear(1e18)))
    cases.append(
        Case("cell edges 8.4e-12 m (x 1e-9), 0.95 I", scaled(base, 1e-9), 0.95 * np.eye(2))
    )
    cases.append(
        Case("one disc of radius 6.1 cell edges, diag(0.8, 1.2)", with_big_disc(base, 6.1),
             np.diag([0.8, 1.2]))
    )  # fmt: skip
    cases.append(Case("kn = 1e+100 (the largest accepted) at 0.9 I", with_kn(base, 1e100), squeeze))
    if large is not None:
        cases.append(
            Case(
                f"{large.n_particles} particles, shear 0.1 x 0.95 I",
                large,
                shear(0.1) @ (0.95 * np.eye(2)),
            )
        )
    return cases


@dataclass(frozen=True)
class EngineRow:
    """One engine's answer to one case (``refusal`` set, or the checks)."""

    refusal: str | None = None
    contacts: int = 0
    finite: bool = True
    objectivity: float = 0.0
    tangent_fd: float = 0.0
    seconds: float = 0.0


def _perturbed(F: np.ndarray) -> np.ndarray:
    h = FD_STEP * max(float(np.max(np.abs(F))), 1e-300)
    out = []
    for k in range(2):
        for L in range(2):
            E = np.zeros((2, 2))
            E[k, L] = h
            out += [F + E, F - E]
    return np.array(out), h


def check_engine(engine, F: np.ndarray) -> EngineRow:
    """The checks of one engine at one F, or its refusal (module docstring)."""
    Q = rotation(np.degrees(OBJECTIVITY_ANGLE))
    plus_minus, h = _perturbed(F)
    batch = np.concatenate([F[None], (Q @ F)[None], plus_minus])
    t0 = time.perf_counter()
    try:
        res = engine.evaluate(batch)
    except (InadmissibleState, InputError) as exc:
        return EngineRow(refusal=_refusal(engine, F, exc))
    seconds = time.perf_counter() - t0
    W, P, A = res.energy, res.first_piola, res.tangent
    finite = bool(np.all(np.isfinite(W)) and np.all(np.isfinite(P)) and np.all(np.isfinite(A)))
    objectivity = max(
        relative_deviation(P[1], rotate_first_piola(Q[None], P[:1])[0]),
        relative_deviation(A[1], rotate_tangent(Q[None], A[:1])[0]),
    )
    fd = np.empty((2, 2, 2, 2))
    for n, (k, L) in enumerate((k, L) for k in range(2) for L in range(2)):
        fd[:, :, k, L] = (P[2 + 2 * n] - P[3 + 2 * n]) / (2.0 * h)
    return EngineRow(
        contacts=int(res.contacts[0]),
        finite=finite,
        objectivity=objectivity,
        tangent_fd=relative_deviation(A[0], fd),
        seconds=seconds,
    )


def _refusal(engine, F: np.ndarray, batch_error: Exception) -> str:
    """The refusal of F itself where the engine refuses F, else the batch's: a point of the
    checks (QF, F +- h) beyond a limit, e.g. F - h of diag(1e-8, 1e8) with det F < 0."""
    try:
        engine.evaluate(F[None], tangent=False)
    except (InadmissibleState, InputError) as exc:
        return str(exc)
    return f"the checks at QF and F +- h: {batch_error}"


@dataclass(frozen=True)
class CaseRow:
    case: Case
    native: EngineRow
    lammps: EngineRow | None
    agreement: float | None  # crosscheck worst (beyond the round-off bound); None if refused


def run_case(case: Case, engines=("native", "lammps")) -> CaseRow:
    """Both engines on one case, each in a fresh instance."""
    from coupler.micro import make_engine

    rows, opened = {}, {}
    try:
        for name in engines:
            opened[name] = make_engine(name, case.rve)
            rows[name] = check_engine(opened[name], case.F)
        agreement = None
        if len(opened) == 2 and not any(r.refusal for r in rows.values()):
            (row,) = crosscheck(opened["native"], opened["lammps"], [(case.label, case.F)])
            agreement = row.worst()
    finally:
        for e in opened.values():
            e.close()
    return CaseRow(case, rows["native"], rows.get("lammps"), agreement)
