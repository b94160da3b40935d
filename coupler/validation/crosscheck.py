"""Cross-validation of two micro engines on a fixed battery of deformation gradients.

The battery (:func:`battery`) covers what the macro solver and the RVE
studies ask of an engine: the reference state, uniaxial and biaxial
compression down to J = 0.6, simple shear in 12 and 21 up to gamma = 5 (far
past LAMMPS's tilt limit), finite rotations by 90 and 179 degrees combined
with compression, a tension that opens every contact, and three random F
from a fixed seed (rescaled to J = 0.85).

Relative deviation of a quantity X (W, P or A) at one F::

    dev(X) = max |X_a - X_b| / max(max |X_a|, max |X_b|)

the largest entry-wise difference measured against the largest entry of
either engine's result at that F, so that near-zero entries of a tensor do
not inflate it.  If both results are exactly zero (the open tension case)
the deviation is 0; if only one is, it is 1.

Round-off bound of the LAMMPS engine (issue 9 item 5).  LAMMPS computes
overlaps from absolute, wrapped coordinates: ``eps = r_i + r_j - |x_j - x_i|``
with ``|x| <= x_max`` (the box extent plus the ghost cutoff), so each overlap
carries an error of up to about ``LAMMPS_OVERLAP_ULPS * eps_mach * x_max``,
whatever the overlap itself.  That is round-off of the *force scale*, not of
the stress: at an overlap of 1e-9 of the radius sum the relative error of P is
~1e-8, at 1e-14 it is ~1e-3 (measured on a triangular lattice).  Any
computation of ``r_i + r_j - |l|`` cancels; the native engine and the brute
force work with reference branch vectors, so their error per overlap is
``~eps_mach (r_i + r_j)`` instead, a factor x_max / (r_i + r_j) smaller.
The cross-check therefore compares each deviation of W and P with the
tolerance *plus* this bound, relative to the same scale::

    B_P = (kn/V) delta sum_c |L_c|,   B_W = (kn/V) delta sum_c (eps_c + delta),
    delta = LAMMPS_OVERLAP_ULPS eps_mach x_max

(sums over the native engine's contacts).  A is not widened: its dominant
part (r_i + r_j)/l does not depend on eps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coupler.lammps.box import lammps_boxes
from coupler.lammps.limits import LAMMPS_OVERLAP_ULPS
from coupler.micro.engine import MicroEngine
from coupler.rve import right_handed

#: seed of the three random deformation gradients of the battery
BATTERY_SEED = 20261213
#: the stretch of the tension case; checked to open every contact of the RVE
TENSION_STRETCH = 1.5
#: volume ratio of the random deformation gradients (compressive: contacts stay closed)
RANDOM_J = 0.85
#: tolerances of the relaxed cross-check (coupler/validation/crosscheck_relaxed.py): W and P, A
RELAXED_TOLERANCE_P, RELAXED_TOLERANCE_A = 1e-8, 1e-6


def _rotation(degrees: float, d: int) -> np.ndarray:
    t = np.radians(degrees)
    R = np.eye(d)
    R[:2, :2] = [[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]]
    return R


def _diag(d: int, **entries) -> np.ndarray:
    F = np.eye(d)
    for key, v in entries.items():
        k = int(key[1]) - 1
        F[k, k] = v
    return F


def battery(dimension: int, seed: int = BATTERY_SEED) -> list[tuple[str, np.ndarray]]:
    """The fixed list of ``(label, F)`` of the cross-check (module docstring)."""
    d = dimension
    cases = [("identity", np.eye(d))]
    for J in (0.9, 0.75, 0.6):
        cases.append((f"uniaxial 11 J={J}", _diag(d, f1=J)))
        cases.append((f"uniaxial 22 J={J}", _diag(d, f2=J)))
        s = np.sqrt(J)
        cases.append((f"biaxial J={J}", _diag(d, f1=s, f2=s)))
    for gamma in (0.1, 0.5, 1.3, 2.5, 5.0):
        for i, j in ((0, 1), (1, 0)):
            F = np.eye(d)
            F[i, j] = gamma
            cases.append((f"shear {i + 1}{j + 1} gamma={gamma}", F))
    cases.append(("rotation 90 x uniaxial 11 0.8", _rotation(90, d) @ _diag(d, f1=0.8)))
    cases.append(("rotation 179 x biaxial 0.9", _rotation(179, d) @ _diag(d, f1=0.9, f2=0.9)))
    cases.append(
        (
            "rotation 179 x shear 12 0.3",
            _rotation(179, d) @ (np.eye(d) + 0.3 * np.eye(d, k=1)) @ _diag(d, f2=0.9),
        )
    )
    cases.append((f"tension {TENSION_STRETCH}", TENSION_STRETCH * np.eye(d)))
    rng = np.random.default_rng(seed)
    k = 0
    while k < 3:
        F = np.eye(d) + 0.25 * rng.standard_normal((d, d))
        J = np.linalg.det(F)
        if J > 0.3:  # rescaled to J = 0.85 so that the packing stays in contact
            k += 1
            cases.append((f"random {k}", F * (RANDOM_J / J) ** (1.0 / d)))
    return cases


def relative_deviation(a, b) -> float:
    """``max |a - b| / max(max |a|, max |b|)``; 0 when both are exactly zero."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    scale = max(float(np.max(np.abs(a))), float(np.max(np.abs(b))))
    if scale == 0.0:
        return 0.0
    return float(np.max(np.abs(a - b))) / scale


@dataclass(frozen=True)
class CrosscheckRow:
    """Deviations of engine b from engine a at one F of the battery."""

    label: str
    F: np.ndarray
    contacts_a: int
    contacts_b: int
    energy: float
    first_piola: float
    tangent: float
    energy_bound: float = 0.0
    first_piola_bound: float = 0.0

    def worst(self) -> float:
        """The largest deviation beyond the round-off bound; 1 if the contact counts differ."""
        if self.contacts_a != self.contacts_b:
            return 1.0
        return max(
            max(self.energy - self.energy_bound, 0.0),
            max(self.first_piola - self.first_piola_bound, 0.0),
            self.tangent,
        )


def lammps_roundoff(engine: MicroEngine, F: np.ndarray) -> tuple[float, float]:
    """Absolute round-off bounds ``(B_W, B_P)`` of the LAMMPS engine at one F (module docstring).

    ``engine`` supplies the contacts (any engine; the native one is cheap).
    """
    rve = engine.rve
    h = lammps_boxes(F[None], right_handed(rve).cell).h[0]
    x_max = float(np.abs(h).sum(axis=1).max()) + 2.0 * 2.0 * float(rve.radii.max())
    delta = LAMMPS_OVERLAP_ULPS * np.finfo(float).eps * x_max
    cs = engine.contacts(F)
    scale = rve.kn / rve.volume
    bound_P = scale * delta * float(np.sum(np.linalg.norm(cs.branch, axis=1)))
    bound_W = scale * delta * float(np.sum(np.abs(cs.overlap) + delta))
    return bound_W, bound_P


def _relative_bound(bound: float, a, b) -> float:
    scale = max(float(np.max(np.abs(a))), float(np.max(np.abs(b))))
    return 0.0 if scale == 0.0 else bound / scale


def crosscheck(a: MicroEngine, b: MicroEngine, cases=None) -> list[CrosscheckRow]:
    """Evaluate the battery (default: :func:`battery`) with both engines and compare.

    Where either engine is the LAMMPS engine, W and P are compared with the
    tolerance plus :func:`lammps_roundoff` (module docstring).
    """
    if cases is None:
        cases = battery(a.rve.dimension)
    F = np.stack([f for _, f in cases])
    ra = a.evaluate(F, tangent=True)
    rb = b.evaluate(F, tangent=True)
    rows = []
    lammps = "lammps" in (a.name, b.name)
    for m, (label, f) in enumerate(cases):
        bound_W, bound_P = lammps_roundoff(a, f) if lammps else (0.0, 0.0)
        rows.append(
            CrosscheckRow(
                label=label,
                F=f,
                contacts_a=int(ra.contacts[m]),
                contacts_b=int(rb.contacts[m]),
                energy=relative_deviation(ra.energy[m], rb.energy[m]),
                first_piola=relative_deviation(ra.first_piola[m], rb.first_piola[m]),
                tangent=relative_deviation(ra.tangent[m], rb.tangent[m]),
                energy_bound=_relative_bound(bound_W, ra.energy[m], rb.energy[m]),
                first_piola_bound=_relative_bound(bound_P, ra.first_piola[m], rb.first_piola[m]),
            )
        )
    return rows


def format_table(
    rows: list[CrosscheckRow], names=("native", "lammps"), extra: dict | None = None
) -> str:
    """A plain-text table of the rows; ``extra`` adds one named column (label -> value)."""
    head = (
        f"{'case':<32} {'contacts':>13} {'dev W':>9} {'dev P':>9} {'dev A':>9} "
        f"{'bound W':>9} {'bound P':>9}"
    )
    if extra:
        head += f" {extra['title']:>12}"
    lines = [f"engines: {names[0]} vs {names[1]}; contacts as {names[0]}/{names[1]}", head]
    for r in rows:
        line = (
            f"{r.label:<32} {f'{r.contacts_a}/{r.contacts_b}':>13} {r.energy:9.1e} "
            f"{r.first_piola:9.1e} {r.tangent:9.1e} {r.energy_bound:9.1e} "
            f"{r.first_piola_bound:9.1e}"
        )
        if extra:
            line += f" {extra['values'][r.label]:12.1e}"
        lines.append(line)
    worst = max(r.worst() for r in rows)
    lines.append(f"max relative deviation beyond the round-off bound: {worst:.2e}")
    return "\n".join(lines)
