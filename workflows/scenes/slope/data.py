"""The slope's run record: the generic :class:`~workflows.run.data.Run` with the
footing, density and gravity its figures and report need."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coupler.units import KG_PER_M3, M_PER_S2, METRE, NEWTON_PER_METRE
from workflows.run.data import Run, StepData

__all__ = ["SlopeRun", "StepData"]


@dataclass
class SlopeRun(Run):
    """A slope run (docs/theory.md §6).

    Attributes (beyond :class:`~workflows.run.data.Run`)
    ----------
    footing : dict
        "x0", "x1": footing extent [m]; "load_x": abscissa of the load [m];
        "force": vertical force at full load [N/m] (negative = downwards);
        "centre": (2,) reference centre of the footing (rotation pole) [m].
    rho : float
        Mass density rho_0 [kg/m^3].
    gravity : float
        Gravitational acceleration g [m/s^2] (acting in -y).

    ``boundary`` holds "bottom" (fixed), "left", "right" (vertical rollers),
    "footing" (rigid strip), "surface" (the free top surface).
    """

    kind: str = "slope"
    footing: dict = field(default_factory=dict)
    rho: float = 0.0
    gravity: float = 0.0

    def attributes(self) -> dict:
        out = super().attributes()
        out["rho"] = (float(self.rho), KG_PER_M3)
        out["gravity"] = (float(self.gravity), M_PER_S2)
        for key, value in self.footing.items():
            unit = NEWTON_PER_METRE if key == "force" else METRE
            out[f"footing_{key}"] = (np.asarray(value, dtype=float), unit)
        return out

    @classmethod
    def extra_fields(cls, attrs) -> dict:
        footing = {k[len("footing_") :]: attrs[k] for k in attrs if k.startswith("footing_")}
        footing = {k: (float(v) if np.ndim(v) == 0 else np.asarray(v)) for k, v in footing.items()}
        return {"footing": footing, "rho": float(attrs["rho"]), "gravity": float(attrs["gravity"])}
