"""The biaxial scene's analysis of a run: the specimen's volume averages over the Gauss
points (:func:`~workflows.scenes.specimen.specimen_average`) and the material
point along the specimen's mean axial stretch, with the lateral P_11 and the shear
P_12 held at P(I) (first Piola: the confining traction is a dead load), from a fresh
engine of the run's law.  Where the deformation is homogeneous (a mirror-symmetric
RVE, affine) both agree to round-off: the scene's patch test.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coupler.macro.kinematics import gauss_gradients
from coupler.macro.material_point import (
    BiaxialMeasures,
    MaterialPointPath,
    biaxial_measures,
    mixed_path,
)
from coupler.macro.mesh import quad_mesh
from coupler.micro import make_engine
from workflows.run.runner import settings_rve
from workflows.scenes.specimen import specimen_means


@dataclass
class BiaxialAnalysis:
    """The specimen's averages and the material point.

    Attributes
    ----------
    P0 : ndarray (2, 2)
        P(I) of the RVE [Pa].
    F_mean, P_mean, sigma_mean : ndarray (n + 1, 2, 2)
        Specimen averages: the reference state, then each converged step.
    spread : ndarray (n + 1,)
        max |F - F_mean| over the Gauss points, per step (0 = homogeneous).
    point : MaterialPointPath
        The material point along the specimen's mean axial stretch.
    """

    P0: np.ndarray
    F_mean: np.ndarray
    P_mean: np.ndarray
    sigma_mean: np.ndarray
    spread: np.ndarray
    point: MaterialPointPath

    @property
    def specimen(self) -> BiaxialMeasures:
        return biaxial_measures(self.F_mean, self.sigma_mean)

    @property
    def point_measures(self) -> BiaxialMeasures:
        return biaxial_measures(self.point.F, self.point.cauchy)

    @property
    def deviation(self) -> float:
        """max |F_mean - F_point| over the steps both reached."""
        n = min(len(self.F_mean), len(self.point.F))
        return float(np.abs(self.F_mean[:n] - self.point.F[:n]).max())

    def summary(self) -> dict:
        """What run.json and report.md say of it."""
        spec = self.specimen
        return {
            "P0": self.P0.tolist(),
            "F_spread_max": float(self.spread.max()),
            "F_point_deviation": self.deviation,
            "point_failure": self.point.failure,
            "final": {
                "axial_strain": float(spec.axial_strain[-1]),
                "q": float(spec.deviatoric_stress[-1]),
                "q_over_p": float(spec.stress_ratio[-1]),
                "volumetric_strain": float(spec.volumetric_strain[-1]),
            },
        }


def analyse(run, engine_factory) -> BiaxialAnalysis:
    """The averages of ``run``'s converged steps and the material point (module docstring);
    ``engine_factory()`` gives a fresh engine of the run's law."""
    w = gauss_gradients(quad_mesh(run.nodes, run.cells)).weight
    steps = [s for s in run.steps if not s.limit_state]
    with engine_factory() as engine:
        P0 = engine.evaluate(np.eye(2), tangent=False).first_piola[0]
    F_mean, P_mean, sigma_mean, spread = specimen_means(w, steps, P0)
    path = np.tile(np.eye(2), (len(F_mean), 1, 1))
    path[:, 1, 1] = F_mean[:, 1, 1]
    with engine_factory() as engine:  # P_11, P_12 held at the confining traction's P(I)
        point = mixed_path(engine, path, [(0, 0), (0, 1)], P0, measure="first_piola")
    return BiaxialAnalysis(P0, F_mean, P_mean, sigma_mean, spread, point)


def engine_factory(settings):
    """A fresh engine of the run's law (name, kinematics, options of ``settings``)."""
    rve = settings_rve(settings)
    kwargs = dict(settings.engine_options)
    if settings.kinematics != "affine":
        kwargs["kinematics"] = settings.kinematics
    return lambda: make_engine(settings.engine, rve, **kwargs)
