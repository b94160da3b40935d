"""``twoscale rve eval``: the homogenised response of one RVE to one F, or to a file of F."""

from __future__ import annotations

import numpy as np

from coupler.errors import InadmissibleState, InputError
from coupler.micro import KINEMATICS, make_engine
from coupler.units import PA
from workflows.cli.common import (
    add_engine_argument,
    add_friction_arguments,
    add_rve_arguments,
    integer,
    non_finite,
    parse_deformation,
    print_json,
    read_deformations,
    read_law,
    read_rve_argument,
    read_substeps,
)

#: the most sub-steps of ``--steps``
MAX_STEPS = 10_000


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
    add_friction_arguments(p)
    p.add_argument(
        "--steps",
        type=integer,
        default=1,
        metavar="N",
        help="relaxed: go from F = I to each F along a straight path in N sub-steps, each "
        "committed (the frictional response depends on the path; default 1)",
    )
    p.set_defaults(run=run)


def run(args) -> int:
    if not 1 <= args.steps <= MAX_STEPS:
        raise InputError(f"--steps: must be between 1 and {MAX_STEPS}, got {args.steps}")
    if args.steps > 1 and args.kinematics != "relaxed":
        raise InputError("--steps: sub-steps need --kinematics relaxed (affine F is path free)")
    rve = read_rve_argument(args)
    law = read_law(args, rve, args.kinematics)
    substeps = read_substeps(args, law)
    if args.F_file is not None:
        F, rows, refused = read_deformations(args.F_file, rve.dimension)
    else:
        F, rows, refused = parse_deformation(args.F, rve.dimension)[None], None, {}
    lines = {}
    with make_engine(
        args.engine, rve, kinematics=args.kinematics, law=law, substeps=substeps
    ) as engine:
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
            if law is not None:
                out["contact_law"] = law.as_dict()
                out["sliding"] = int(engine.last_sliding[k])
                out["dissipation"] = float(res.dissipation[k]) / rve.volume
                out["units"]["dissipation"] = PA  # work per unit volume over the path
            if args.steps > 1:
                out["steps"] = args.steps
            if substeps > 1:
                out["substeps"] = substeps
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

    A batch is one engine call per sub-step (:func:`_path`); when the engine refuses an F
    of an ``--F-file``, the rows are evaluated one by one, each from the start, and a
    refused row goes into ``refused`` (row -> message) instead of stopping the others.
    """
    tangent = not args.no_tangent
    if len(F) == 0:
        return
    try:
        res = _path(engine, F, args.steps, tangent)
    except (InputError, InadmissibleState):
        if rows is None:
            raise
    else:
        for m in range(len(F)):
            yield m, res, m
        return
    for m, row in enumerate(rows):
        try:
            one = _path(engine, F[m : m + 1], args.steps, tangent)
        except (InputError, InadmissibleState) as exc:
            refused[row] = str(exc)
            continue
        yield m, one, 0


class _PathResponse:
    """The response at the end of a path, with the work dissipated along it [J/m]."""

    def __init__(self, res, dissipation):
        self.energy, self.first_piola, self.tangent = res.energy, res.first_piola, res.tangent
        self.contacts = res.contacts
        self.dissipation = dissipation


def _path(engine, F, steps: int, tangent: bool):
    """The response at F (M, d, d) reached from the start along ``I + (k/steps)(F - I)``,
    k = 1..steps, each sub-step committed but the last (a path-dependent engine), every
    Gauss point from the engine's start (its committed states are reset first)."""
    store = getattr(engine, "store", None)
    if store is not None:
        store.restore([])  # every Gauss point back at the start (rows evaluated one by one)
    eye = np.eye(F.shape[1])
    dissipation = np.zeros(len(F))
    for k in range(1, steps + 1):
        Fk = eye + (k / steps) * (F - eye) if k < steps else F
        res = engine.evaluate(Fk, tangent=tangent and k == steps)
        dissipation = dissipation + getattr(engine, "last_dissipation", np.zeros(len(F)))
        if k < steps:
            engine.commit()
    return _PathResponse(res, dissipation)


def _relaxation_report(engine, m: int) -> dict:
    """Newton iterations and rattlers of the relaxation at F = I and at F[m]."""
    start = engine.start
    return {
        "iterations": int(engine.last_iterations[m]),
        "rattlers": int(engine.last_rattlers[m]),
        "start_iterations": start.iterations,
        "start_rattlers": start.rattlers,
    }
