"""How a sweep runs a scene: one adapter per scene, over a dict of dotted-key overrides.

The sweep knows a scene only through an adapter (:class:`SceneAdapter`): the keys a
grid may vary (the scene file's dotted keys, plus derived ones such as ``mesh.refine``),
how to turn one grid point into the scene's overrides, how to check them before any
work, how to run the scene into a folder of its usual outputs, and the scalar outputs
a sweep tabulates.  ``ADAPTERS`` maps scene names to adapters: the slope
(``workflows/scenes/slope``) and the footing (``workflows/scenes/footing``).

Outputs (final converged step; SI, plane strain per unit thickness):

* slope: ``settlement`` [m] (the footing's downward displacement, ``-u_y``), ``tilt``
  [deg] (its rotation, positive counter-clockwise), ``horizontal`` [m] (its ``u_x``),
  ``peak_von_mises`` [Pa] (the largest von Mises stress over the Gauss points),
  ``limit_load`` [N/m] (a run that stopped before full load, FAILED: the last converged
  footing force, load factor x |force|, the bisection bracket's lower end when the scene
  sets ``solver.limit_load_tolerance``; NaN for a run that reached it);
* footing: ``force`` [N/m] (the footing's vertical force, positive downwards),
  ``settlement`` [m], ``tilt``, ``horizontal``, ``peak_von_mises`` as for the slope, and
  ``limit_load`` [N/m]: the largest force of the load-settlement curve where it peaks
  before the last step (or the run stopped), else NaN; ``plateau`` [N/m]: the mean
  footing force over the converged points of the second half of the prescribed
  settlement (settlement >= footing.settlement / 2; the plateau of a relaxed footing's
  saw-tooth, docs/limit_loads.md), NaN for a run that did not reach the prescribed
  settlement or runs under force control.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from coupler.errors import ConvergenceError, InputError, LammpsError
from coupler.units import METRE, NEWTON_PER_METRE, PA


@dataclass(frozen=True)
class Output:
    """A scalar output of a scene run.

    ``unit`` is the SI unit stored; ``scale``/``display`` the unit shown in
    tables and plots (value / scale in ``display``).
    """

    name: str
    label: str
    unit: str
    scale: float = 1.0
    display: str = ""


@dataclass(frozen=True)
class SceneOutcome:
    """One finished scene run: ``status`` "completed" or "FAILED" (with ``message``),
    ``values`` (output name -> SI value at the final converged step), ``solve_s``
    (the run's total wall time without writing outputs [s]) and ``gauss_points``."""

    status: str
    values: dict
    solve_s: float
    gauss_points: int
    message: str = ""


SLOPE_OUTPUTS = (
    Output("settlement", "settlement", METRE, 1e-3, "mm"),
    Output("tilt", "tilt", "deg", 1.0, "deg"),
    Output("horizontal", "horizontal motion", METRE, 1e-3, "mm"),
    Output("peak_von_mises", "peak von Mises", PA, 1e3, "kPa"),
    Output("limit_load", "limit load", NEWTON_PER_METRE, 1e6, "MN/m"),
)

OUTPUT_MODES = ("all", "results")
"""``all``: the scene's usual outputs (figures, XDMF, tables, report); ``results``: its
full record (``results.h5``) and the Newton tables only, from which ``python -m
workflows.output.writer RESULTS_H5 DIR`` redraws the rest."""


class SceneAdapter:
    """What a sweep needs of a scene; subclasses name the scene's module and outputs.

    ``mesh_keys``: the ``[mesh]`` divisions that the derived key ``mesh.refine``
    (an integer >= 1) multiplies.
    """

    name = ""
    module = ""  #: the scene's package, with ``scene.py`` (SCHEMA, DEFAULTS, load_scene)
    outputs: tuple = ()
    mesh_keys: tuple = ()
    default_recommend: dict = {}  #: output -> targets when the sweep file has no [recommend]
    derived = {"mesh.refine": "multiplies every mesh division (x2: 4x the elements)"}
    rve_key = "material.rve"

    def _scene(self):
        import importlib

        return importlib.import_module(f"{self.module}.scene")

    def default_file(self) -> Path:
        return self._scene().DEFAULT_SCENE

    def keys(self) -> tuple[str, ...]:
        """The dotted keys a sweep may set: the scene file's and the derived ones."""
        schema = self._scene().SCHEMA
        return tuple(f"{s}.{k}" for s, keys in schema.items() for k in keys) + tuple(self.derived)

    def overrides(self, base: Path, values: dict) -> dict:
        """The scene overrides of one grid point (``mesh.refine`` resolved)."""
        out = {k: v for k, v in values.items() if k not in self.derived}
        refine = values.get("mesh.refine")
        if refine is None:
            return out
        if not isinstance(refine, int) or isinstance(refine, bool) or refine < 1:
            raise InputError(f"mesh.refine: must be an integer >= 1, got {refine!r}")
        mesh = _base_mesh(base, self._scene().DEFAULTS)
        for name in self.mesh_keys:
            v = out.get(f"mesh.{name}", mesh[name])
            if isinstance(v, list):
                out[f"mesh.{name}"] = [n * refine if isinstance(n, int) else n for n in v]
            else:
                out[f"mesh.{name}"] = v * refine if isinstance(v, int) else v
        return out

    def load(self, base: Path, values: dict):
        """The scene of one grid point, checked as the scene checks (types, ranges, RVE)."""
        return self._scene().load_scene(base, self.overrides(base, values))

    def check(self, base: Path, values: dict) -> None:
        """Validate one grid point before any work."""
        self.load(base, values)

    def run(self, base: Path, values: dict, run_dir: Path, *, outputs: str = "all"):
        raise NotImplementedError


class SlopeAdapter(SceneAdapter):
    """The slope scene (``workflows/scenes/slope``, ``workflows/run/runner.py``) for sweeps.

    ``mesh.refine`` multiplies ``mesh.crest``, ``embankment_rows``, ``foundation_rows``
    and ``toe_columns`` of the base scene: x2 has four times the elements.
    """

    name = "slope"
    module = "workflows.scenes.slope"
    outputs = SLOPE_OUTPUTS
    default_recommend = {"settlement": [0.01]}
    mesh_keys = ("crest", "embankment_rows", "foundation_rows", "toe_columns")

    def run(self, base: Path, values: dict, run_dir: Path, *, outputs: str = "all") -> SceneOutcome:
        """Run the slope of one grid point; its outputs go into ``run_dir`` (replaced whole).

        A run that stops before full load is an outcome (``FAILED``, with its limit
        load), not an error: its converged steps are written as the slope writes them.
        """
        from workflows.scenes.slope.run import run_slope

        scene = self.load(base, values)
        write_now = run_dir if outputs == "all" else None
        try:
            run = run_slope(scene, out_dir=write_now, progress=_quiet)
            message = ""
        except (ConvergenceError, LammpsError) as exc:
            run = getattr(exc, "run", None)
            if run is None:
                raise
            message = str(exc)
        if outputs == "results":
            write_results_folder(run_dir, run)
        return slope_outcome(run, message)


def _base_mesh(base: Path, defaults: dict) -> dict:
    """The [mesh] table of the base scene file, the scene's defaults filled in."""
    import tomllib

    mesh = dict(defaults["mesh"])
    try:
        raw = tomllib.loads(Path(base).read_text(encoding="utf-8-sig"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"scene {base}: unreadable ({exc.__class__.__name__})") from None
    mesh.update(raw.get("mesh", {}) if isinstance(raw.get("mesh"), dict) else {})
    return mesh


def _quiet(line: str) -> None:
    """The scene's progress lines: a sweep prints one line per task instead."""


def write_results_folder(run_dir: Path, run) -> None:
    """``results.h5`` and the Newton tables of a slope run, swapped in as one folder."""
    from coupler.atomic_files import atomic_folder, write_text
    from workflows.output.results import write_results
    from workflows.scenes.slope import tables as slope_tables

    with atomic_folder(run_dir) as stage:
        write_results(stage / "results.h5", run)
        write_text(stage / "newton.csv", slope_tables.newton_csv(run))
        write_text(stage / "newton.md", slope_tables.newton_markdown(run))
        write_text(stage / "table2.md", slope_tables.table2_markdown(run))


def slope_outcome(run, message: str = "") -> SceneOutcome:
    """The sweep's outputs of a finished (or FAILED) slope run, from its last step."""
    import numpy as np

    from workflows.output.fields import von_mises_gauss
    from workflows.scenes.slope.points import footing_numbers

    st = run.steps[-1]
    foot = footing_numbers(run, st)
    limit = math.nan
    failure = run.failure or {}
    if "last_converged" in failure:
        limit = float(failure["last_converged"]["footing"]) * abs(float(run.footing["force"]))
    values = {
        "settlement": -foot["u_y"],
        "tilt": foot["tilt_deg"],
        "horizontal": foot["u_x"],
        "peak_von_mises": float(np.max(von_mises_gauss(st))),
        "limit_load": limit,
    }
    return SceneOutcome(
        status=run.status,
        values=values,
        solve_s=float(run.timings.get("total", math.nan)),
        gauss_points=int(np.asarray(run.gauss_points).reshape(-1, 2).shape[0]),
        message=message,
    )


FOOTING_OUTPUTS = (
    Output("force", "footing force", NEWTON_PER_METRE, 1e6, "MN/m"),
    Output("settlement", "settlement", METRE, 1e-3, "mm"),
    Output("tilt", "tilt", "deg", 1.0, "deg"),
    Output("horizontal", "horizontal motion", METRE, 1e-3, "mm"),
    Output("peak_von_mises", "peak von Mises", PA, 1e3, "kPa"),
    Output("limit_load", "limit load", NEWTON_PER_METRE, 1e6, "MN/m"),
    Output("plateau", "plateau force", NEWTON_PER_METRE, 1e6, "MN/m"),
)


class FootingAdapter(SceneAdapter):
    """The footing scene (``workflows/scenes/footing``) for sweeps.

    ``mesh.refine`` multiplies ``mesh.footing_columns``, ``side_columns`` and ``rows``
    (the graded mesh; a gmsh ``mesh.file`` is not refined).  A run that stops early is
    an outcome (FAILED, its converged steps written), as for the slope.
    """

    name = "footing"
    module = "workflows.scenes.footing"
    outputs = FOOTING_OUTPUTS
    default_recommend = {"force": [0.01]}
    mesh_keys = ("footing_columns", "side_columns", "rows")

    def run(self, base: Path, values: dict, run_dir: Path, *, outputs: str = "all") -> SceneOutcome:
        from coupler.errors import ConvergenceError
        from workflows.scenes.footing.run import run_footing

        # outputs "results": results.h5 (with report.md, run.json) and the curve only
        wanted = None if outputs == "all" else ("load_settlement.csv",)
        scene = self.load(base, values)
        try:
            run, curve = run_footing(scene, out_dir=run_dir, progress=_quiet, outputs=wanted)
        except ConvergenceError as exc:  # an outcome: FAILED, its converged steps written
            run, curve = exc.run, exc.curve
        displacement = scene["footing.control"] == "displacement"
        return footing_outcome(run, curve, displacement=displacement)


def _quiet(line: str) -> None:
    """Progress lines of a sweep's runs (the sweep prints its own)."""


def plateau_force(settlement, force) -> float:
    """The plateau force [N/m] of a load-settlement curve that reached its prescribed
    settlement: the mean force over the points with settlement >= half the last one
    (the reference state at 0 included in the curve, never in the mean).

    Parameters
    ----------
    settlement, force : array_like (n + 1,)
        The curve from the reference state [m], [N/m].
    """
    import numpy as np

    s, f = np.asarray(settlement, float), np.asarray(force, float)
    if len(s) < 2:
        return math.nan
    tail = (s >= 0.5 * s[-1]) & (np.arange(len(s)) > 0)
    return float(f[tail].mean())


def footing_outcome(run, curve, *, displacement: bool = True) -> SceneOutcome:
    """The sweep's outputs of a footing run (a workflows Run and its load-settlement
    curve, workflows/scenes/footing/run.py), from its last converged step;
    ``displacement``: the run was under displacement control (its plateau force is
    defined only then, and only where it reached the prescribed settlement)."""
    import numpy as np

    from coupler.tensors import cauchy_from_first_piola, von_mises

    steps = [s for s in run.steps if not s.limit_state]
    message = "" if run.failure is None else str(run.failure.get("message", ""))
    wall = float(run.timings.get("total", math.nan))
    if not steps:
        nan = math.nan
        values = {o.name: nan for o in FOOTING_OUTPUTS}
        return SceneOutcome("FAILED", values, wall, 0, message)
    last = steps[-1]
    F = np.asarray(last.F).reshape(-1, 2, 2)
    vm = von_mises(cauchy_from_first_piola(F, np.asarray(last.P).reshape(-1, 2, 2)))
    force = np.asarray(curve.force)
    peak = int(np.argmax(force))
    limit = math.nan
    if run.failure is not None or peak < len(force) - 1:
        limit = float(force[peak])
    ux, uy, theta = (float(v) for v in curve.motion[-1])
    values = {
        "force": float(force[-1]),
        "settlement": -uy,
        "tilt": math.degrees(theta),
        "horizontal": ux,
        "peak_von_mises": float(vm.max()),
        "limit_load": limit,
        "plateau": (
            plateau_force(curve.settlement, force)
            if displacement and run.failure is None
            else math.nan
        ),
    }
    status = "completed" if run.failure is None else "FAILED"
    return SceneOutcome(status, values, wall, len(F), message)


ADAPTERS = {"slope": SlopeAdapter(), "footing": FootingAdapter()}


def adapter(name: str):
    """The adapter of scene ``name``; an unknown name is an InputError naming the known."""
    try:
        return ADAPTERS[name]
    except KeyError:
        raise InputError(f"unknown scene {name!r} (known: {', '.join(sorted(ADAPTERS))})") from None
