"""``twoscale rve convert IN OUT``: an RVE from HDF5 to a LAMMPS data file, or back."""

from __future__ import annotations

from coupler.errors import InputError
from workflows.cli.common import add_rve_arguments, print_json, read_rve_argument, writable_file

HDF5_SUFFIXES = (".h5", ".hdf5")


def register(groups) -> None:
    p = groups["rve"].add_parser(
        "convert",
        help="convert an RVE between HDF5 and a LAMMPS data file (read and written by LAMMPS)",
    )
    add_rve_arguments(p, "input")
    p.add_argument("output", help="output file (.h5/.hdf5: HDF5; any other name: LAMMPS data)")
    p.add_argument(
        "--to",
        choices=("hdf5", "lammps"),
        default=None,
        help="output format (default: from the output's name)",
    )
    p.set_defaults(run=run)


def run(args) -> int:
    from coupler.provenance import file_sha256

    to = args.to or ("hdf5" if args.output.lower().endswith(HDF5_SUFFIXES) else "lammps")
    if to == "lammps" and args.output.lower().endswith(HDF5_SUFFIXES):
        raise InputError(f"OUT {args.output}: a LAMMPS data file should not be named .h5")
    rve = read_rve_argument(args, "input")  # a bad input fails before anything is made
    writable_file(args.output, "OUT")
    if to == "hdf5":
        from coupler.rve import save_rve

        path = save_rve(rve, args.output)
    else:
        from coupler.lammps.data import write_lammps_data

        path = write_lammps_data(rve, args.output)
    print_json(
        {
            "input": args.input,
            "output": str(path),
            "format": to,
            "particles": rve.n_particles,
            "dimension": rve.dimension,
            "kn": rve.kn,
            "sha256": file_sha256(path),
        }
    )
    return 0
