"""The 3D box problem (``benchmarks/box3d.py``) on 1 and on R ranks, Gauss points shared over
the ranks; and a bitwise comparison of the two runs' results.

    python benchmarks/bench_mpi_3d.py run --rve spheres.h5 [--n 4] [--engine native] OUT
    mpiexec -n 2 python benchmarks/bench_mpi_3d.py run --rve spheres.h5 [--n 4] OUT
    python benchmarks/bench_mpi_3d.py compare OUT1 OUT2      # exit 1 on any difference

A Python-level problem runs on several ranks as the CLI's runs do (docs/mpi.md, SPMD):
every rank makes the same macro solve, and the engine, wrapped by
``coupler.micro.state.distributed.distribute`` (``coupler.parallel.world()`` is the
communicator, None outside ``mpiexec``), evaluates only its rank's block of each batch
and gathers the rest (736 bytes per Gauss point in 3D: W, P, A, contacts).  Rank 0 writes
``OUT/row.json`` (wall time, the system's timings, ranks, the slowest / mean rank time of
the engine calls) and ``OUT/state.npz`` (u, F, P, A and the reactions of the last state),
both atomically.  The native engine runs one thread per rank; LAMMPS one instance per
rank on ``MPI.COMM_SELF``.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import sys
from pathlib import Path

import numpy as np

from coupler.atomic_files import write_bytes, write_text
from coupler.micro import make_engine
from coupler.micro.state.distributed import distribute
from coupler.parallel import rank, size, world
from coupler.rve import load_rve

FIELDS = ("u", "F", "P", "A", "reactions")


def run(out: Path, rve_path: str, n: int, engine_name: str) -> None:
    from box3d import solve_box

    comm = world()
    rve = load_rve(rve_path)
    options = {"threads": 1} if engine_name == "lammps" else {}
    with make_engine(engine_name, rve, **options) as local:
        local.evaluate(np.eye(3)[None])  # compile / start before the timed run
        engine = distribute(local, comm)
        result = solve_box(n, engine)
        state, system = result.pop("state"), result.pop("system")
        reactions = system.reactions(state)
    if rank(comm) != 0:
        return
    balance = [b for _, b in getattr(engine, "balance", [])]
    row = {
        "ranks": size(comm),
        "engine": engine_name,
        "particles": rve.n_particles,
        **{k: v for k, v in result.items() if k != "timings"},
        **{f"{k}_s": v for k, v in result.pop("timings").items()},
        "imbalance_mean": float(np.mean(balance)) if balance else 1.0,
        "load_average": os.getloadavg(),
    }
    out.mkdir(parents=True, exist_ok=True)
    r = state.response
    arrays = {"u": r.u, "F": r.F, "P": r.P, "A": r.A, "reactions": reactions}
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    write_bytes(out / "state.npz", buf.getvalue())
    write_text(out / "row.json", json.dumps(row, indent=1))
    print(json.dumps(row), flush=True)


def compare(a: Path, b: Path) -> int:
    """0 when every array of the two runs' ``state.npz`` is bitwise equal, else 1."""
    with np.load(a / "state.npz") as fa, np.load(b / "state.npz") as fb:
        diffs = [k for k in FIELDS if fa[k].tobytes() != fb[k].tobytes()]
        for k in FIELDS:
            print(f"{k}: {fa[k].shape} {'differs' if k in diffs else 'bitwise equal'}")
    return int(bool(diffs))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="what", required=True)
    r = sub.add_parser("run")
    r.add_argument("out", type=Path)
    r.add_argument("--rve", required=True, help="a 3D RVE file (spheres)")
    r.add_argument("--n", type=int, default=4, help="hexahedra per side")
    r.add_argument("--engine", default="native", choices=("native", "lammps"))
    c = sub.add_parser("compare")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    a = p.parse_args(argv)
    if a.what == "run":
        run(a.out, a.rve, a.n, a.engine)
        return 0
    return compare(a.a, a.b)


if __name__ == "__main__":
    sys.exit(main())
