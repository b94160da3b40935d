"""The load cases of the RVE study (docs/study.md, Figs. 4-5): one-parameter F paths.

Shared by :mod:`workflows.studies.study` (runs them) and
:mod:`workflows.studies.study_plots` (draws them).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coupler.errors import InputError


@dataclass(frozen=True)
class LoadCase:
    """A one-parameter load path: ``F = I`` with ``F[i, J]`` running from ``start`` to ``end``.

    Attributes
    ----------
    name : str
    title : str
        Panel title.
    component : (int, int)
        The driven component (i, J), 0-based.
    start, end : float
        Values of ``F[i, J]`` at increment 0 and at the last increment [-].
    """

    name: str
    title: str
    component: tuple[int, int]
    start: float
    end: float

    @property
    def symbol(self) -> str:
        """``F11``, ``F12``, ... (1-based, as in the paper)."""
        i, J = self.component
        return f"F{i + 1}{J + 1}"

    def path(self, n_increments: int) -> tuple[np.ndarray, np.ndarray]:
        """Load parameter values (n+1,) and deformation gradients (n+1, 2, 2)."""
        if n_increments < 1:
            raise InputError(f"increments must be >= 1, got {n_increments}")
        values = np.linspace(self.start, self.end, n_increments + 1)
        F = np.repeat(np.eye(2)[None], n_increments + 1, axis=0)
        F[:, self.component[0], self.component[1]] = values
        return values, F


LOAD_CASES = {
    c.name: c
    for c in (
        LoadCase("compression_11", "uniaxial compression in 11", (0, 0), 1.0, 0.80),
        LoadCase("compression_22", "uniaxial compression in 22", (1, 1), 1.0, 0.80),
        LoadCase("shear_12", "simple shear in 12", (0, 1), 0.0, 0.20),
        LoadCase("shear_21", "simple shear in 21", (1, 0), 0.0, 0.20),
    )
}
FIGURES = {
    "fig4_compression": ("compression_11", "compression_22"),
    "fig5_shear": ("shear_12", "shear_21"),
}
