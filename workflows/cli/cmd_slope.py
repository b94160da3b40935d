"""``twoscale slope``: the slope stability benchmark (issue 6, docs/theory.md §6)."""

from __future__ import annotations

import sys

from coupler.errors import InputError
from coupler.micro import ENGINES, KINEMATICS
from workflows import out_lock
from workflows.cli.common import (
    add_friction_arguments,
    add_limit_load_argument,
    add_stop_argument,
    friction_table,
    integer,
    restart_point,
    run_folder,
    stop_rule,
)

NOT_SAVED = (
    "slope: no --out given: nothing is saved (add --out DIR for the figures, tables, "
    "XDMF, results.h5 and report.md)"
)


def register(groups) -> None:
    p = groups[None].add_parser(
        "slope", help="the slope stability benchmark: FE x RVE with a rigid footing"
    )
    p.add_argument(
        "--engine",
        choices=ENGINES,
        default=None,
        help="micro engine (default: the scene's, lammps in workflows/scenes/slope/slope.toml)",
    )
    p.add_argument(
        "--kinematics",
        choices=KINEMATICS,
        default=None,
        help="RVE kinematics: affine (Taylor) or relaxed (fluctuations at an energy "
        "minimum, per-Gauss-point state; docs/relaxed.md) (default: the scene's, affine)",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help="write figures, tables, XDMF, results.h5 and report.md into DIR "
        "(without it nothing is saved, and the command says so)",
    )
    p.add_argument(
        "--scene",
        metavar="FILE",
        default=None,
        help="scene file (TOML; default: workflows/scenes/slope/slope.toml)",
    )
    p.add_argument(
        "--steps",
        metavar="N",
        type=integer,
        default=None,
        help="number of footing load steps to full load (default: the scene's, 20)",
    )
    p.add_argument(
        "--rve",
        metavar="RVE",
        default=None,
        help='RVE: "default", "example" or a file (default: the scene\'s)',
    )
    add_limit_load_argument(p)
    add_friction_arguments(p)
    p.add_argument(
        "--restart",
        action="store_true",
        help="resume the run of --out from its last checkpoint (written after every "
        "converged step beside --out as .OUT.checkpoint.h5, kept in --out as checkpoint.h5 "
        "once the run is written); the scene, RVE and version must be the checkpoint's",
    )
    add_stop_argument(p)
    p.add_argument(
        "--print-sbatch",
        action="store_true",
        help="print a SLURM script that runs this slope (the options given) on --ranks MPI "
        "ranks into --out, resuming from its checkpoint when requeued; runs nothing",
    )
    p.add_argument(
        "--ranks", metavar="R", type=integer, default=None,
        help="--print-sbatch: MPI ranks (SLURM tasks) of the job",
    )  # fmt: skip
    p.add_argument(
        "--venv", metavar="PATH", default=None,
        help="--print-sbatch: virtual environment the job activates (default: this one; "
        "'none': twoscale is on the job's PATH)",
    )  # fmt: skip
    # runs under mpiexec: the Gauss points are shared among the ranks (docs/mpi.md)
    p.set_defaults(run=run, mpi=True)


def print_sbatch(args) -> int:
    """``--print-sbatch``: the MPI job script of this slope (workflows/slope_mpi.sbatch)."""
    from pathlib import Path

    from workflows.scenes.slope.scene import load_scene
    from workflows.sweep import sbatch

    if args.out is None or args.ranks is None:
        raise InputError("--print-sbatch needs --out (the job's folder) and --ranks R")
    if args.restart:
        raise InputError("--print-sbatch: leave out --restart (the job resumes by itself)")
    load_scene(args.scene, _overrides(args))  # a bad option fails here, not on the cluster
    options = []
    if args.scene is not None:
        options += ["--scene", str(Path(args.scene).absolute())]
    if args.engine is not None:
        options += ["--engine", args.engine]
    if args.kinematics is not None:
        options += ["--kinematics", args.kinematics]
    if args.steps is not None:
        options += ["--steps", str(args.steps)]
    if args.limit_load is not None:
        options += ["--limit-load", repr(args.limit_load)]
    if args.friction is not None:
        options += ["--friction", repr(args.friction)]
    if args.kt is not None:
        options += ["--kt", repr(args.kt)]
    if args.substeps is not None:
        options += ["--substeps", str(args.substeps)]
    if args.wall_limit is not None:  # each (re)queued job stops cleanly before its --time
        options += ["--wall-limit", repr(args.wall_limit)]
    if args.rve is not None:
        rve = args.rve if args.rve in ("default", "example") else str(Path(args.rve).absolute())
        options += ["--rve", rve]
    venv = sbatch.current_venv() if args.venv is None else args.venv
    venv = None if venv == "none" else venv
    sys.stdout.write(sbatch.slope_mpi_script(Path(args.out), args.ranks, options, venv))
    return 0


def _overrides(args) -> dict:
    overrides = {}
    if args.engine is not None:
        overrides["solver.engine"] = args.engine
    if args.kinematics is not None:
        overrides["solver.kinematics"] = args.kinematics
    if args.steps is not None:
        overrides["loading.footing_steps"] = args.steps
    if args.rve is not None:
        overrides["material.rve"] = args.rve
    if args.limit_load is not None:
        overrides["solver.limit_load_tolerance"] = args.limit_load
    overrides.update(friction_table(args))
    return overrides


def run(args) -> int:
    from coupler import parallel
    from workflows.run.stop import STOPPED, RunStopped, handling_signals
    from workflows.scenes.slope.run import run_slope
    from workflows.scenes.slope.scene import load_scene

    stop = stop_rule(args)  # the wall limit counts from here
    if args.print_sbatch:
        return print_sbatch(args)
    for name in ("ranks", "venv"):
        if getattr(args, name) is not None:
            raise InputError(f"--{name} applies to --print-sbatch only")
    comm = parallel.world()
    root = parallel.rank(comm) == 0
    scene = load_scene(args.scene, _overrides(args))  # reads the RVE too: a bad one fails here
    if args.restart and args.out is None:
        raise InputError("--restart needs --out: the folder of the run to resume")
    if args.out is not None:
        from workflows.output.writer import check_out_folder

        check_out_folder(args.out)
        run_folder(args.out)
    elif root:
        print(NOT_SAVED, file=sys.stderr, flush=True)
    stopped = None
    with out_lock.holding(args.out, comm), handling_signals(stop):  # one run into --out
        try:
            run_ = run_slope(
                scene,
                out_dir=args.out,
                progress=lambda line: print(line, flush=True),
                restart=restart_point(args, scene),
                comm=comm,
                stop=stop,
            )
        except RunStopped as exc:  # a wall limit or SIGTERM: written, resumable (exit 3)
            stopped, run_ = exc, exc.run
    t = run_.timings
    if root:
        print("timings [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in t.items()), flush=True)
    if args.out is None and root:
        print(NOT_SAVED, file=sys.stderr, flush=True)
    if stopped is not None:
        if root:
            sys.stderr.write(f"twoscale: {stopped}\n")
        return STOPPED
    return 0
