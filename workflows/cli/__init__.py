"""The ``twoscale`` command line.

Sub-commands live in modules of :mod:`workflows.cli` named ``cmd_*.py``; each
defines ``register(groups)`` which adds its parsers (see ``cmd_rve_eval``).
``groups`` maps a group name ("rve", ...) to its sub-parser collection;
``groups[None]`` is the top level.  Errors a user can cause are one line on
stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import re
import sys

from coupler.errors import InadmissibleState, InputError, TwoscaleError

GROUPS = {
    "rve": "work with single RVEs (evaluate, convert, cross-check, generate, study)",
    "contact": "the contact law on its own (two discs along a prescribed path)",
}


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # A value that starts with a minus and a digit is a value, not an option:
        # ``--F -1,0,0,-1`` (argparse itself only knows single numbers such as -1);
        # so is ``-inf``/``-nan``, which then meets the finite-value check, not argparse.
        self._negative_number_matcher = re.compile(r"^-(\.?\d|inf|nan)", re.IGNORECASE)

    def error(self, message):  # one line (from rank 0 under mpiexec), exit 2
        from coupler import parallel

        if parallel.rank(parallel.world()) == 0:
            sys.stderr.write(f"twoscale: error: {message}\n")
        raise SystemExit(2)


def version_text() -> str:
    """``twoscale <version> (git <commit>)``: the package version and the checkout's commit."""
    from coupler.provenance import git_commit, package_version

    return f"twoscale {package_version()} (git {git_commit()})"


class _Version(argparse.Action):
    """``--version``: git is asked only when the option is given."""

    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        print(version_text())
        parser.exit(0)


def build_parser() -> argparse.ArgumentParser:
    """The full parser, with every ``cmd_*`` module's commands registered."""
    parser = _Parser(prog="twoscale", description="Two-scale FE x DEM for granular media.")
    parser.add_argument("--version", action=_Version, help="print the version and exit")
    top = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    groups = {None: top}
    for name, help_text in GROUPS.items():
        g = top.add_parser(name, help=help_text)
        groups[name] = g.add_subparsers(dest="subcommand", required=True, parser_class=_Parser)
    import workflows.cli as pkg

    for mod in sorted(m.name for m in pkgutil.iter_modules(pkg.__path__)):
        if mod.startswith("cmd_"):
            importlib.import_module(f"workflows.cli.{mod}").register(groups)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``twoscale`` console script.

    Exit codes: 0 done, 1 failed (e.g. a load the slope could not reach),
    2 a user error (one line on stderr), 3 stopped on purpose (``--wall-limit`` or
    SIGTERM: the converged steps written, resumable; workflows/run/stop.py),
    130 interrupted (Ctrl-C; every
    output is written atomically, so nothing half-written is left; under MPI
    one Ctrl-C ends every rank, ``coupler.parallel.end_every_rank_on_interrupt``).
    """
    from coupler import parallel

    comm = parallel.world()
    parallel.end_every_rank_on_interrupt(comm)  # under MPI: one Ctrl-C ends every rank
    if not getattr(sys.unraisablehook, "redelivers_interrupts", False):
        sys.unraisablehook = _redeliver_interrupts(sys.unraisablehook)
    try:
        return _run(build_parser().parse_args(argv))
    except KeyboardInterrupt:  # the outputs' temporary files are gone by now
        parallel.say_interrupted(comm)
        parallel.end_interrupted(comm)
        return parallel.INTERRUPTED


def _redeliver_interrupts(hook):
    """``sys.unraisablehook`` that delivers a lost Ctrl-C again.

    A KeyboardInterrupt that arrives while Python runs a destructor or a weakref
    callback (garbage collection) cannot be raised there: Python prints it as
    "Exception ignored in ..." with a traceback and the program runs on, so a Ctrl-C
    was lost now and then.  This hook prints nothing for it and interrupts the main
    program again from another thread, 50 ms later (``_thread.interrupt_main``; at once
    it would be raised inside the hook, and lost again), so that it is raised in the
    main program; other unraisable exceptions go to ``hook``."""
    import _thread
    import threading

    def unraisable(info):
        if isinstance(info.exc_value, KeyboardInterrupt):
            again = threading.Timer(0.05, _thread.interrupt_main)  # once the hook is done
            again.daemon = True
            again.start()
            return
        hook(info)

    unraisable.redelivers_interrupts = True
    return unraisable


def _run(args) -> int:
    """Run the command; under ``mpiexec`` only commands marked ``mpi`` run (docs/mpi.md),
    rank 0 alone reports errors and every rank ends with the same exit code."""
    from coupler import parallel

    comm = parallel.world()
    say = sys.stderr.write if parallel.rank(comm) == 0 else _quiet
    if comm is not None and not getattr(args, "mpi", False):
        say(
            f"twoscale: error: {_command(args)} does not run under MPI "
            f"({parallel.size(comm)} ranks); run it without mpiexec\n"
        )
        return 2
    code = _run_command(args, say)
    return code if comm is None else parallel.agree_exit_code(comm, code)


def _quiet(text: str) -> None:
    """stderr of the ranks other than 0."""


def _command(args) -> str:
    return " ".join(x for x in ("twoscale", args.command, getattr(args, "subcommand", None)) if x)


def _run_command(args, say) -> int:
    try:
        return int(args.run(args) or 0)
    except (InputError, InadmissibleState) as exc:  # an F the user gave that cannot be evaluated
        say(f"twoscale: error: {exc}\n")
        return 2
    except OSError as exc:  # an output path that cannot be written, a full disk, ...
        where = f"{exc.filename}: " if exc.filename else ""
        say(f"twoscale: error: {where}{exc.strerror or exc}\n")
        return 2
    except TwoscaleError as exc:
        say(f"twoscale: failed: {exc}\n")
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
