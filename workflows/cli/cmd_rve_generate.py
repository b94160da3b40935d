"""``twoscale rve generate``: one jammed periodic RVE from a grain size distribution (LAMMPS)."""

from __future__ import annotations

import math
import sys

from coupler.errors import InputError
from coupler.provenance import file_sha256, provenance
from coupler.rve_model import check_kn
from coupler.units import PA
from workflows.cli.common import integer, number, print_json, writable_file

MAX_PARTICLES = 100_000
"""Largest ``--particles`` accepted.  Generation time grows faster than N (the FIRE
relaxations near jamming slow down with size): ~30 s CPU at 2800 discs
(docs/generation.md, section 5), so 1e5 is already hours; larger N is most likely a typo."""


def register(groups) -> None:
    p = groups["rve"].add_parser(
        "generate", help="pack N discs in LAMMPS at confining pressure p0 -> RVE file (HDF5)"
    )
    p.add_argument(
        "--particles",
        type=integer,
        required=True,
        metavar="N",
        help=f"number of discs, 2..{MAX_PARTICLES} (generation time grows faster than N: "
        f"~30 s at 2800, hours near the cap)",
    )
    p.add_argument(
        "--seed",
        type=integer,
        required=True,
        metavar="S",
        help="random seed (same seed, same file bit for bit)",
    )
    p.add_argument(
        "--p0",
        type=number,
        default=None,
        metavar="P",
        help="confining pressure [Pa; 2D per unit thickness] "
        "(default: 2D 1e-3 kn = 28 kPa; 3D 100 kPa at the default kn, scaled with kn)",
    )
    p.add_argument(
        "--kn",
        type=number,
        default=None,
        help="contact stiffness [2D: N/m^2, force per thickness per overlap; 3D: N/m] "
        "(default: 2D 2.8e7, the paper's; 3D 1e5, linearised Hertz for quartz sand)",
    )
    p.add_argument(
        "--psd",
        default=None,
        metavar="CURVE.csv",
        help="sieve curve: lines 'aperture_mm,passing_percent' "
        "(default: built-in ASTM C778 graded quartz sand)",
    )
    p.add_argument(
        "--dimension",
        type=integer,
        choices=(2, 3),
        default=2,
        help="2: discs (the paper's case, default); 3: spheres in a cubic cell",
    )
    p.add_argument("-o", "--output", required=True, metavar="RVE.h5", help="output file")
    p.set_defaults(run=run)


def run(args) -> int:
    from rve_gen.packing import generate_rve, save_generated
    from rve_gen.psd import load_sieve_curve

    if not 2 <= args.particles <= MAX_PARTICLES:
        raise InputError(
            f"--particles must be an integer >= 2 and <= {MAX_PARTICLES} "
            f"(generation time grows faster than N), got {args.particles}"
        )
    if args.p0 is not None and not (math.isfinite(args.p0) and args.p0 > 0):
        raise InputError(f"--p0 must be a positive finite number, got {args.p0}")
    if args.kn is not None:
        check_kn(args.kn, source="--kn")
    if not args.output.endswith((".h5", ".hdf5")):
        raise InputError(f"-o {args.output}: the RVE file must end in .h5 or .hdf5")
    writable_file(args.output)
    psd = load_sieve_curve(args.psd) if args.psd else None
    rve = generate_rve(
        args.particles,
        seed=args.seed,
        p0=args.p0,
        psd=psd,
        kn=args.kn,
        dimension=args.dimension,
        progress=lambda msg: print(msg, file=sys.stderr, flush=True),
    )
    path = save_generated(rve, args.output)
    m = rve.metadata
    keys = (
        "seed",
        "psd_name",
        "p0",
        "pressure_lammps",
        "pressure_theory",
        "packing_fraction",
        "contacts",
        "coordination_number",
        "rattlers",
        "residual",
        "time_taken_s",
    )
    out = {"file": str(path), "particles": rve.n_particles, **{k: m[k] for k in keys}}
    out["units"] = {"p0": PA, "pressure_lammps": PA, "pressure_theory": PA, "time_taken_s": "s"}
    print_json({**out, "sha256": file_sha256(path), "provenance": provenance()})
    return 0
