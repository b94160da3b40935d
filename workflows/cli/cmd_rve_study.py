"""``twoscale rve study``: the RVE study (Figs. 4-5) as a job array, and the speed/accuracy trade.

Modes (one per call)::

    twoscale rve study --out DIR                 prepare, run every task serially, merge
    twoscale rve study --out DIR --prepare       build/check the task list, print its length
    twoscale rve study --out DIR --list-tasks    print "index key" per task (writes nothing)
    twoscale rve study --out DIR --task K        run task K only (or $SLURM_ARRAY_TASK_ID)
    twoscale rve study --out DIR --merge         figures and data from the finished tasks
    twoscale rve study --out DIR --tradeoff      measure the speed/accuracy trade
    twoscale rve study --print-sbatch            print the SLURM array script (package data)

The RVE sets come from ``--sets DIR`` (files ``n{N}_{k}.h5``), which must
exist and is never written to; by default ``DIR/sets`` under ``--out``,
built with the paper's sets generator when absent (only by the serial run
and ``--prepare``: array tasks never build).

A prepared ``--out`` keeps its parameters (``tasks.json``): an ``--engine``,
``--increments`` or ``--kinematics`` that differs from them is refused in every mode, never
silently ignored.  ``--merge`` exits 1 while tasks are missing (and names
them); ``--list-tasks`` lists the prepared tasks, or the ones ``--prepare``
would freeze, without building or writing anything.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from coupler.errors import InputError
from coupler.micro import ENGINES
from workflows.cli.common import integer

TRADEOFF_ONLY = ("sizes", "seeds", "generator")  # options that only --tradeoff reads


def register(groups) -> None:
    p = groups["rve"].add_parser(
        "study", help="compression/shear study of the RVE sets (Figs. 4-5); job-array tasks"
    )
    p.add_argument("--out", default="out/rve_study", help="output folder (default: out/rve_study)")
    p.add_argument(
        "--sets",
        default=None,
        help="existing folder of RVE files n<N>_<k>.h5 (default: OUT/sets, built if absent)",
    )
    p.add_argument(
        "--engine",
        choices=ENGINES,
        default=None,
        help="micro engine (default: native; a prepared --out keeps its own)",
    )
    p.add_argument(
        "--increments", type=integer, default=None, help="load increments per case (default: 50)"
    )
    p.add_argument(
        "--kinematics",
        type=_kinematics,
        default=None,
        metavar="affine|relaxed|affine,relaxed",
        help="micro kinematics of the tasks, one or both (default: affine; relaxed tasks "
        "follow the path increment by increment; a prepared --out keeps its own)",
    )
    mode = p.add_mutually_exclusive_group()
    mode.add_argument(
        "--prepare",
        action="store_true",
        help="write OUT/tasks.json (building the sets if needed); print task count",
    )
    mode.add_argument(
        "--list-tasks",
        action="store_true",
        help="print 'index key' per task (the prepared list, or the one --prepare would "
        "write); builds and writes nothing",
    )
    mode.add_argument(
        "--task",
        type=integer,
        default=None,
        metavar="K",
        help="run task K only (default in a SLURM array: $SLURM_ARRAY_TASK_ID)",
    )
    mode.add_argument(
        "--merge", action="store_true", help="merge the finished tasks into figures and data"
    )
    mode.add_argument(
        "--tradeoff",
        action="store_true",
        help="measure stress/tangent spread vs cost for sizes 70..2800 "
        "(times the native engine, and LAMMPS where installed; --engine is ignored)",
    )
    mode.add_argument(
        "--print-sbatch",
        action="store_true",
        help="print the SLURM job-array script (workflows/study.sbatch) to stdout",
    )
    p.add_argument(
        "--sizes",
        default=None,
        help="--tradeoff: comma-separated RVE sizes (default: 70,350,700,1400,2800)",
    )
    p.add_argument(
        "--seeds", type=integer, default=None, help="--tradeoff: RVEs per size (default: 5)"
    )
    p.add_argument(
        "--generator",
        choices=("auto", "lammps", "jammed"),
        default=None,
        help="--tradeoff: RVE generator (default: auto = LAMMPS where installed)",
    )
    p.set_defaults(run=run)


def _kinematics(text: str) -> tuple:
    """argparse type: ``affine``, ``relaxed`` or ``affine,relaxed``."""
    import argparse

    from workflows.studies.study import parse_kinematics

    try:
        return parse_kinematics(text)
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _sets_dir(args) -> Path:
    return Path(args.sets) if args.sets else Path(args.out) / "sets"


def _ensure_sets(sets_dir: Path) -> None:
    """Build the paper's sets in ``sets_dir`` if it holds no RVE file."""
    from workflows.studies.study import find_rve_sets

    if sets_dir.is_dir() and find_rve_sets(sets_dir):
        return
    try:
        from rve_gen.sets import build_paper_sets
    except ImportError:
        raise InputError(
            f"no RVE files in {sets_dir} and the sets generator (rve_gen.sets) "
            f"is not installed; pass --sets DIR"
        ) from None
    print(f"building the paper's RVE sets in {sets_dir}", file=sys.stderr, flush=True)
    build_paper_sets(sets_dir, progress=lambda *a: print(*a, file=sys.stderr, flush=True))


def _sbatch_script() -> str:
    """The text of the SLURM array script ``workflows/study.sbatch`` (package data)."""
    import workflows

    return (Path(workflows.__file__).parent / "study.sbatch").read_text()


def _check_sets_option(args) -> None:
    if args.sets is not None and not Path(args.sets).is_dir():
        raise InputError(
            f"--sets {args.sets}: no such folder; omit --sets to build the sets in "
            f"{Path(args.out) / 'sets'}"
        )


def _check_frozen(args, study: dict) -> None:
    """Refuse an --engine, --increments or --kinematics that differs from the prepared study's."""
    from workflows.studies.study import study_kinematics

    frozen = {**study, "kinematics": ",".join(study_kinematics(study))}
    for name in ("engine", "increments", "kinematics"):
        given = getattr(args, name)
        if name == "kinematics" and given is not None:
            given = ",".join(given)
        if given is not None and given != frozen.get(name):
            raise InputError(
                f"--{name} {given} conflicts with the study prepared in {args.out} "
                f"({name} {frozen.get(name)}); omit --{name} or use another --out"
            )


def _tasks(args, *, build: bool):
    """The frozen task list of ``--out``.

    ``build``: build the sets if needed and write (or check) ``tasks.json``;
    otherwise ``tasks.json`` must exist (array tasks never build).
    """
    from workflows.studies.study import DEFAULT_INCREMENTS, prepare
    from workflows.studies.tasks import TASK_LIST, read_task_list

    _check_sets_option(args)
    out = Path(args.out)
    listed = (out / TASK_LIST).is_file()
    if listed:
        _check_frozen(args, read_task_list(out)[1])
    if not build:
        if not listed:
            raise InputError(
                f"{out / TASK_LIST}: no task list; run "
                f"'twoscale rve study --out {out} --prepare' first"
            )
        return read_task_list(out)[0]
    frozen = read_task_list(out)[1] if listed else {}
    inc = (
        frozen.get("increments", DEFAULT_INCREMENTS) if args.increments is None else args.increments
    )
    engine = frozen.get("engine", "native") if args.engine is None else args.engine
    from workflows.studies.study import study_kinematics

    kinematics = study_kinematics(frozen) if args.kinematics is None else args.kinematics
    if not listed and args.sets is None:
        _ensure_sets(_sets_dir(args))
    sets_dir = _sets_dir(args)
    if listed and args.sets is None:
        sets_dir = Path(frozen.get("sets", sets_dir))
    return prepare(out, sets_dir, engine=engine, increments=inc, kinematics=kinematics)


def _planned_tasks(args):
    """The tasks without side effects: the prepared list, else those ``--prepare`` would write.

    Returns ``(tasks, note)``; ``note`` says where an unprepared list comes from.
    """
    from workflows.studies.study import find_rve_sets, tasks_of
    from workflows.studies.tasks import TASK_LIST, read_task_list

    _check_sets_option(args)
    out = Path(args.out)
    if (out / TASK_LIST).is_file():
        tasks, study = read_task_list(out)
        _check_frozen(args, study)
        return tasks, None
    kin = args.kinematics or ("affine",)
    sets_dir = _sets_dir(args)
    if sets_dir.is_dir() and find_rve_sets(sets_dir):
        rves = find_rve_sets(sets_dir)
        note = f"not prepared yet: the tasks of the RVE files in {sets_dir}"
        return tasks_of(rves, kinematics=kin), note
    if args.sets is not None:
        raise InputError(f"--sets {args.sets}: no RVE files named n<N>_<k>.h5")
    from rve_gen.sets import PAPER_SIZES, PER_SIZE, set_file_name

    rves = [(n, k, sets_dir / set_file_name(n, k)) for n in PAPER_SIZES for k in range(PER_SIZE)]
    note = f"not prepared yet: the tasks of the paper's sets, which --prepare builds in {sets_dir}"
    return tasks_of(rves, kinematics=kin), note


def _print_tasks(tasks) -> None:
    try:
        for k, t in enumerate(tasks):
            print(k, t.key, flush=True)
    except BrokenPipeError:  # "| head": the reader has what it wanted
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def _merge(args) -> int:
    """Merge the finished tasks; exit 1 (naming them) while any task is missing."""
    from workflows.studies.study import merge
    from workflows.studies.tasks import read_task_list

    _check_frozen(args, read_task_list(args.out)[1])
    report = merge(args.out)
    if report.missing:
        names = ", ".join(t.key for t in report.missing)
        print(
            f"twoscale: incomplete: {len(report.missing)} task(s) missing ({names}); "
            f"run them (--task K) and merge again",
            file=sys.stderr,
        )
        return 1
    return _failed_exit(report)


def _failed_exit(report) -> int:
    """Exit 1 where a task's path stopped early (a convergence failure, not a user error)."""
    if not report.failed:
        return 0
    names = ", ".join(k for k, _ in report.failed)
    print(
        f"twoscale: FAILED: {len(report.failed)} task(s) stopped early ({names}); their "
        f"converged increments are merged (where and why: run.json 'failed')",
        file=sys.stderr,
    )
    return 1


def run(args) -> int:
    if args.print_sbatch:
        sys.stdout.write(_sbatch_script())
        return 0
    if args.tradeoff:
        return _run_tradeoff(args)
    for name in TRADEOFF_ONLY:
        if getattr(args, name) is not None:
            raise InputError(f"--{name} applies to --tradeoff only")
    from workflows.studies.study import merge, run_tasks
    from workflows.studies.tasks import task_index

    if args.merge:
        return _merge(args)
    if args.list_tasks:
        tasks, note = _planned_tasks(args)
        if note:
            print(f"{note} ({len(tasks)} tasks)", file=sys.stderr, flush=True)
        _print_tasks(tasks)
        return 0
    if args.prepare:
        print(len(_tasks(args, build=True)))
        return 0
    in_array = args.task is not None or os.environ.get("SLURM_ARRAY_TASK_ID") not in (None, "")
    tasks = _tasks(args, build=not in_array)
    k = task_index(args.task, len(tasks))
    if k is not None:
        run_tasks(args.out, [k])
        return 0
    run_tasks(args.out)
    return _failed_exit(merge(args.out))


def _run_tradeoff(args) -> int:
    from workflows.studies.tradeoff import DEFAULT_SEEDS, DEFAULT_SIZES, run_tradeoff

    sizes = DEFAULT_SIZES
    if args.sizes:
        try:
            sizes = tuple(int(s) for s in args.sizes.split(","))
        except ValueError:
            raise InputError(
                f"--sizes must be comma-separated integers, got {args.sizes!r}"
            ) from None
    if min(sizes) < 2:
        raise InputError(f"--sizes must be >= 2 particles each, got {args.sizes!r}")
    seeds = DEFAULT_SEEDS if args.seeds is None else args.seeds
    if seeds < 2:
        raise InputError(f"--seeds must be >= 2 (a spread needs two RVEs), got {seeds}")
    generator = args.generator or "auto"
    run_tradeoff(Path(args.out), sizes=sizes, seeds=seeds, generator=generator)
    return 0
