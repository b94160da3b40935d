"""What the generic run loop needs of a scene besides its macro problem.

Every scene type turns its file into a :class:`RunSettings` (the slope:
``Scene.settings``, workflows/scenes/slope/scene.py); a problem built in Python
(docs/scenes.md) makes one directly.  Checkpoints compare ``data`` and the RVE
with those of a restarted run.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from coupler.macro.newton import NewtonSettings


@dataclass(frozen=True)
class RunSettings:
    """The engine, solver and output settings of a run.

    Attributes
    ----------
    kind : str
        The scene type ("slope", ...; "scene" for a problem from Python).
    rve_path : Path
        The RVE file (or "default"/"example" resolved to a path); None for a continuum
        material (``engine`` "drucker-prager", kinematics "continuum").
    kn : float
        Contact stiffness [N/m^2] that overrides the RVE file's (docs/theory.md (6)).
    engine : str
        Engine name of :mod:`coupler.micro.registry` ("native", "lammps").
    engine_options : dict
        The engine's keyword options (a scene's ``[engine]`` table: neigh_one, kernel, ...).
    kinematics : str
        "affine" or "relaxed".
    friction : dict
        The frictional sub-model's parameters (``mu``, ``kt``; a scene's ``[contact]``
        table, docs/friction.md): empty for the frictionless harmonic law.
    substeps : int
        With friction: the RVE's return mappings per macro increment (``contact.substeps``,
        docs/friction.md "Sub-steps of a macro increment"); 1: one step.
    fire_fallback : bool
        With friction: FIRE again with diagonal masses where the relaxation's FIRE does
        not converge (``contact.fire_fallback``, docs/friction.md); False: off.
    newton : NewtonSettings
    crosscheck_sample, crosscheck_seed : int
        Gauss points re-evaluated by the partner engine after each step (0: none)
        and the seed of their choice (step k draws with seed + k).
    data : dict
        The scene as loaded (written to run.json, results.h5 and checkpoints).
    source : str
        Where it came from (``"scene slope.toml"``), for messages.
    progress_factor : str or None
        The load factor reported as each step's ``load_factor`` (XDMF time); None:
        the first factor of the last stage.
    outputs : tuple of str or None
        The files to write (None: every file the scene's writers know).
    limit_load_tolerance : float or None
        When a load step fails: bisect its load factor until the bracket [converged,
        failed] is at most this wide [-] (coupler/macro/limit_load.py); None: no search.
    states : tuple of int or str
        The load steps whose committed micro states go into results.h5 besides the
        last converged one (a scene's ``[output] states``, workflows/run/state_steps.py).
    """

    kind: str
    rve_path: Path | None
    kn: float
    engine: str = "native"
    engine_options: dict = field(default_factory=dict)
    kinematics: str = "affine"
    friction: dict = field(default_factory=dict)
    substeps: int = 1
    fire_fallback: bool = False
    newton: NewtonSettings = field(default_factory=NewtonSettings)
    crosscheck_sample: int = 0
    crosscheck_seed: int = 0
    data: dict = field(default_factory=dict)
    source: str = "python"
    progress_factor: str | None = None
    outputs: tuple | None = None
    limit_load_tolerance: float | None = None
    states: tuple = ("last",)
