"""The micro engine interface shared by the native kernel and LAMMPS.

An engine wraps one RVE.  ``evaluate`` takes a batch of deformation
gradients and returns the homogenised response (docs/theory.md (8)-(10));
``contacts`` returns per-contact data for one F, for plots.  Nothing else
is required of an engine, so the macro solver and the workflows work with
any of them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from coupler.errors import InadmissibleState
from coupler.micro.contact.record import ContactSet
from coupler.rve import RVE
from coupler.tensors import as_deformation_batch


@dataclass(frozen=True)
class MicroResponse:
    """Homogenised response for a batch of M deformation gradients.

    Attributes
    ----------
    energy : ndarray (M,)
        Energy density W (docs/theory.md (8)) [J/m^3 = Pa; 2D: per unit thickness, (J/m)/m^2].
    first_piola : ndarray (M, d, d)
        First Piola stress ``P[m, i, J]`` (docs/theory.md (9)) [Pa; 2D: (N/m)/m].
    tangent : ndarray (M, d, d, d, d) or None
        ``A[m, i, J, k, L] = dP_iJ/dF_kL`` (docs/theory.md (10)) [Pa]; None unless asked.
    contacts : ndarray (M,) int
        Number of contacts (overlap >= 0, docs/theory.md (4)).
    """

    energy: np.ndarray
    first_piola: np.ndarray
    tangent: np.ndarray | None
    contacts: np.ndarray


@runtime_checkable
class MicroEngine(Protocol):
    """What every micro engine provides."""

    name: str
    rve: RVE

    def evaluate(self, F, *, tangent: bool = True) -> MicroResponse:
        """Response for F of shape (d, d) or (M, d, d); tangent only when asked."""
        ...

    def contacts(self, F) -> ContactSet:
        """Per-contact data for one F of shape (d, d)."""
        ...

    def close(self) -> None:
        """Release resources (LAMMPS instance, ...); idempotent."""
        ...


#: the largest extent of the current cell ``F H`` an engine evaluates, as the d-th root of
#: 1e300 [m]: 1e150 m in 2D, 1e100 m in 3D; squared lengths (the contact test, k-d trees,
#: LAMMPS's pair distances) and the box volume stay finite in double precision; its
#: volume is at least 1e-300 m^d (1e-160 I gave a zero det of the deformed cell)
MAX_EXTENT_POWER = 300.0
#: the largest componentwise condition number ``|| |F| |F^-1| ||_inf`` (2 gamma + 1 for a
#: simple shear by gamma, 1 for any diagonal F) an engine evaluates: both engines form the
#: current branches ``l = F L`` of reference branches up to ``(r_i + r_j) / sigma_min(F)``
#: long, whose round-off is about eps_mach times it times r_i + r_j (2e-8 of the radius
#: sum at the limit; a shear by 1e18 left no digit of the overlaps)
MAX_CONDITION = 1e8


def deformation_batch(F, rve: RVE) -> np.ndarray:
    """F as a validated (M, d, d) batch for an engine of ``rve``: the checks of
    :func:`coupler.tensors.as_deformation_batch` (shape, finite, det F > 0), then the
    engines' common limits of F, each a one-line :class:`~coupler.errors.InadmissibleState`:
    det F finite, the current cell within ``10**(MAX_EXTENT_POWER / d)`` m and of a volume
    of at least ``10**-MAX_EXTENT_POWER`` m^d, and the condition number within
    ``MAX_CONDITION``."""
    d = rve.dimension
    F = as_deformation_batch(F, d)
    with np.errstate(over="ignore", invalid="ignore"):
        extent, J, condition = _size_and_condition(F, rve.cell)
    limit = 10.0 ** (MAX_EXTENT_POWER / d)
    bad = ~((extent <= limit) & np.isfinite(J))
    if np.any(bad):
        m = int(np.argmax(bad))
        raise InadmissibleState(
            f"F[{m}] is too large to evaluate: the deformed cell F H spans {extent[m]:.3g} m "
            f"and det F = {J[m]:.3g} (limits: {limit:.0e} m in {d}D and a finite det F, "
            "beyond which squared lengths and volumes overflow double precision)"
        )
    smallest = 10.0**-MAX_EXTENT_POWER
    volume = np.abs(J) * rve.volume
    bad = ~(volume >= smallest)
    if np.any(bad):
        m = int(np.argmax(bad))
        raise InadmissibleState(
            f"F[{m}] is too small to evaluate: the deformed cell F H has a volume of "
            f"{volume[m]:.3g} m^{d} (det F = {J[m]:.3g}; limit {smallest:.0e} m^{d}, below "
            "which squared lengths and volumes underflow double precision)"
        )
    bad = ~(condition <= MAX_CONDITION)
    if np.any(bad):
        m = int(np.argmax(bad))
        raise InadmissibleState(
            f"F[{m}] is too ill-conditioned to evaluate: its condition number (largest row "
            f"sum of abs(F) abs(F^-1)) is {condition[m]:.3g} (limit {MAX_CONDITION:.0e}; "
            f"2 gamma + 1 for a shear by gamma): the current branch vectors l = F L would "
            f"carry a round-off of about {condition[m] * np.finfo(float).eps:.1g} of the "
            "contact distance"
        )
    return F


def _size_and_condition(F: np.ndarray, H: np.ndarray):
    """Per F: the bounding-box extent of F H [m], det F and || |F| |F^-1| ||_inf.

    In 2D written out (a few us for a batch of 1520, on the engines' hot path):
    with F = [[a, b], [c, d]], ``|F| |F^-1|`` has the row sums
    ``(|ad| + |bc| + 2 |ab|) / |J|`` and ``(|ad| + |bc| + 2 |cd|) / |J|``.
    """
    if F.shape[1] != 2:
        C = F @ H
        condition = np.sum(np.abs(F) @ np.abs(np.linalg.inv(F)), axis=2)
        return np.abs(C).sum(axis=2).max(axis=1), np.linalg.det(F), condition.max(axis=1)
    a, b, c, d = F[:, 0, 0], F[:, 0, 1], F[:, 1, 0], F[:, 1, 1]
    extent = np.maximum(
        np.abs(a * H[0, 0] + b * H[1, 0]) + np.abs(a * H[0, 1] + b * H[1, 1]),
        np.abs(c * H[0, 0] + d * H[1, 0]) + np.abs(c * H[0, 1] + d * H[1, 1]),
    )
    ad, bc = np.abs(a * d), np.abs(b * c)
    J = a * d - b * c
    condition = (ad + bc + 2.0 * np.maximum(np.abs(a * b), np.abs(c * d))) / np.abs(J)
    return extent, J, condition
