"""The measured terms of the MPI cost model (docs/mpi.md, "Cost model"); JSON lines.

    python benchmarks/bench_cost_model.py macro [--refine 1,2,4,8]
    python benchmarks/bench_cost_model.py macro3d [--sizes 2,4,8,12] [--rve spheres.h5]
    mpiexec -n 2 python benchmarks/bench_cost_model.py gather [--points 1520,10000,100000]
                                                              [--dimension 3]

``macro``: the slope (example RVE, native engine: the micro part is cheap, so the macro
part shows) with every mesh division times ``refine``, gravity plus one footing step;
per Newton iteration the assembly and the sparse solve [s] against the unknowns, and
the micro time per Gauss-point evaluation (a run that stops before full load, as the
finest mesh does in one step, is timed all the same: ``status``).  This part is serial
and is repeated on every rank of an MPI run (docs/mpi.md: SPMD).

``macro3d``: the same terms in 3D, on the box problem of docs/3d.md
(``benchmarks/box3d.py``: n x n x n hexahedra, 8 Gauss points each, gravity and a 0.1 %
compression in two steps) with an RVE of spheres (``--rve``, default 64 spheres packed by
LAMMPS, seed 1) and the native engine.

``gather``: the communication of one engine call of the distributed engine
(``coupler/micro/state/distributed.py``: one allgather of status and time, four Allgatherv
of W, P, A and the contact counts, 176 bytes per Gauss point) over a batch of M Gauss
points, with a local engine that answers at once (so the time is the communication and
the split alone); best of ``--repeats``, rank 0 prints.  ``--dimension 3``: the 3D
responses, 736 bytes per Gauss point (W, P 3x3, A 3x3x3x3, contacts).
"""

from __future__ import annotations

import argparse
import json
import resource
import time

import numpy as np

from coupler.errors import ConvergenceError
from coupler.micro.engine import MicroResponse
from coupler.rve import load_rve


def macro_row(refine: int) -> dict:
    from coupler.micro import make_engine
    from workflows.scenes.slope.mesh import slope_mesh
    from workflows.scenes.slope.problem import slope_system
    from workflows.scenes.slope.run import run_slope
    from workflows.scenes.slope.scene import DEFAULTS, load_scene

    m = DEFAULTS["mesh"]
    overrides = {
        "solver.engine": "native",
        "crosscheck.sample": 0,
        "loading.footing_steps": 1,
        "material.rve": "example",
        "mesh.crest": [n * refine for n in m["crest"]],
        "mesh.embankment_rows": m["embankment_rows"] * refine,
        "mesh.foundation_rows": m["foundation_rows"] * refine,
        "mesh.toe_columns": m["toe_columns"] * refine,
    }
    scene = load_scene(None, overrides)
    sm = slope_mesh(scene.geometry, scene.divisions)
    with make_engine("native", load_rve(scene.rve_path)) as eng:
        unknowns = slope_system(sm, eng, rho=1.0, gravity=1.0, force=1.0).n_unknowns
    try:
        run = run_slope(scene, progress=lambda line: None)
    except ConvergenceError as exc:  # per-iteration costs are measured all the same
        run = exc.run
    t = run.timings
    # every Newton iteration evaluates the tangent at every Gauss point once, also those
    # of a sub-increment that was cut (which the converged steps' records leave out)
    its = run.evaluations["tangent"] // (4 * len(sm.cells))
    evaluations = sum(run.evaluations.values())
    return {
        "part": "macro",
        "refine": refine,
        "elements": len(sm.cells),
        "gauss_points": 4 * len(sm.cells),
        "unknowns": int(unknowns),
        "iterations": its,
        "assembly_s_per_iteration": t["assembly"] / its,
        "solve_s_per_iteration": t["solve"] / its,
        "micro_us_per_gp": 1e6 * t["micro"] / evaluations,
        "total_s": t["total"],
        "status": run.status,
        # the process's peak so far (the rows run from coarse to fine): what one rank holds
        "max_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
    }


def macro3d_row(n: int, engine) -> dict:
    """Per-iteration assembly and solve [s] and micro cost per Gauss point [us] of the 3D
    box problem on n**3 hexahedra (module docstring)."""
    from box3d import solve_box

    run = solve_box(n, engine)
    t, its = run["timings"], run["iterations"]
    return {
        "part": "macro3d",
        "elements": run["elements"],
        "gauss_points": run["gauss_points"],
        "unknowns": run["unknowns"],
        "particles": engine.rve.n_particles,
        "iterations": its,
        "assembly_s_per_iteration": t["assembly"] / its,
        "solve_s_per_iteration": t["solve"] / its,
        "micro_us_per_gp": 1e6 * t["micro"] / run["evaluations"],
        "total_s": run["wall_s"],
        "status": "completed",
        "max_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
    }


def bytes_per_gauss_point(d: int) -> int:
    """Bytes one Gauss point's response takes in the gathers: W, P (d x d), A (d^4) as
    float64 and the contact count as int64 (2D 176, 3D 736)."""
    return 8 * (1 + d**2 + d**4 + 1)


class _Instant:
    """A local engine that answers at once: zeros of the right shapes."""

    name = "instant"

    def __init__(self, dimension: int = 2):
        self.rve = None  # no RVE: the distributed engine takes ``dimension``
        self.dimension = dimension

    def evaluate(self, F, *, tangent=True):
        m, d = len(F), self.dimension
        A = np.zeros((m, d, d, d, d)) if tangent else None
        return MicroResponse(np.zeros(m), np.zeros((m, d, d)), A, np.zeros(m, dtype=np.int64))

    def close(self):
        pass


def gather_rows(points, repeats: int, dimension: int = 2):
    from mpi4py import MPI

    from coupler.micro.state.distributed import DistributedEngine

    comm = MPI.COMM_WORLD
    eng = DistributedEngine(_Instant(dimension), comm)
    for m in points:
        F = np.repeat(np.eye(dimension)[None], m, axis=0)
        best = np.inf
        for _ in range(repeats):
            comm.Barrier()
            t0 = time.perf_counter()
            eng.evaluate(F, tangent=True)
            best = min(best, comm.allreduce(time.perf_counter() - t0, op=MPI.MAX))
        if comm.Get_rank() == 0:
            yield {
                "part": "gather",
                "dimension": dimension,
                "ranks": comm.Get_size(),
                "gauss_points": m,
                "bytes_per_rank": bytes_per_gauss_point(dimension) * m,
                "seconds": best,
                "us_per_gp": 1e6 * best / m,
            }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("part", choices=("macro", "macro3d", "gather"))
    p.add_argument("--refine", default="1,2,4,8")
    p.add_argument("--sizes", default="2,4,8,12", help="macro3d: hexahedra per side")
    p.add_argument("--rve", default=None, help="macro3d: a 3D RVE file (default: pack 64)")
    p.add_argument("--dimension", type=int, default=2, choices=(2, 3), help="gather")
    p.add_argument("--points", default="1520,10000,100000")
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    if args.part == "macro":
        for r in (int(x) for x in args.refine.split(",")):
            print(json.dumps(macro_row(r)), flush=True)
    elif args.part == "macro3d":
        from coupler.micro.affine.native import NativeEngine

        if args.rve:
            rve = load_rve(args.rve)
        else:
            from rve_gen.packing import generate_rve

            rve = generate_rve(64, seed=1, dimension=3)
        engine = NativeEngine(rve)
        engine.evaluate(np.eye(3)[None])  # compile before the timed runs
        for n in (int(x) for x in args.sizes.split(",")):
            print(json.dumps(macro3d_row(n, engine)), flush=True)
    else:
        points = [int(x) for x in args.points.split(",")]
        for row in gather_rows(points, args.repeats, args.dimension):
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
