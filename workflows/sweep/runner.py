"""A sweep on the job-array runner: freeze the tasks, run a task or a range of them.

Folder ``OUT`` of a sweep:

* ``tasks.json``: the frozen sweep (:meth:`Sweep.frozen`) and its ordered tasks;
* ``sets/``: the RVE sets, built by ``--prepare`` when the sweep uses ``sets = "paper"``;
* ``runs/<key>/``: one task's scene run, its usual outputs (written whole, atomically);
* ``tasks/<key>.h5`` + ``.run.json``: the task's outputs (0-d datasets with units),
  status and cost; written after its run folder, atomically, and meaning "done".

A task whose ``tasks/<key>.h5`` exists is skipped.  A task killed after writing its run
folder but before its result is run again; its folder is then replaced whole.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np

from coupler.errors import InputError
from workflows.studies.tasks import (
    TASK_LIST,
    Task,
    TaskResult,
    read_task_list,
    run_task,
    write_task_list,
)
from workflows.sweep.scenes import adapter
from workflows.sweep.spec import RVE_KEYS, Sweep, from_frozen

RUNS = "runs"


def sets_dir(study: dict, out) -> Path | None:
    """The folder of the sweep's RVE files: ``OUT/sets`` for "paper"; None without RVE keys."""
    if not study["sets"]:
        return None
    return Path(out) / "sets" if study["sets"] == "paper" else Path(study["sets"])


def scene_values(values: dict, sets: Path | None, rve_key: str) -> dict:
    """A task's values with ``rve.size`` / ``rve.seed`` replaced by the RVE file."""
    out = {k: v for k, v in values.items() if k not in RVE_KEYS}
    if "rve.size" in values:
        from rve_gen.sets import set_file_name

        out[rve_key] = str(sets / set_file_name(values["rve.size"], values["rve.seed"]))
    return out


def frozen_sweep(out) -> tuple[list[Task], Sweep]:
    """The tasks and sweep of a prepared ``OUT``."""
    tasks, study = read_task_list(out)
    if study.get("kind") != "sweep":
        raise InputError(f"{Path(out) / TASK_LIST}: not a sweep's task list")
    return tasks, from_frozen(study, str(Path(out) / TASK_LIST))


TASK_DEFINING = ("kind", "scene", "base", "sets", "outputs", "set", "grid")
"""The keys of a frozen sweep that define its tasks; the others (reference, recommend,
replicate, description) only steer the merge and may change between merges."""


def check_same(sweep: Sweep, out) -> None:
    """Refuse a sweep whose tasks differ from those ``OUT`` was prepared with (one line,
    the first difference)."""
    _, frozen = read_task_list(out)
    mine = json.loads(json.dumps(sweep.frozen()))
    for key in TASK_DEFINING:
        if mine[key] != frozen.get(key):
            raise InputError(
                f"{out} was prepared with another sweep ({key} differs: "
                f"{frozen.get(key)!r} there, {mine[key]!r} in {sweep.source}); use another --out"
            )


def planned(sweep: Sweep, out) -> tuple[list[Task], str | None]:
    """The tasks without side effects: the frozen ones, else those ``--prepare`` would freeze."""
    if (Path(out) / TASK_LIST).is_file():
        check_same(sweep, out)
        return read_task_list(out)[0], None
    return sweep.tasks(), f"not prepared yet: the tasks --prepare would write into {out}"


def prepare(sweep: Sweep, out, *, progress=None) -> list[Task]:
    """Write (or check) ``OUT/tasks.json``; build the paper's sets when needed; check every
    grid point as its scene would before freezing anything."""
    say = progress or (lambda line: print(line, file=sys.stderr, flush=True))
    out = Path(out)
    if (out / TASK_LIST).is_file():
        check_same(sweep, out)
        return read_task_list(out)[0]
    study = sweep.frozen()
    tasks = sweep.tasks()
    sets = sets_dir(study, out)
    if study["sets"] == "paper":
        _build_sets(sweep, sets, say)
    scene = adapter(sweep.scene)
    checked = set()
    for t in tasks:
        values = scene_values(t.params["values"], sets, scene.rve_key)
        token = json.dumps(values, sort_keys=True)
        if token in checked:
            continue
        try:
            scene.check(sweep.base, values)
        except InputError as exc:
            raise InputError(f"sweep {sweep.source}: task {t.key}: {exc}") from None
        checked.add(token)
    write_task_list(out, tasks, study)
    return tasks


def _build_sets(sweep: Sweep, sets: Path, say) -> None:
    """The paper's sets (``rve_gen.sets``) for the sizes and seeds the sweep names."""
    from rve_gen.sets import build_paper_sets, set_file_name

    sizes = sorted({p["rve.size"] for p in _values(sweep)})
    seeds = sorted({p["rve.seed"] for p in _values(sweep)})
    if all((sets / set_file_name(n, k)).is_file() for n in sizes for k in seeds):
        return
    say(f"building the RVE sets in {sets} (sizes {sizes}, {max(seeds) + 1} per size)")
    build_paper_sets(sets, sizes=tuple(sizes), per_size=max(seeds) + 1, progress=say)


def _values(sweep: Sweep):
    return (t.params["values"] for t in sweep.tasks())


def run_dir(out, task: Task) -> Path:
    return Path(out) / RUNS / task.key


def compute(task: Task, sweep: Sweep, out) -> TaskResult:
    """Run one task's scene into ``OUT/runs/<key>``; its outputs as 0-d datasets."""
    scene = adapter(sweep.scene)
    values = scene_values(task.params["values"], sets_dir(sweep.frozen(), out), scene.rve_key)
    outcome = scene.run(sweep.base, values, run_dir(out, task), outputs=sweep.outputs)
    arrays = {o.name: np.float64(outcome.values[o.name]) for o in scene.outputs}
    units = {o.name: o.unit for o in scene.outputs}
    arrays["solve_s"], units["solve_s"] = np.float64(outcome.solve_s), "s"
    attrs = {
        "status": outcome.status,
        "message": outcome.message,
        "gauss_points": outcome.gauss_points,
        "axes": json.dumps(task.params["axes"]),
        "run_dir": f"{RUNS}/{task.key}",
    }
    return TaskResult(arrays, attrs, units)


TASK_RANGE = re.compile(r"(\d+)(?:-(\d+))?")


def parse_tasks(text: str, n_tasks: int) -> list[int]:
    """``K`` or ``A-B`` (inclusive, 0-based) -> task indices; one-line InputError otherwise."""
    m = TASK_RANGE.fullmatch(text.strip())
    if m is None:
        raise InputError(f"--task {text!r}: give an index K or a range A-B (e.g. 0-19)")
    a = int(m.group(1))
    b = a if m.group(2) is None else int(m.group(2))
    if b < a:
        raise InputError(f"--task {text}: the range ends before it starts")
    if b >= n_tasks:
        raise InputError(f"--task {text} out of range: this sweep has tasks 0..{n_tasks - 1}")
    return list(range(a, b + 1))


def run_tasks(out, indices=None, *, log=None) -> list:
    """Run the tasks ``indices`` (default: all) of a prepared sweep; done ones are skipped."""
    log = sys.stderr if log is None else log
    tasks, sweep = frozen_sweep(out)
    indices = range(len(tasks)) if indices is None else indices
    info = {"sweep": sweep.frozen()}
    done = []
    for k in indices:
        outcome = run_task(
            out,
            tasks[k],
            lambda t: compute(t, sweep, out),
            label=f"task {k}/{len(tasks)} ",
            run_info=info,
            log=log,
        )
        done.append(outcome)
    return done
