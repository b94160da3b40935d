"""The sweep file (TOML): a grid over a scene's keys; reading, checks, grid expansion.

Layout (every key but ``sweep.scene`` and ``[grid]`` optional)::

    [sweep]
    scene = "slope"          # the scene kind (workflows.sweep.scenes.ADAPTERS)
    base = "my_slope.toml"   # the scene file the grid starts from (default: the shipped one)
    sets = "paper"           # where rve.size / rve.seed files live: "paper" (OUT/sets, built
                             # by --prepare) or a folder of n<N>_<k>.h5 files
    outputs = "all"          # per task: "all" the scene's usual outputs, "results" its record
    replicate = "rve.seed"   # the axis averaged over (default: rve.seed when in the grid)

    [set]                    # scene keys fixed for every task
    solver.engine = "native"

    [grid]                   # one task per combination, in this order (last varies fastest)
    rve.size = [70, 350, 700]
    rve.seed = [0, 1, 2, 3, 4]
    loading.footing_steps = [5, 10, 20]
    mesh.refine = [1, 2]

    [reference]              # the reference value of an axis (default: the largest number)
    [recommend]              # output = relative error(s) wanted (default: the scene's,
                             # the slope's settlement = 0.01)

Keys are the scene file's dotted keys (``loading.footing_steps``; quoted or not), the
scene's derived keys (the slope's ``mesh.refine``) and ``rve.size`` / ``rve.seed``:
the RVE ``n<size>_<seed>.h5`` of the sets folder, i.e. RVE number ``seed`` of the set of
``size`` discs (generator seed 1000 size + seed, ``rve_gen.sets``).  Every error is one
line naming the file and the key (:class:`~coupler.errors.InputError`).
"""

from __future__ import annotations

import itertools
import json
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from coupler.errors import InputError
from workflows.studies.tasks import Task
from workflows.sweep.scenes import OUTPUT_MODES, adapter

RVE_KEYS = ("rve.size", "rve.seed")
SECTIONS = ("sweep", "set", "grid", "reference", "recommend")
SWEEP_KEYS = ("scene", "base", "sets", "outputs", "replicate", "description")
MAX_TASKS = 100_000
"""Largest grid accepted: a sweep is run as a job array, and beyond this a typo is likelier."""
SHIPPED = Path(__file__).parent
"""Shipped sweep files (``twoscale sweep paper_rves`` finds ``paper_rves.toml`` here)."""


@dataclass(frozen=True)
class Sweep:
    """A checked sweep file.

    Attributes
    ----------
    source : str
        The file it was read from.
    scene : str
        Scene kind (an adapter name).
    base : Path
        The scene file the overrides apply to (absolute).
    sets : str
        ``"paper"`` or an absolute folder of RVE files; ``""`` without RVE keys.
    outputs : str
        ``"all"`` or ``"results"`` (workflows.sweep.scenes.OUTPUT_MODES).
    fixed : dict
        ``[set]``: dotted key -> value, for every task.
    grid : dict
        Axis (dotted key) -> list of values, in file order.
    replicate : str or None
        The axis whose tasks are replicates of one configuration (statistics over it).
    reference : dict
        Every other axis -> its reference value.
    recommend : dict
        Output name -> the relative errors wanted (fractions), one recommendation each.
    description : str
    """

    source: str
    scene: str
    base: Path
    sets: str
    outputs: str
    fixed: dict
    grid: dict
    replicate: str | None
    reference: dict
    recommend: dict
    description: str = ""

    @property
    def config_axes(self) -> list[str]:
        """The grid axes that tell configurations apart (all but ``replicate``)."""
        return [a for a in self.grid if a != self.replicate]

    def frozen(self) -> dict:
        """What ``tasks.json`` keeps of the sweep: a prepared folder runs only this sweep."""
        return {
            "kind": "sweep",
            "scene": self.scene,
            # the scene's own file as "": the same sweep wherever the package is installed
            "base": "" if self.base == adapter(self.scene).default_file() else str(self.base),
            "sets": self.sets,
            "outputs": self.outputs,
            "set": self.fixed,
            "grid": self.grid,
            "replicate": self.replicate,
            "reference": self.reference,
            "recommend": self.recommend,
            "description": self.description,
        }

    def points(self) -> list[dict]:
        """Every grid point (axis -> value), the last axis varying fastest."""
        axes = list(self.grid)
        return [
            dict(zip(axes, combo, strict=True)) for combo in itertools.product(*self.grid.values())
        ]

    def tasks(self) -> list[Task]:
        """One task per grid point: key (file-safe, unique) and params
        ``{"axes": point, "values": [set] + point}``."""
        points = self.points()
        keys = task_keys(points)
        return [
            Task(k, {"axes": p, "values": {**self.fixed, **p}})
            for k, p in zip(keys, points, strict=True)
        ]


def from_frozen(study: dict, source: str = "tasks.json") -> Sweep:
    """The :class:`Sweep` a ``tasks.json`` froze (:meth:`Sweep.frozen`)."""
    return Sweep(
        source=source,
        scene=study["scene"],
        base=Path(study["base"]) if study["base"] else adapter(study["scene"]).default_file(),
        sets=study["sets"],
        outputs=study["outputs"],
        fixed=study["set"],
        grid=study["grid"],
        replicate=study["replicate"],
        reference=study["reference"],
        recommend=study["recommend"],
        description=study.get("description", ""),
    )


# ------------------------------------------------------------------ reading


def resolve_sweep_file(name: str | Path) -> Path:
    """A sweep file path, or the name of a shipped one (``paper_rves``)."""
    path = Path(name)
    if path.is_file():
        return path
    shipped = SHIPPED / (path.name if path.suffix == ".toml" else f"{path.name}.toml")
    if str(path) == path.name and shipped.is_file():
        return shipped
    if path.is_dir():
        raise InputError(f"sweep {name}: is a folder, not a sweep file")
    known = ", ".join(sorted(p.stem for p in SHIPPED.glob("*.toml")))
    raise InputError(f"sweep {name}: no such file (shipped sweeps: {known})")


def load_sweep(name: str | Path) -> Sweep:
    """Read and check a sweep file (or a shipped sweep's name)."""
    path = resolve_sweep_file(name)
    src = f"sweep {name}"
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8-sig"))
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{src}: unreadable ({exc.__class__.__name__})") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{src}: not valid TOML ({exc})") from None
    for section, table in raw.items():
        if section not in SECTIONS:
            raise InputError(f"{src}: unknown section [{section}] (known: {', '.join(SECTIONS)})")
        if not isinstance(table, dict):
            raise InputError(f"{src}: {section} must be a table [{section}]")
    head = raw.get("sweep", {})
    for key in head:
        if key not in SWEEP_KEYS:
            raise InputError(f"{src}: unknown key sweep.{key} (known: {', '.join(SWEEP_KEYS)})")
    for key in SWEEP_KEYS:
        if key in head and not isinstance(head[key], str):
            raise InputError(f"{src}: sweep.{key}: must be a string, got {head[key]!r}")
    if "scene" not in head:
        raise InputError(f'{src}: sweep.scene is missing (e.g. scene = "slope")')
    try:
        scene = adapter(head["scene"])
    except InputError as exc:
        raise InputError(f"{src}: sweep.scene: {exc}") from None
    here = path.resolve().parent
    base = _base_file(head, scene, here, src)
    fixed = _flat(raw.get("set", {}), "set", src)
    grid = _grid(raw.get("grid"), src)
    known = set(scene.keys()) | set(RVE_KEYS)
    for where, table in (("set", fixed), ("grid", grid)):
        for key in table:
            if key not in known:
                raise InputError(f"{src}: [{where}] {_unknown_key(key, known, scene.name)}")
    both = sorted(set(fixed) & set(grid))
    if both:
        raise InputError(f"{src}: {both[0]} is both in [set] and in [grid]; keep one")
    values = {**fixed, **grid}
    sets = _rve_keys(head, values, fixed, grid, here, src, scene.rve_key)
    outputs = head.get("outputs", "all")
    if outputs not in OUTPUT_MODES:
        raise InputError(
            f"{src}: sweep.outputs: must be one of {', '.join(OUTPUT_MODES)}, got {outputs!r}"
        )
    replicate = _replicate(head, grid, src)
    n = math.prod(len(v) for v in grid.values())
    if n > MAX_TASKS:
        raise InputError(f"{src}: [grid] has {n} tasks, more than the {MAX_TASKS} allowed")
    config = [a for a in grid if a != replicate]
    reference = _reference(_flat(raw.get("reference", {}), "reference", src), grid, config, src)
    recommend = _recommend(raw.get("recommend"), scene, src)
    sweep = Sweep(
        source=str(path),
        scene=scene.name,
        base=base,
        sets=sets,
        outputs=outputs,
        fixed=fixed,
        grid=grid,
        replicate=replicate,
        reference=reference,
        recommend=recommend,
        description=head.get("description", ""),
    )
    try:
        task_keys(sweep.points())
    except InputError as exc:
        raise InputError(f"{src}: {exc}") from None
    return sweep


def _base_file(head: dict, scene, here: Path, src: str) -> Path:
    if "base" not in head:
        return scene.default_file()
    base = Path(head["base"])
    base = base if base.is_absolute() else here / base
    if not base.is_file():
        raise InputError(f"{src}: sweep.base: no such scene file {base}")
    return base.resolve()


def _flat(table: dict, where: str, src: str, prefix: str = "") -> dict:
    """``{"loading": {"footing_steps": 5}}`` and ``{"loading.footing_steps": 5}`` alike."""
    out = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flat(value, where, src, f"{name}."))
        else:
            out[name] = value
    return out


def _grid(table, src: str) -> dict:
    if not table:
        raise InputError(f"{src}: [grid] is missing or empty: name at least one key to vary")
    grid = _flat(table, "grid", src)
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise InputError(
                f"{src}: [grid] {key}: must be a non-empty list of values, got {values!r}"
            )
        seen = set()
        for v in values:
            token = json.dumps(v, sort_keys=True)
            if token in seen:
                raise InputError(f"{src}: [grid] {key}: value {v!r} is listed twice")
            seen.add(token)
    return grid


def _unknown_key(key: str, known: set, scene: str) -> str:
    section = key.split(".")[0]
    same = sorted(k for k in known if k.split(".")[0] == section)
    if same:
        return f"unknown key {key} (the {scene}'s {section}.* keys: {', '.join(same)})"
    sections = sorted({k.split(".")[0] for k in known})
    return f"unknown key {key} (known sections: {', '.join(sections)})"


def _integer(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _rve_keys(head, values, fixed, grid, here: Path, src: str, rve_key: str) -> str:
    """Check rve.size / rve.seed; the sets folder ("paper" or absolute) or ""."""
    present = [k for k in RVE_KEYS if k in values]
    if not present:
        if "sets" in head:
            raise InputError(f"{src}: sweep.sets is given but no rve.size / rve.seed uses it")
        return ""
    if len(present) == 1:
        missing = next(k for k in RVE_KEYS if k not in values)
        raise InputError(f"{src}: {present[0]} needs {missing} too (in [set] or [grid])")
    if rve_key in values:
        raise InputError(f"{src}: {rve_key} and rve.size / rve.seed both name the RVE; keep one")
    for key, lowest in (("rve.size", 2), ("rve.seed", 0)):
        vals = grid.get(key, [fixed.get(key)])
        for v in vals:
            if not _integer(v) or v < lowest:
                raise InputError(f"{src}: {key}: must be an integer >= {lowest}, got {v!r}")
    sets = head.get("sets", "paper")
    if sets == "paper":
        return sets
    folder = Path(sets) if Path(sets).is_absolute() else here / sets
    if not folder.is_dir():
        raise InputError(f'{src}: sweep.sets: no such folder {folder} (or "paper")')
    return str(folder.resolve())


def _replicate(head: dict, grid: dict, src: str) -> str | None:
    if "replicate" in head:
        if head["replicate"] not in grid:
            raise InputError(
                f"{src}: sweep.replicate: {head['replicate']!r} is not a [grid] key "
                f"({', '.join(grid)})"
            )
        return head["replicate"]
    return "rve.seed" if "rve.seed" in grid else None


def _numeric(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _reference(given: dict, grid: dict, config: list, src: str) -> dict:
    """Every configuration axis -> its reference value (given, or the largest number)."""
    for key in given:
        if key not in config:
            raise InputError(
                f"{src}: [reference] {key}: not a [grid] key that tells configurations apart "
                f"({', '.join(config) or 'none'})"
            )
    ref = {}
    for axis in config:
        values = grid[axis]
        if axis in given:
            if given[axis] not in values:
                raise InputError(
                    f"{src}: [reference] {axis} = {given[axis]!r} is not one of its [grid] values"
                )
            ref[axis] = given[axis]
        elif all(_numeric(v) for v in values):
            ref[axis] = max(values)
        elif len(values) == 1:
            ref[axis] = values[0]
        else:
            raise InputError(
                f"{src}: [grid] {axis} has values without an order; name its reference "
                f"value in [reference]"
            )
    return ref


def _recommend(table, scene, src: str) -> dict:
    if table is None:
        return {k: list(v) for k, v in scene.default_recommend.items()}
    names = [o.name for o in scene.outputs]
    out = {}
    for key, v in table.items():
        if key not in names:
            raise InputError(
                f"{src}: [recommend] unknown output {key!r} "
                f"(the {scene.name}'s: {', '.join(names)})"
            )
        targets = v if isinstance(v, list) and v else [v]
        for t in targets:
            if not _numeric(t) or not 0 < t < float("inf"):
                raise InputError(
                    f"{src}: [recommend] {key}: must be a relative error > 0 (0.01 = 1 %) or a "
                    f"list of them, got {v!r}"
                )
        out[key] = [float(t) for t in targets]
    return out


# -------------------------------------------------------------- task names

_SAFE = re.compile(r"[^A-Za-z0-9.+-]+")


def _value_text(v) -> str:
    if isinstance(v, list):
        return "x".join(_value_text(x) for x in v)
    return _SAFE.sub("_", str(v)).strip("_") or "_"


def _key_of(point: dict, full: bool) -> str:
    parts = []
    if "rve.size" in point and "rve.seed" in point:
        parts.append(f"n{point['rve.size']}_{point['rve.seed']}")
    for axis, v in point.items():
        if axis in RVE_KEYS and "rve.size" in point and "rve.seed" in point:
            continue
        name = axis.replace(".", "-") if full else axis.split(".")[-1]
        parts.append(f"{name}{_value_text(v)}")
    return "__".join(parts)


def task_keys(points: list[dict]) -> list[str]:
    """File-safe, unique names of the grid points (``n70_0__footing_steps5__refine1``):
    the short names of the axes, or their dotted names where the short ones collide."""
    for full in (False, True):
        keys = [_key_of(p, full) for p in points]
        if len(set(keys)) == len(keys):
            return keys
    raise InputError("[grid] values give two tasks the same name; make the values distinct")
