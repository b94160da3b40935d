"""``twoscale rve eval``: the homogenised response of one RVE to one F, or to a file of F."""

from __future__ import annotations

from coupler.errors import InadmissibleState, InputError
from coupler.micro import KINEMATICS, make_engine
from coupler.units import PA
from workflows.cli.common import (
    add_engine_argument,
    add_rve_arguments,
    non_finite,
    parse_deformation,
    print_json,
    read_deformations,
    read_rve_argument,
)


def register(groups) -> None:
    p = groups["rve"].add_parser(
        "eval", help="evaluate W, P, A of an RVE under F (JSON; one line per F)"
    )
    add_rve_arguments(p)
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument(
        "--F",
        metavar="F11,F12,F21,F22",
        help="deformation gradient, row-major (3D: nine values)",
    )
    which.add_argument(
        "--F-file",
        metavar="FILE",
        help="many F in one call: CSV (one F per line, row-major, '#' comments) or a .npy "
        "array (m, d*d); prints one JSON line per F, with its row, in file order. A row "
        "that is not a valid F, or that the engine refuses, gets a line "
        '{"row": n, "error": "..."} instead, the other rows are still evaluated, and '
        "the command ends with exit code 2 and one stderr line naming the refused rows",
    )
    add_engine_argument(p)
    p.add_argument("--no-tangent", action="store_true", help="skip the tangent A")
    p.add_argument(
        "--kinematics",
        choices=KINEMATICS,
        default="affine",
        help="affine (Taylor, the default) or relaxed: relax at F = I from the file "
        "positions, then at each F from there (docs/theory.md §7; both engines)",
    )
    p.set_defaults(run=run)


def run(args) -> int:
    rve = read_rve_argument(args)
    if args.F_file is not None:
        F, rows, refused = read_deformations(args.F_file, rve.dimension)
    else:
        F, rows, refused = parse_deformation(args.F, rve.dimension)[None], None, {}
    lines = {}
    with make_engine(args.engine, rve, kinematics=args.kinematics) as engine:
        for m, res, k in _evaluate(engine, F, rows, args, refused):
            out = {
                "engine": engine.name,
                "energy": float(res.energy[k]),
                "P": res.first_piola[k].tolist(),
                "A": None if res.tangent is None else res.tangent[k].tolist(),
                "contacts": int(res.contacts[k]),
                "units": {"energy": PA, "P": PA, "A": PA},  # docs/theory.md, Units
            }
            if args.kinematics == "relaxed":
                out["kinematics"] = "relaxed"
                out["relaxation"] = _relaxation_report(engine, k)
            where = non_finite(out)
            if where is not None:  # refused as an F the engine cannot evaluate, not printed
                message = f"the {engine.name} engine's answer at this F is not finite ({where})"
                if rows is None:
                    raise InadmissibleState(message)
                refused[rows[m]] = message
                continue
            if rows is None:
                lines[0] = out
            else:
                lines[rows[m]] = {"row": rows[m], "F": F[m].tolist(), **out}
    for row, message in refused.items():
        lines[row] = {"row": row, "error": message}
    for row in sorted(lines):
        print_json(lines[row])
    if refused:
        bad = sorted(refused)
        first = bad[0]
        raise InputError(
            f"--F-file {args.F_file}: row{'s' if len(bad) > 1 else ''} "
            f"{', '.join(map(str, bad))} refused (row {first}: {refused[first]}); "
            "every other row is printed"
        )
    return 0


def _evaluate(engine, F, rows, args, refused):
    """``(m, result, k)`` for each F[m] the engine answers, found at index k of result
    (and of the engine's ``last_*`` arrays, read before the next evaluation).

    A batch is one engine call; when the engine refuses an F of an ``--F-file``,
    the rows are evaluated one by one and a refused row goes into ``refused``
    (row -> message) instead of stopping the others.
    """
    tangent = not args.no_tangent
    if len(F) == 0:
        return
    try:
        res = engine.evaluate(F, tangent=tangent)
    except (InputError, InadmissibleState):
        if rows is None:
            raise
    else:
        for m in range(len(F)):
            yield m, res, m
        return
    for m, row in enumerate(rows):
        try:
            one = engine.evaluate(F[m : m + 1], tangent=tangent)
        except (InputError, InadmissibleState) as exc:
            refused[row] = str(exc)
            continue
        yield m, one, 0


def _relaxation_report(engine, m: int) -> dict:
    """Newton iterations and rattlers of the relaxation at F = I and at F[m]."""
    start = engine.start
    return {
        "iterations": int(engine.last_iterations[m]),
        "rattlers": int(engine.last_rattlers[m]),
        "start_iterations": start.iterations,
        "start_rattlers": start.rattlers,
    }
