"""Cross-validation of the native and LAMMPS relaxed RVEs from the same start (§7).

Both minimisers relax every F of a battery from one committed state w_n — the
RVE relaxed natively at F = I from its file positions — so that both are asked
for the same local minimum of E(F, w) (docs/theory.md (14)); the row "start"
compares the two relaxations at F = I from the file positions themselves.  The
battery: increments ``F = I + h D`` with h = 1e-5, 1e-4, 1e-3, 1e-2 in simple
shear 12, uniaxial compression 11, biaxial compression and one random unit
direction (fixed seed), and one rotated case ``Q F`` from the rotated start
``w_n Q^T`` (the frame of LAMMPS's box turns with it).

Deviations are :func:`coupler.validation.crosscheck.relative_deviation` of W, P and
A_rel (0 where both are below 1e-12 of the start's: an unjammed packing).  Pass:
every row within ``TOLERANCE_P`` in P and W and ``TOLERANCE_A`` in A, with the
same load-bearing network (contacts between non-rattlers; a rattler's contacts
touch at eps = 0 and are counted or not by round-off) and the same rattlers.  A
row where both minimisers converged to minima with different networks after a
rearrangement (FIRE in either) is reported as another minimum and not compared:
through a rearrangement, round-off decides between saddles and the two paths need
not end in the same minimum.  Without FIRE a different network fails.  The
LAMMPS relaxation stops at the round-off floor of its forces where 1e-12 of
kn mean(eps) is out of its reach (docs/relaxed.md, LAMMPS).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coupler.errors import InadmissibleState
from coupler.micro.relaxed import lammps_minimiser as LR
from coupler.micro.relaxed import native as R
from coupler.rve import RVE
from coupler.validation.crosscheck import (
    BATTERY_SEED,
    _rotation,
    relative_deviation,
)
from coupler.validation.crosscheck import RELAXED_TOLERANCE_A as TOLERANCE_A
from coupler.validation.crosscheck import RELAXED_TOLERANCE_P as TOLERANCE_P

INCREMENTS = (1e-5, 1e-4, 1e-3, 1e-2)
#: W, P, A below this fraction of the start's count as zero in both engines (unjammed)
UNJAMMED = 1e-12


def directions(d: int, seed: int = BATTERY_SEED) -> list[tuple[str, np.ndarray]]:
    """Unit directions D (Frobenius norm 1) of the increments."""
    shear = np.eye(d, k=1)
    uni = np.zeros((d, d))
    uni[0, 0] = -1.0
    bi = -np.eye(d) / np.sqrt(d)
    r = np.random.default_rng(seed).standard_normal((d, d))
    out = [("shear 12", shear), ("uniaxial 11", uni), ("biaxial", bi), ("random", r)]
    return [(k, D / np.linalg.norm(D)) for k, D in out]


def battery(d: int) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """``(label, F, Q)``: each F is relaxed from the start rotated by Q (w_n Q^T)."""
    cases = []
    for h in INCREMENTS:
        for label, D in directions(d):
            cases.append((f"{label} h={h:g}", np.eye(d) + h * D, np.eye(d)))
    Q = _rotation(90.0, d)
    F = np.eye(d) + 1e-4 * directions(d)[0][1]
    cases.append(("rotation 90 x shear 12 h=1e-4", Q @ F, Q))
    return cases


@dataclass(frozen=True)
class RelaxedRow:
    """One F: deviations of LAMMPS from native and what each minimiser did."""

    label: str
    F: np.ndarray
    energy: float
    first_piola: float
    tangent: float
    network: tuple[int, int]
    rattlers: tuple[int, int]
    same_network: bool
    iterations: tuple[int, int]
    fire_steps: tuple[int, int]
    residual: tuple[float, float]
    error: str | None = None

    @property
    def other_minimum(self) -> bool:
        """Both converged, to minima with different networks, after a rearrangement (FIRE in
        either): from one start, the two minimisers' paths through a rearrangement need not
        end in the same minimum (round-off decides between saddles), so the row is reported,
        not compared.  Without FIRE a different network fails the row."""
        return self.error is None and not self.same_network and max(self.fire_steps) > 0

    def passed(self, tolerance_P: float = TOLERANCE_P, tolerance_A: float = TOLERANCE_A) -> bool:
        """Within the tolerances (W and P: ``tolerance_P``; A: ``tolerance_A``), same network,
        or :attr:`other_minimum`."""
        if self.other_minimum:
            return True
        return (
            self.error is None
            and self.same_network
            and max(self.energy, self.first_piola) <= tolerance_P
            and self.tangent <= tolerance_A
        )

    def as_dict(self) -> dict:
        """The row as JSON-ready values (pairs as [native, lammps])."""
        return {
            "case": self.label,
            "F": self.F.tolist(),
            "dev_W": self.energy,
            "dev_P": self.first_piola,
            "dev_A": self.tangent,
            "network_contacts": list(self.network),
            "rattlers": list(self.rattlers),
            "same_network": self.same_network,
            "other_minimum": self.other_minimum,
            "newton_iterations": list(self.iterations),
            "fire_steps": list(self.fire_steps),
            "residual": list(self.residual),
            "error": self.error,
        }


def _network(res) -> set:
    """The load-bearing contacts (``relaxed.network_contacts``, those of the tangent (16))."""
    c = R.network_contacts(res.relaxation.contacts, res.state["rattler"])
    i, j, n = c.i.tolist(), c.j.tolist(), c.image.tolist()
    return {(a, b, *m) for a, b, m in zip(i, j, n, strict=True)}


def deviation(x, y, reference) -> float:
    """:func:`relative_deviation`, 0 where both are below ``UNJAMMED`` of ``reference``
    (the start's value): a packing that unjams relaxes to W = P = 0 up to round-off."""
    floor = UNJAMMED * float(np.max(np.abs(reference)))
    if max(float(np.max(np.abs(x))), float(np.max(np.abs(y)))) <= floor:
        return 0.0
    return relative_deviation(x, y)


def compare(label, F, a, b, start=None) -> RelaxedRow:
    """The row of native result ``a`` and LAMMPS result ``b`` at F (``start``: the scale of
    an unjammed packing's round-off, :func:`deviation`)."""
    na, nb = _network(a), _network(b)
    same = na == nb and np.array_equal(a.state["rattler"], b.state["rattler"])
    ref = a if start is None else start
    return RelaxedRow(
        label=label,
        F=F,
        energy=deviation(a.energy, b.energy, ref.energy),
        first_piola=deviation(a.first_piola, b.first_piola, ref.first_piola),
        tangent=deviation(a.tangent, b.tangent, ref.tangent),
        network=(len(na), len(nb)),
        rattlers=(a.rattlers, b.rattlers),
        same_network=same,
        iterations=(a.iterations, b.iterations),
        fire_steps=(a.relaxation.fire_steps, b.relaxation.fire_steps),
        residual=(a.relaxation.residual, b.relaxation.residual),
    )


def _failed(label, F, exc) -> RelaxedRow:
    nan = float("nan")
    return RelaxedRow(label, F, nan, nan, nan, (0, 0), (0, 0), False, (0, 0), (0, 0),
                      (nan, nan), error=str(exc))  # fmt: skip


def crosscheck_relaxed(rve: RVE, lammps: LR.LammpsRelaxer, cases=None) -> list[RelaxedRow]:
    """Relax the battery (default :func:`battery`) natively and in LAMMPS from one start."""
    d = rve.dimension
    file_start = R.initial_state(rve)
    start = R.evaluate(rve, np.eye(d), file_start)
    rows = [compare("start (I from the file positions)", np.eye(d), start,
                    LR.evaluate(lammps, np.eye(d), file_start))]  # fmt: skip
    for label, F, Q in battery(d) if cases is None else cases:
        w0 = start.state.replace(fluctuation=start.state["fluctuation"] @ Q.T)
        try:
            a = R.evaluate(rve, F, w0)
            b = LR.evaluate(lammps, F, w0)
        except InadmissibleState as exc:  # reported as a failed row, the others still run
            rows.append(_failed(label, F, exc))
            continue
        rows.append(compare(label, F, a, b, start))
    return rows


def format_table(
    rows: list[RelaxedRow], tolerance_P: float = TOLERANCE_P, tolerance_A: float = TOLERANCE_A
) -> str:
    """Plain-text table; pairs are native/LAMMPS."""
    head = (
        f"{'case':<34} {'dev W':>8} {'dev P':>8} {'dev A':>8} {'network':>9} {'rattl.':>7} "
        f"{'Newton':>6} {'FIRE':>12} {'residual':>17}"
    )
    lines = ["native vs LAMMPS relaxed, from the same start; pairs are native/LAMMPS", head]
    for r in rows:
        if r.error is not None:
            lines.append(f"{r.label:<34} FAILED: {r.error}")
            continue
        net = f"{r.network[0]}/{r.network[1]}" + ("" if r.same_network else "*")
        lines.append(
            f"{r.label:<34} {r.energy:8.1e} {r.first_piola:8.1e} {r.tangent:8.1e} {net:>9} "
            f"{f'{r.rattlers[0]}/{r.rattlers[1]}':>7} "
            f"{f'{r.iterations[0]}/{r.iterations[1]}':>6} "
            f"{f'{r.fire_steps[0]}/{r.fire_steps[1]}':>12} "
            f"{f'{r.residual[0]:.0e}/{r.residual[1]:.0e}':>17}"
        )
    bad = [r.label for r in rows if not r.passed(tolerance_P, tolerance_A)]
    other = [r.label for r in rows if r.other_minimum]
    if other:
        lines.append(
            f"* another minimum after a rearrangement (FIRE), reported, not compared: "
            f"{', '.join(other)}"
        )
    lines.append(
        f"tolerances: P and W {tolerance_P:g}, A {tolerance_A:g}, the same network and rattlers; "
        + ("every row within" if not bad else f"{len(bad)} row(s) outside: {', '.join(bad)}")
    )
    return "\n".join(lines)
