"""``twoscale sweep``: a grid of scene runs as job-array tasks, merged into the trade table.

Modes (one per call)::

    twoscale sweep SWEEP --out DIR                 prepare, run every task serially, merge
    twoscale sweep SWEEP --out DIR --prepare       build the sets, check and freeze; print N
    twoscale sweep SWEEP --out DIR --list-tasks    "index key" per task (writes nothing)
    twoscale sweep [SWEEP] --out DIR --task K|A-B  run task K or tasks A..B (prepared DIR)
    twoscale sweep [SWEEP] --out DIR --merge       tables, figure, recommendation
    twoscale sweep [SWEEP] --out DIR --print-sbatch array|merge   the SLURM scripts, filled in

``SWEEP`` is a sweep file or a shipped sweep's name (``paper_rves``); a prepared
``DIR`` keeps its sweep (``tasks.json``), so SWEEP may be left out there, and a
different one is refused.  ``--merge`` exits 1 while tasks are missing.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from coupler.errors import InputError
from workflows.cli.common import integer


def register(groups) -> None:
    p = groups[None].add_parser(
        "sweep", help="a grid of scene runs (RVE size and seed, steps, mesh, ...) as job-array "
        "tasks; the merge tabulates outputs against cost",
    )  # fmt: skip
    p.add_argument(
        "sweep", nargs="?", default=None, metavar="SWEEP",
        help="sweep file (TOML) or a shipped sweep's name, e.g. paper_rves; may be left out "
        "for a prepared --out",
    )  # fmt: skip
    p.add_argument("--out", required=True, metavar="DIR", help="the sweep's folder")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument(
        "--prepare", action="store_true",
        help="build the RVE sets if needed, check every task, write DIR/tasks.json; print N",
    )  # fmt: skip
    mode.add_argument(
        "--list-tasks", action="store_true",
        help="print 'index key' per task (the frozen list, or the one --prepare would write)",
    )  # fmt: skip
    mode.add_argument(
        "--task", metavar="K|A-B", default=None,
        help="run task K, or tasks A to B inclusive (0-based; default in a SLURM array: "
        "$SLURM_ARRAY_TASK_ID); finished tasks are skipped",
    )  # fmt: skip
    mode.add_argument("--merge", action="store_true", help="merge the finished tasks")
    mode.add_argument(
        "--print-sbatch", choices=("array", "merge"), default=None,
        help="print the SLURM array script (tasks per element: --tasks-per-job) or its "
        "merge job, filled in for DIR",
    )  # fmt: skip
    p.add_argument(
        "--tasks-per-job", type=integer, default=None, metavar="C",
        help="--print-sbatch array: tasks per array element (default: 10)",
    )  # fmt: skip
    p.add_argument(
        "--venv", default=None, metavar="PATH",
        help="--print-sbatch: virtual environment the jobs activate (default: this one; "
        "'none': twoscale is on the jobs' PATH)",
    )  # fmt: skip
    p.set_defaults(run=run)


def _sweep_of(args):
    """The sweep of SWEEP, checked against a prepared --out; or the frozen one."""
    from workflows.studies.tasks import TASK_LIST
    from workflows.sweep.runner import check_same, frozen_sweep
    from workflows.sweep.spec import load_sweep

    prepared = (Path(args.out) / TASK_LIST).is_file()
    if args.sweep is None:
        if not prepared:
            raise InputError(f"--out {args.out}: not a prepared sweep; give the sweep file")
        return frozen_sweep(args.out)[1]
    sweep = load_sweep(args.sweep)
    if prepared:
        check_same(sweep, args.out)
    return sweep


def _print_lines(lines) -> None:
    try:
        for line in lines:
            print(line, flush=True)
    except BrokenPipeError:  # "| head": the reader has what it wanted
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def _sbatch(args) -> int:
    from workflows.sweep import sbatch
    from workflows.sweep.runner import frozen_sweep

    _sweep_of(args)
    tasks, _ = frozen_sweep(args.out)
    venv = sbatch.current_venv() if args.venv is None else args.venv
    venv = None if venv == "none" else venv
    out = Path(args.out).absolute()
    if args.print_sbatch == "array":
        chunk = 10 if args.tasks_per_job is None else args.tasks_per_job
        sys.stdout.write(sbatch.array_script(out, len(tasks), chunk, venv))
    else:
        sys.stdout.write(sbatch.merge_script(out, venv))
    return 0


def _merge(args) -> int:
    from workflows.sweep.merge import merge

    report = merge(args.out, sweep=_sweep_of(args))
    if report.missing:
        print(
            f"twoscale: incomplete: {len(report.missing)} task(s) missing (see "
            f"{Path(args.out) / 'missing_tasks.txt'}); run them (--task K) and merge again",
            file=sys.stderr,
        )
        return 1
    return 0


def run(args) -> int:
    from workflows.sweep import runner

    for name in ("tasks_per_job", "venv"):
        if getattr(args, name) is not None and args.print_sbatch is None:
            raise InputError(f"--{name.replace('_', '-')} applies to --print-sbatch only")
    if args.tasks_per_job is not None and args.print_sbatch != "array":
        raise InputError("--tasks-per-job applies to --print-sbatch array only")
    if args.print_sbatch:
        return _sbatch(args)
    if args.merge:
        return _merge(args)
    sweep = _sweep_of(args)
    if args.list_tasks:
        tasks, note = runner.planned(sweep, args.out)
        if note:
            print(f"{note} ({len(tasks)} tasks)", file=sys.stderr, flush=True)
        _print_lines(f"{k} {t.key}" for k, t in enumerate(tasks))
        return 0
    in_array = os.environ.get("SLURM_ARRAY_TASK_ID") not in (None, "")
    if args.prepare:
        print(len(runner.prepare(sweep, args.out)))
        return 0
    if args.task is not None or in_array:  # array tasks never prepare
        from workflows.studies.tasks import TASK_LIST, task_index

        if not (Path(args.out) / TASK_LIST).is_file():
            raise InputError(
                f"{Path(args.out) / TASK_LIST}: no task list; run 'twoscale sweep SWEEP "
                f"--out {args.out} --prepare' first"
            )
        tasks, _ = runner.frozen_sweep(args.out)
        if args.task is not None:
            indices = runner.parse_tasks(args.task, len(tasks))
        else:
            indices = [task_index(None, len(tasks))]
        runner.run_tasks(args.out, indices)
        return 0
    runner.prepare(sweep, args.out)
    runner.run_tasks(args.out)
    from workflows.sweep.merge import merge

    merge(args.out, sweep=sweep)
    return 0
