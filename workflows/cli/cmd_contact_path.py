"""``twoscale contact path``: the frictional contact law of two discs along a prescribed path
(docs/friction.md, "The contact law along a path")."""

from __future__ import annotations

from pathlib import Path

from coupler.errors import InputError, TwoscaleError
from coupler.micro.contact import law as contact_law
from coupler.micro.contact.path import check_radii, read_path, run_path
from coupler.rve_model import check_kn
from workflows.cli.common import is_number, number, print_json, rolling_pair

CONVENTIONS = ("project", "lammps")


def register(groups) -> None:
    p = groups["contact"].add_parser(
        "path",
        help="the frictional contact law of two discs along a prescribed path (JSON; one line "
        "per later state)",
    )
    p.add_argument(
        "path",
        metavar="PATH.csv",
        help="CSV with the header xi,yi,thetai,xj,yj,thetaj and one state of the two discs a "
        "line: centres [m], rotations [rad]; the first line is the start (zero history), "
        "every later one an increment of the law",
    )
    p.add_argument("--radii", metavar="RI,RJ", required=True, help="the two radii [m]")
    p.add_argument("--kn", type=number, required=True, help="normal stiffness [N/m^2]")
    p.add_argument(
        "--kt",
        type=number,
        required=True,
        help=f"tangential stiffness [N/m^2], {contact_law.KT_RATIO[0]:g} to "
        f"{contact_law.KT_RATIO[1]:g} times kn",
    )
    p.add_argument(
        "--mu",
        type=number,
        required=True,
        help=f"friction coefficient, above 0 and at most {contact_law.MU_MAX:g}",
    )
    p.add_argument(
        "--rolling",
        metavar="KR,MUR",
        default=None,
        help="rolling resistance: stiffness KR [N/m^2] (as --kt, relative to kn) and "
        "coefficient MUR (above 0; the rolling torque is at most MUR fn R_eff), LAMMPS's "
        "'rolling sds KR 0 MUR' (default: none)",
    )
    p.add_argument(
        "--convention",
        choices=CONVENTIONS,
        default="project",
        help="project: the objective slip of docs/theory.md (34) (the default); lammps: "
        "LAMMPS's own arithmetic, one LAMMPS step per state",
    )
    p.add_argument(
        "--check-lammps",
        action="store_true",
        help="also run LAMMPS itself along the path and add its values ('lammps') and the "
        "deviation of each line ('deviation'); with --convention lammps, exit 1 where they "
        "differ beyond round-off",
    )
    p.set_defaults(run=run)


def run(args) -> int:
    radii = parse_radii(args.radii)
    law = frictional_law(args.kn, args.kt, args.mu, args.rolling)
    states = read_path(read_text(args.path), where=args.path)
    lines = run_path(states, radii, law, args.convention)
    failure = None
    if args.check_lammps:
        lines, failure = _with_lammps(lines, states, radii, law, args.convention)
    for k, line in enumerate(lines, start=1):
        print_json({"state": k, **line})
    if failure is not None:
        raise TwoscaleError(failure)
    return 0


def parse_radii(text: str) -> tuple[float, float]:
    """``--radii RI,RJ``: two positive finite numbers [m]."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2 or not all(is_number(p) for p in parts):
        raise InputError(f"--radii needs two comma-separated numbers RI,RJ, got {text!r}")
    try:
        return check_radii([float(p) for p in parts])
    except InputError as exc:
        raise InputError(f"--radii: {exc}") from None


def frictional_law(kn: float, kt: float, mu: float, rolling: str | None = None):
    """The :class:`ContactLaw` of ``--kn``, ``--kt``, ``--mu`` (frictional: ``mu > 0``) and
    ``--rolling KR,MUR``."""
    check_kn(kn, source="--kn")
    if not 0.0 < mu <= contact_law.MU_MAX:
        raise InputError(
            f"--mu must be above 0 and at most {contact_law.MU_MAX:g} (a frictional contact), "
            f"got {mu!r}"
        )
    kr, mur = rolling_pair(rolling)
    try:
        return contact_law.ContactLaw(kn=kn, mu=mu, kt=kt, kr=kr, mur=mur)
    except InputError as exc:
        message = str(exc)
        flag = "--kt" if message.startswith("kt ") else "--rolling"
        raise InputError(f"{flag}: {message}") from None


def read_text(path: str) -> str:
    """The text of the path file, or a one-line InputError."""
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{path}: is a folder, not a path file")
    if not p.is_file():
        raise InputError(f"{path}: no such file")
    try:
        return p.read_bytes().decode("utf-8-sig")
    except OSError as exc:
        raise InputError(f"{path}: cannot read it ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a CSV text file") from None


def _with_lammps(lines, states, radii, law, convention):
    """The lines with LAMMPS's values and the deviations; the failure message where the
    LAMMPS convention deviates beyond round-off (None otherwise)."""
    from coupler.validation import contact_path as lmp_path

    theirs = lmp_path.lammps_path(states, radii, law)
    rows = lmp_path.deviations(lines, theirs, radii)
    out = [
        {**ours, "lammps": lammps, "deviation": row}
        for ours, lammps, row in zip(lines, theirs, rows, strict=True)
    ]
    failure = None
    largest, where = lmp_path.worst(rows)
    if convention == "lammps" and largest > lmp_path.ROUND_OFF:
        failure = (
            f"the LAMMPS convention deviates from LAMMPS by {largest:.3g} of the force scale at "
            f"state {where + 1} (round-off: {lmp_path.ROUND_OFF:g})"
        )
    return out, failure
