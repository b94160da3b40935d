"""Run under ``mpiexec -n R``: the distributed engine against this rank's serial engine.

Prints one JSON line from rank 0: for each case, whether every rank's gathered
response equals the serial one bitwise, and what each rank raised.
Usage: ``mpiexec -n 2 python tests/mpi_engine_script.py native|lammps``.
"""

import json
import sys

import numpy as np
from mpi4py import MPI

from coupler.micro import make_engine
from coupler.micro.state.distributed import DistributedEngine
from coupler.rve import example_rve_path, load_rve

FIELDS = ("energy", "first_piola", "tangent", "contacts")


def same(a, b) -> bool:
    return all(
        (getattr(a, k) is None and getattr(b, k) is None)
        or (
            getattr(a, k).dtype == getattr(b, k).dtype
            and getattr(a, k).shape == getattr(b, k).shape
            and getattr(a, k).tobytes() == getattr(b, k).tobytes()
        )
        for k in FIELDS
    )


def main(name: str) -> None:
    comm = MPI.COMM_WORLD
    rve = load_rve(example_rve_path())
    rng = np.random.default_rng(7)
    F = np.eye(2) + 0.03 * rng.standard_normal((41, 2, 2))
    serial = make_engine(name, rve)
    dist = DistributedEngine(make_engine(name, rve), comm)
    out = {}
    out["batch"] = same(serial.evaluate(F), dist.evaluate(F))
    out["stress_only"] = same(serial.evaluate(F, tangent=False), dist.evaluate(F, tangent=False))
    dist.rebalance()  # blocks from the measured cost of the calls above
    out["rebalanced_bounds"] = dist.bounds(len(F)).tolist()
    out["rebalanced"] = same(serial.evaluate(F[::-1]), dist.evaluate(F[::-1]))
    out["single_F"] = same(serial.evaluate(F[3]), dist.evaluate(F[3]))
    # an F only the last rank's block holds, that the engine refuses: every rank raises
    bad = F.copy()
    bad[-1] = np.diag([1.0, 1e-9])  # "F[40] (det F = 1e-09) is too extreme ..."
    try:
        serial.evaluate(bad)
        serial_error = None
    except Exception as exc:
        serial_error = [type(exc).__name__, str(exc)]
    try:
        dist.evaluate(bad)
        error = None
    except Exception as exc:
        error = [type(exc).__name__, str(exc)]
    out["serial_error"] = serial_error
    out["errors"] = comm.gather(error)
    out["after_error"] = same(serial.evaluate(F), dist.evaluate(F))
    results = comm.gather(out)
    if comm.Get_rank() == 0:
        print(json.dumps({"ranks": comm.Get_size(), "results": results}))


if __name__ == "__main__":
    main(sys.argv[1])
