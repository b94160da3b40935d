"""``twoscale run SCENE``: run a scene by name or from its file (issue 11 item 3).

``SCENE`` is a shipped scene type (``slope``, ``biaxial``, ``footing``: its own
file) or a TOML file whose ``scene = "..."`` key names the type
(``workflows/scenes/__init__.py``).  ``--set KEY=VALUE`` overrides any dotted key
of the scene (the value read as TOML: ``--set loading.footing_steps=4``,
``--set engine.neigh_one=4000``); ``--engine`` is ``--set solver.engine=...``.
``twoscale slope`` stays as the paper's shortcut with its own options.
"""

from __future__ import annotations

import contextlib
import sys
import tomllib

from coupler.errors import InputError
from coupler.micro import ENGINES, KINEMATICS, MATERIALS
from workflows import out_lock
from workflows.cli.common import (
    add_friction_arguments,
    add_limit_load_argument,
    add_stop_argument,
    friction_table,
    restart_point,
    run_folder,
    stop_rule,
)


def register(groups) -> None:
    from workflows.scenes.registry import SCENES

    shipped = "; ".join(f"{k}: {v.help}" for k, v in SCENES.items())
    p = groups[None].add_parser(
        "run",
        help="run a scene: a shipped one by name or a scene file (TOML with scene = ...)",
        description=f"Shipped scenes: {shipped}.",
    )
    p.add_argument("scene", metavar="SCENE", help=f"{', '.join(SCENES)}, or a scene file")
    p.add_argument("--out", metavar="DIR", default=None, help="write the scene's outputs into DIR")
    p.add_argument(
        "--engine",
        choices=ENGINES + MATERIALS,
        default=None,
        help="micro engine or continuum material (solver.engine; docs/validation.md)",
    )
    p.add_argument(
        "--kinematics",
        choices=KINEMATICS,
        default=None,
        help="RVE kinematics: affine (Taylor) or relaxed (docs/relaxed.md); default: the scene's",
    )
    p.add_argument(
        "--set",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help="override a dotted key of the scene (value as TOML; repeatable)",
    )
    add_limit_load_argument(p)
    add_friction_arguments(p)
    p.add_argument(
        "--restart",
        action="store_true",
        help="resume the run of --out from its checkpoint (scenes that keep one: slope, "
        "triaxial, footing3d)",
    )
    add_stop_argument(p)
    p.set_defaults(run=run, mpi=True)


def parse_set(items: list[str]) -> dict:
    """``["a.b=1", "c.d='x'"]`` -> ``{"a.b": 1, "c.d": "x"}`` (values as TOML; a bare
    word that is no TOML value is a string)."""
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or key.count(".") != 1 or not all(key.split(".")):
            raise InputError(f"--set {item!r}: give SECTION.KEY=VALUE")
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        out[key] = value
    return out


def scene_overrides(args, kind) -> dict:
    """The scene keys the command line sets: ``--set`` items, then ``--engine`` and
    ``--kinematics`` and ``--limit-load`` (each scene type names its own keys)."""
    overrides = parse_set(args.set)
    if args.engine is not None:
        overrides["solver.engine"] = args.engine
    if args.kinematics is not None:
        overrides[kind.kinematics_key] = args.kinematics
    if getattr(args, "limit_load", None) is not None:
        if kind.limit_load_key is None:
            raise InputError(f"--limit-load: the {kind.name} scene has no limit-load search")
        overrides[kind.limit_load_key] = args.limit_load
    overrides.update(friction_table(args))
    return overrides


def run(args) -> int:
    from coupler import parallel
    from workflows.run.stop import STOPPED, RunStopped, handling_signals
    from workflows.scenes import registry as scenes

    stop = stop_rule(args)  # the wall limit counts from here
    comm = parallel.world()
    root = parallel.rank(comm) == 0
    kind, path = scenes.resolve(args.scene)
    overrides = scene_overrides(args, kind)
    scene = scenes.load(kind, path, overrides)  # a bad key or value fails here
    if args.restart:
        if args.out is None:
            raise InputError("--restart needs --out: the folder of the run to resume")
        if not kind.checkpoints:
            raise InputError(f"--restart: the {kind.name} scene keeps no checkpoint")
    stops = kind.checkpoints  # the scenes that keep a checkpoint stop on purpose
    if args.wall_limit is not None and not stops:
        stoppable = ", ".join(k for k, v in scenes.SCENES.items() if v.checkpoints)
        raise InputError(
            f"--wall-limit: the {kind.name} scene keeps no checkpoint to continue from "
            f"(scenes that do: {stoppable})"
        )
    if args.out is not None:  # before any work: a folder the run must not replace
        from workflows.output.writer import check_out_folder

        check_out_folder(args.out)
        run_folder(args.out)
    elif root:
        print(f"{kind.name}: no --out given: nothing is saved", file=sys.stderr, flush=True)
    stopped, handled = None, handling_signals(stop) if stops else contextlib.nullcontext()
    with out_lock.holding(args.out, comm), handled:  # one run at a time into --out
        checkpoint = restart_point(args, scene)
        try:
            timings, failure = scenes.cli_run(kind)(
                scene,
                out_dir=args.out,
                progress=lambda line: print(line, flush=True),
                restart=checkpoint,
                comm=comm,
                **({"stop": stop} if stops else {}),
            )
        except RunStopped as exc:  # a wall limit or SIGTERM: written, resumable (exit 3)
            stopped, timings, failure = exc, exc.run.timings, None
    if root:
        print("timings [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in timings.items()), flush=True)
    if stopped is not None:
        if root:
            sys.stderr.write(f"twoscale: {stopped}\n")
        return STOPPED
    if failure is not None:
        if root:
            sys.stderr.write(f"twoscale: failed: {failure}\n")
        return 1
    return 0
