"""The slope scene file (TOML, ``workflows/scenes/slope/slope.toml``): loading and validation.

An optional ``scene = "slope"`` key names the scene type (``twoscale run FILE``).
The ``[engine]`` table passes options to the engine (those of its entry in
:mod:`coupler.micro.registry`: ``neigh_one`` for LAMMPS, ``kernel`` for the
native engine, ...) and may name it (``name``, the same as ``solver.engine``).
The RVE kinematics is ``solver.kinematics`` ("affine", the default, or "relaxed"), the
key of every scene type; ``engine.kinematics``, its name before, is still read (in a
file and in overrides) as ``solver.kinematics``.  The optional
``solver.limit_load_tolerance`` (absent: 0, no search) asks for a limit-load search by
bisection when a load step fails (coupler/macro/limit_load.py).

Every section and key is optional (the defaults are those of
``workflows/scenes/slope/slope.toml``, i.e. docs/theory.md §6); unknown sections or keys, wrong
types and out-of-range values are one-line :class:`InputError` s that name
the key, e.g. ``scene slope.toml: footing.x1: must be a number, got 'a'``.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path

from coupler.errors import InputError
from coupler.macro.newton import NewtonSettings
from coupler.micro import ENGINES, registry
from coupler.rve import load_rve, resolve_rve
from coupler.rve_model import check_kn
from workflows.run import state_steps
from workflows.run.scene_file import (
    check_size,
    contact_fire_fallback,
    contact_settings,
    contact_substeps,
    limit_load_tolerance,
    merge_tables,
    override_tables,
    read_toml,
    rearrangement_settings,
)
from workflows.run.settings import RunSettings
from workflows.scenes.slope.mesh import SlopeDivisions, SlopeGeometry, check_geometry
from workflows.scenes.slope.problem import slope_stages

DEFAULT_SCENE = Path(__file__).with_name("slope.toml")

MAX_LENGTH = 1.0e6
"""Largest geometry or footing coordinate accepted, in m (the paper's slope is 75 m
wide).  Far beyond it, areas and Jacobians overflow or lose every digit (a width of
1e308 m gave a page of RuntimeWarnings and a non-finite residual); a larger value
is most likely a typo."""

_NUMBER, _INT, _STR, _BOOL = "number", "integer", "string", "boolean"
SCHEMA = {
    "geometry": {
        k: _NUMBER for k in ("width", "foundation_depth", "crest_height", "crest_x", "toe_x")
    },
    "mesh": {
        "crest": "crest",
        "embankment_rows": _INT,
        "foundation_rows": _INT,
        "toe_columns": _INT,
    },
    "material": {"rve": _STR, "kn": _NUMBER, "rho": _NUMBER, "gravity": _NUMBER},
    "footing": {"x0": _NUMBER, "x1": _NUMBER, "load_x": _NUMBER, "force": _NUMBER},
    "loading": {"footing_steps": _INT},
    "solver": {
        "engine": _STR,
        "tolerance": _NUMBER,
        "max_iterations": _INT,
        "max_cuts": _INT,
        "kinematics": _STR,
        "limit_load_tolerance": _NUMBER,  # optional: absent from DEFAULTS (no search)
        "rearrangements": _STR,  # optional: "off" (default) or "commit"
        "max_commits": _INT,  # optional: forced commits per attempt (default 20)
    },
    "crosscheck": {"sample": _INT, "seed": _INT},
    "engine": {"name": _STR, "kinematics": _STR},  # old names; and the engine's options
    "contact": {
        "mu": _NUMBER,
        "kt": _NUMBER,
        "substeps": _INT,
        "kr": _NUMBER,
        "mur": _NUMBER,
        "fire_fallback": _BOOL,
    },
    "output": {"states": "steps"},
}
OPEN_SECTIONS = ("engine",)
"""Sections that take keys beyond the schema's (the engine's options, checked by the
engine registry once the engine is known)."""
DEFAULTS = {
    "geometry": {
        "width": 75.0,
        "foundation_depth": 10.0,
        "crest_height": 30.0,
        "crest_x": 35.0,
        "toe_x": 55.0,
    },
    "mesh": {
        "crest": [3, 10, 5, 4],
        "embankment_rows": 10,
        "foundation_rows": 5,
        "toe_columns": 10,
    },
    "material": {"rve": "default", "kn": 2.8e7, "rho": 2.5e3, "gravity": 9.81},
    "footing": {"x0": 5.0, "x1": 28.25, "load_x": 20.5, "force": -4.0e7},
    "loading": {"footing_steps": 20},
    "solver": {
        "engine": "lammps",
        "tolerance": 1e-20,
        "max_iterations": 20,
        "max_cuts": 8,
        "kinematics": "affine",
    },
    "crosscheck": {"sample": 8, "seed": 2026},
    "engine": {},
    "output": {"states": list(state_steps.DEFAULT)},
}


@dataclass(frozen=True)
class Scene:
    """A validated slope scene; ``data`` is the full dict (defaults filled in)."""

    source: str
    data: dict
    geometry: SlopeGeometry
    divisions: SlopeDivisions
    rve_path: Path
    newton: NewtonSettings

    kind = "slope"

    def __getitem__(self, key: str):
        """``scene["footing.force"]``: a value by its dotted key."""
        section, name = key.split(".")
        return self.data[section][name]

    @property
    def engine_options(self) -> dict:
        """The ``[engine]`` table's options for the engine (name and kinematics left out)."""
        return {k: v for k, v in self.data["engine"].items() if k not in ("name", "kinematics")}

    @property
    def settings(self) -> RunSettings:
        """What the generic run loop needs (workflows/run/settings.py)."""
        return RunSettings(
            kind=self.kind,
            rve_path=self.rve_path,
            kn=float(self["material.kn"]),
            engine=self["solver.engine"],
            engine_options=self.engine_options,
            kinematics=self["solver.kinematics"],
            friction=self.friction,
            substeps=contact_substeps(self.data),
            fire_fallback=contact_fire_fallback(self.data),
            newton=self.newton,
            crosscheck_sample=int(self["crosscheck.sample"]),
            crosscheck_seed=int(self["crosscheck.seed"]),
            data=self.data,
            source=self.source,
            progress_factor="footing",
            limit_load_tolerance=self.limit_load_tolerance,
            states=tuple(self["output.states"]),
        )

    @property
    def friction(self) -> dict:
        """The frictional sub-model's parameters of the optional ``[contact]`` table
        (``workflows.run.scene_file.contact_settings``; empty: frictionless)."""
        return contact_settings(
            self.data, self.source, float(self["material.kn"]), self["solver.kinematics"]
        )

    @property
    def limit_load_tolerance(self) -> float | None:
        """``solver.limit_load_tolerance`` when a search is asked for (> 0), else None."""
        return limit_load_tolerance(self.data, self.source)


def load_scene(path: str | Path | None = None, overrides: dict | None = None) -> Scene:
    """Read and validate a scene file (default: ``workflows/scenes/slope/slope.toml``).

    ``overrides`` maps dotted keys ("solver.engine", "loading.footing_steps")
    to values applied before validation (the CLI options).
    """
    path = Path(path) if path is not None else DEFAULT_SCENE
    src = f"scene {path}"
    data = _merge(read_toml(path, src), src)
    renamed = {OLD_NAMES.get(k, k): v for k, v in (overrides or {}).items()}
    tables = override_tables(renamed, src)  # the file's checks (workflows/run/scene_file.py)
    merge_tables(data, tables, SCHEMA, f"{src}: override", OPEN_SECTIONS)
    _check_types(data, src)
    return _build(data, src)


def _merge(raw: dict, src: str) -> dict:
    data = copy.deepcopy(DEFAULTS)
    raw = dict(raw)
    kind = raw.pop("scene", "slope")
    if kind != "slope":
        raise InputError(f"{src}: scene = {kind!r}, but this is the slope's file reader")
    for old, new in OLD_NAMES.items():  # engine.name, engine.kinematics: solver.*
        _rename(raw, old, new, src)
    merge_tables(data, raw, SCHEMA, src, OPEN_SECTIONS)
    return data


OLD_NAMES = {"engine.name": "solver.engine", "engine.kinematics": "solver.kinematics"}
"""Keys read under their new names: ``engine.name`` is ``solver.engine``'s other name, and
``engine.kinematics`` the slope's name of ``solver.kinematics`` before every scene type
took that one."""


def _rename(raw: dict, old: str, new: str, src: str) -> None:
    """Move the file's ``old`` key to ``new``; both given and different: one-line error."""
    (osec, oname), (nsec, nname) = old.split("."), new.split(".")
    table = raw.get(osec)
    if not isinstance(table, dict) or oname not in table:
        return
    given = (raw.get(nsec) or {}).get(nname)
    if given is not None and given != table[oname]:
        raise InputError(f"{src}: {old} {table[oname]!r} and {new} {given!r} disagree")
    raw[nsec] = {**(raw.get(nsec) or {}), nname: table[oname]}
    raw[osec] = {k: v for k, v in table.items() if k != oname}


def _check_types(data: dict, src: str) -> None:
    for section, keys in SCHEMA.items():
        for key, kind in keys.items():
            if key not in data.get(section, {}):
                continue
            v = data[section][key]
            if kind == "steps":
                state_steps.check_names(v, f"{src}: {section}.{key}")
                continue
            ok = {
                _NUMBER: isinstance(v, int | float) and not isinstance(v, bool) and _finite(v),
                _INT: isinstance(v, int) and not isinstance(v, bool),
                _STR: isinstance(v, str),
                _BOOL: isinstance(v, bool),
                "crest": isinstance(v, list)
                and len(v) == 4
                and all(isinstance(n, int) and not isinstance(n, bool) for n in v),
            }[kind]
            if not ok:
                what = "a list of four integers" if kind == "crest" else f"a {kind}"
                what += " (finite)" if kind == _NUMBER else ""
                raise InputError(f"{src}: {section}.{key}: must be {what}, got {v!r}")


def _finite(v) -> bool:
    try:
        return math.isfinite(v)
    except OverflowError:  # an integer too large for a float
        return False


def _check_sizes(data: dict, src: str) -> None:
    m = data["mesh"]
    div = SlopeDivisions(
        tuple(m["crest"]), m["embankment_rows"], m["foundation_rows"], m["toe_columns"]
    )
    steps = data["loading"]["footing_steps"]
    usual = ("the paper's mesh has 380", "the paper: 20 on 380")
    check_size(src, div.n_elements, steps + 1, "loading.footing_steps", given=steps, usual=usual)


def _check_rve(name: str, src: str, kn: float) -> Path:
    """The RVE file of the scene, read once now so that a bad one fails before any work
    (with the scene's kn, so that a LAMMPS data file needs none of its own)."""
    check_kn(kn, source=f"{src}: material.kn")
    try:
        path = resolve_rve(name)
        rve = load_rve(path, kn=kn)
    except InputError as exc:
        raise InputError(f"{src}: material.rve: {exc}") from None
    if rve.dimension != 2:
        raise InputError(
            f"{src}: material.rve: {path} is a {rve.dimension}D RVE; the slope is plane strain "
            "and needs a 2D one (discs)"
        )
    return path


def _positive(data: dict, src: str, *keys: str) -> None:
    for key in keys:
        section, name = key.split(".")
        v = data[section][name]
        if not (v > 0 and v < float("inf")):
            raise InputError(f"{src}: {key}: must be positive and finite, got {v!r}")


def _check_engine(data: dict, src: str) -> None:
    """The [engine] table against the registry: kinematics and options of the engine."""
    name, table = data["solver"]["engine"], data["engine"]
    try:
        spec = registry.lookup(name, data["solver"]["kinematics"])
        options = {k: v for k, v in table.items() if k not in ("name", "kinematics")}
        registry.check_options(spec, options, source=f"{src}: [engine]")
    except InputError as exc:
        msg = str(exc)
        raise InputError(msg if msg.startswith(src) else f"{src}: [engine]: {msg}") from None


def _build(data: dict, src: str) -> Scene:
    _positive(
        data,
        src,
        "material.kn",
        "material.rho",
        "material.gravity",
        "loading.footing_steps",
        "solver.tolerance",
        "solver.max_iterations",
        "mesh.embankment_rows",
        "mesh.foundation_rows",
        "mesh.toe_columns",
    )
    if min(data["mesh"]["crest"]) < 1:
        raise InputError(f"{src}: mesh.crest: divisions must be >= 1, got {data['mesh']['crest']}")
    _check_sizes(data, src)
    for key in ("solver.max_cuts", "crosscheck.sample"):
        section, name = key.split(".")
        if data[section][name] < 0:
            raise InputError(f"{src}: {key}: must be >= 0, got {data[section][name]}")
    if data["solver"]["engine"] not in ENGINES:
        raise InputError(
            f"{src}: solver.engine: must be one of {', '.join(ENGINES)}, "
            f"got {data['solver']['engine']!r}"
        )
    _check_engine(data, src)
    limit_load_tolerance(data, src)
    stages = slope_stages(data["loading"]["footing_steps"])
    state_steps.check_states(data, src, stages)
    g, f = data["geometry"], data["footing"]
    for section, keys in (("geometry", g), ("footing", ("x0", "x1", "load_x"))):
        for key in keys:
            if not abs(data[section][key]) <= MAX_LENGTH:
                raise InputError(
                    f"{src}: {section}.{key}: must be at most {MAX_LENGTH:g} m in size, "
                    f"got {data[section][key]!r} (the paper's slope is 75 m wide)"
                )
    geometry = SlopeGeometry(**g, footing_x0=f["x0"], footing_x1=f["x1"], load_x=f["load_x"])
    try:
        check_geometry(geometry)
    except InputError as exc:
        raise InputError(f"{src}: geometry/footing: {exc}") from None
    rve_path = _check_rve(data["material"]["rve"], src, data["material"]["kn"])
    contact_settings(data, src, data["material"]["kn"], data["solver"]["kinematics"])
    m, s = data["mesh"], data["solver"]
    divisions = SlopeDivisions(
        tuple(m["crest"]), m["embankment_rows"], m["foundation_rows"], m["toe_columns"]
    )
    newton = NewtonSettings(
        tolerance=float(s["tolerance"]),
        max_iterations=s["max_iterations"],
        max_cuts=s["max_cuts"],
        **rearrangement_settings(data, src),
    )
    return Scene(src, data, geometry, divisions, rve_path, newton)
