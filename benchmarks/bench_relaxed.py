"""Relaxed RVE: cost of one relaxation (with the tangent) per Gauss point; JSON lines.

    python benchmarks/bench_relaxed.py [--engine native|lammps] [--rve default | --particles N]
                                       [--increments 1e-4,1e-3,1e-2] [--directions 16]
                                       [--repeats 3]

Protocol (``workflows/benchsuite/relaxed.py``): the engine relaxes the RVE at F = I,
then at ``F_n = I + 1e-3 S`` (simple shear with volumetric compression) from there, the
state a macro step would have committed.  Each row relaxes from that state to
``F_n + h D`` (``D`` a unit direction, ``h`` the increment) including A_rel
(docs/theory.md (16)), one core.  Keys: engine, kinematics, particles, increment,
direction, ms (best of ``--repeats``), cpu_ms (process CPU time, less sensitive to
other load), newton (iterations), fire_steps, onset_iterations, warm_iterations,
warm_start (native), rattlers, contacts (a failed relaxation: ``"error"`` and
``"ms": null``).  Targets (issue 12), 700 discs, increment 1e-4:
native <= 5 ms, LAMMPS <= 50 ms.  ``--particles N`` generates the RVE as
``bench_micro.py`` does (``rve_gen.packing.generate_rve(N, seed=1)``).
"""

from __future__ import annotations

import argparse
import json

from coupler.rve import load_rve, resolve_rve
from workflows.benchsuite.relaxed import Relaxer, relaxed_rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--engine", choices=("native", "lammps"), default="native")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--rve", default="default")
    which.add_argument("--particles", type=int, default=None)
    p.add_argument("--increments", default="1e-4,1e-3,1e-2")
    p.add_argument("--directions", type=int, default=16)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    if args.particles is not None:
        from bench_micro import make_rve

        rve = make_rve(args.particles)
    else:
        rve = load_rve(resolve_rve(args.rve))
    relaxer = Relaxer(args.engine, rve)
    try:
        increments = [float(x) for x in args.increments.split(",")]
        for row in relaxed_rows(relaxer, increments, args.directions, args.repeats):
            if row["ms"] is not None:
                row["ms"], row["cpu_ms"] = round(row["ms"], 2), round(row["cpu_ms"], 2)
            print(json.dumps(row), flush=True)
    finally:
        relaxer.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
