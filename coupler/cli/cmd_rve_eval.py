"""``twoscale rve eval``: the homogenised response of one RVE to one F."""

from __future__ import annotations

from coupler.cli.common import add_engine_argument, parse_deformation, print_json
from coupler.micro import make_engine
from coupler.rve import load_rve


def register(groups) -> None:
    p = groups["rve"].add_parser("eval", help="evaluate W, P, A of an RVE under F (JSON)")
    p.add_argument("rve", help="RVE file (HDF5, or LAMMPS data with kn= in its title)")
    p.add_argument(
        "--F",
        required=True,
        metavar="F11,F12,F21,F22",
        help="deformation gradient, row-major (3D: nine values)",
    )
    add_engine_argument(p)
    p.add_argument("--no-tangent", action="store_true", help="skip the tangent A")
    p.set_defaults(run=run)


def run(args) -> int:
    rve = load_rve(args.rve)
    F = parse_deformation(args.F, rve.dimension)
    with make_engine(args.engine, rve) as engine:
        res = engine.evaluate(F, tangent=not args.no_tangent)
    out = {
        "engine": engine.name,
        "energy": float(res.energy[0]),
        "P": res.first_piola[0].tolist(),
        "A": None if res.tangent is None else res.tangent[0].tolist(),
        "contacts": int(res.contacts[0]),
    }
    print_json(out)
    return 0
