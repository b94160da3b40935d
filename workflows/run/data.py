"""The data contract between the generic run loop and the writers, for every scene.

The run loop (``workflows/run/runner.py``) fills a :class:`Run` with one
:class:`StepData` per converged load step; the writers
(``workflows/output/writer.py``: results.h5, XDMF, report.md, run.json, and a scene's
own figures and tables) turn it into files.  Nothing else passes between the
two, so the outputs can be built and tested on a small mesh.  A scene may
extend :class:`Run` with its own parameters (``workflows/scenes/slope/data.py``).

Units: SI throughout, plane strain per unit thickness (docs/theory.md §5): forces
[N/m], stresses [Pa = N/m^2], lengths [m].
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class StepData:
    """The converged state of one load step.

    Attributes
    ----------
    index : int
        Load step k (0 = the first; the slope's gravity step).
    load_factor : float
        The scene's progress factor at this step (the slope: the footing load
        factor; XDMF's time).  Every factor is in ``load``.
    displacement : ndarray (n, d)
        Nodal displacement u [m] (d = 2; 3D runs, docs/3d.md: d = 3).
    reactions : ndarray (n, d)
        Nodal support reactions [N/m; 3D: N]; zero at free nodes.
    external : ndarray (n, d)
        Nodal external loads [N/m; 3D: N] (body forces, tractions, and what the rigid
        bodies transmit; docs/theory.md §5).
    energy_norm : list of float
        Relative energy norm e_k per Newton iteration, e_1 = 1 (docs/theory.md §5, Table 2).
    bodies : dict of str -> tuple of 3 floats (3D: 6)
        Motion of each rigid body (u_x [m], u_y [m], rotation theta [rad],
        counter-clockwise; 3D: u_x, u_y, u_z [m], the rotation vector psi [rad]) by
        name; the slope's is "footing".
    F : ndarray (ne, 4, 2, 2)
        Deformation gradient ``F[e, g, i, J]`` at the 2x2 Gauss points (dimensionless;
        3D: (ne, 8, 3, 3) at the 2x2x2 Gauss points).
    P : ndarray (ne, 4, 2, 2)
        First Piola stress ``P[e, g, i, J]`` (docs/theory.md (9)) [Pa] (3D: (ne, 8, 3, 3)).
    contacts : ndarray (ne, 4) int
        Number of RVE contacts at each Gauss point.
    crosscheck_deviation : float or None
        Largest relative deviation of P between the two engines on the sampled
        Gauss points; None when no cross-check ran.
    cuts : int
        Number of step cuts (bisections) needed to reach this step.
    wall_time : float
        Wall time of the step [s].
    limit_state : bool
        True for the last step of a FAILED run when it is not the step's
        target but the last converged state a cut sub-increment of the failed
        step reached (``load_factor`` is then the run's limit-load estimate).
    rearranged : ndarray (ne, 4) bool or None
        Relaxed RVEs: Gauss points whose committed state jumped to another minimum
        in this step (contact set changed and energy dropped,
        ``coupler/micro/state/rearrangements.py``); None for affine runs.
    micro : dict or None
        Relaxed RVEs: the step's counts ("jumped", "contact_set_changed",
        "energy_dropped", "damped": line-search steps with alpha < 1,
        "micro_iterations_max": the largest Newton iteration count of the RVE
        relaxations of the converged evaluation); None for affine runs.
    micro_state : dict of str -> ndarray or None
        The committed micro state of every Gauss point after this step, by field
        (``fluctuation`` (ne, 4, N, d) [m], ``rattler``, ...; ragged fields as rows
        with ``<field>@counts``), on the last converged step of a relaxed run and on
        the steps its scene names (``[output] states``, workflows/run/state_steps.py).
    load : dict of str -> float
        Every load factor of the step [-].
    body_loads : dict of str -> tuple of 3 floats
        (Q_x [N/m], Q_y [N/m], M [N m/m]) each rigid body transmits to the mesh
        (its dead load, or the reaction of its prescribed motion).
    """

    index: int
    load_factor: float
    displacement: np.ndarray
    reactions: np.ndarray
    external: np.ndarray
    energy_norm: list
    bodies: dict
    F: np.ndarray
    P: np.ndarray
    contacts: np.ndarray
    crosscheck_deviation: float | None = None
    cuts: int = 0
    wall_time: float = 0.0
    limit_state: bool = False
    load: dict = field(default_factory=dict)
    body_loads: dict = field(default_factory=dict)
    rearranged: np.ndarray | None = None
    micro: dict | None = None
    micro_state: dict | None = None


@dataclass
class Run:
    """A finished run of any scene: mesh, parameters and every load step.

    Attributes
    ----------
    nodes : ndarray (n, 2)
        Reference nodal coordinates X [m].
    cells : ndarray (ne, 4) int
        Q1 connectivity, node indices counter-clockwise.
    gauss_points : ndarray (ne, 4, 2)
        Reference coordinates of the 2x2 Gauss points [m], in the order of
        ``StepData.F`` / ``P`` / ``contacts``.
    boundary : dict of str -> ndarray int
        The mesh's named node sets.
    rve_path : str
        The RVE file used as material law.
    kn : float
        Contact stiffness [N/m^2] (docs/theory.md (6)).
    engine : str
        Micro engine name ("native" or "lammps").
    kind : str
        The scene type ("slope", ...; "scene" for a problem run from Python):
        names the XDMF files and picks the scene's own writer.
    scene : dict
        The scene as loaded.
    versions : dict of str -> str
        Package versions (coupler, numpy, scikit-fem, lammps, ...).
    provenance : dict
        :func:`coupler.provenance.provenance` of the run: git commit, argv,
        date (UTC), host, versions and the RVE file ("rve": path, name, sha256).
    rve : RVE or None
        The RVE the run used (with the run's kn), embedded in ``results.h5``.
    timings : dict of str -> float
        Wall times [s]: "micro", "assembly", "solve", "output", "total".
    evaluations : dict of str -> int
        Gauss-point evaluations by the run's engine: "tangent" (with A),
        "stress" (P only: line-search trials, the initial stress).
    steps : list of StepData
        The converged load steps, in order.
    failure : dict or None
        None for a run that reached full load; else where and why it stopped
        (:func:`workflows.run.runner.failure_record`: the failed step, its target
        and the last converged load factors, the reason).
    stopped : dict or None
        None unless the run was stopped on purpose before full load (a wall limit or
        SIGTERM, workflows/run/stop.py; not a failure):
        :func:`workflows.run.runner.stop_record` (why, the last converged step, its load).
    stages : list of dict
        The schedule: ``{"name", "steps", "factors"}`` per stage.
    outputs : list of str or None
        The files the scene asked for (None: all its writers know).
    """

    nodes: np.ndarray
    cells: np.ndarray
    gauss_points: np.ndarray
    boundary: dict
    rve_path: str
    kn: float
    engine: str
    kind: str = "scene"
    scene: dict = field(default_factory=dict)
    versions: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)
    rve: object = None
    timings: dict = field(default_factory=dict)
    evaluations: dict = field(default_factory=dict)
    steps: list = field(default_factory=list)
    failure: dict | None = None
    stopped: dict | None = None
    stages: list = field(default_factory=list)
    outputs: list | None = None

    @property
    def status(self) -> str:
        """``"completed"``, ``"FAILED"`` or ``"STOPPED"`` (on purpose: a wall limit, a
        signal; resumable with ``--restart``)."""
        if self.failure is not None:
            return "FAILED"
        return "completed" if self.stopped is None else "STOPPED"

    def attributes(self) -> dict:
        """Scalar parameters written as root attributes of results.h5: name -> (value, unit)."""
        from coupler.units import stiffness_unit

        return {"kn": (float(self.kn), stiffness_unit(np.shape(self.nodes)[-1]))}

    @classmethod
    def extra_fields(cls, attrs) -> dict:
        """The constructor arguments of a subclass read back from results.h5's root
        attributes (:func:`workflows.output.results.read_results`)."""
        return {}
