"""Measurements that need a fresh process, run as ``python -m workflows.benchsuite.fresh``.

``cost``: per-Gauss-point cost of one engine on recorded batches, with the
cost of the first call (engine start, numba JIT or cache load, LAMMPS
start-up) reported apart.  ``relaxed``: one relaxed evaluation per Gauss point
from a committed state (``relaxed.py``).  ``friction``: the frictional relaxed RVE, the
frictionless one on the same protocol, or LAMMPS's fixed-state cross-check
(``friction.py``).  ``pool``: one LAMMPS instance against a pool of N (``pool.py``).
``order``: LAMMPS before and after a native evaluation in one process, for either
load order (issue 10: numba's OpenMP pool shares LAMMPS's runtime once LAMMPS is
loaded first).

Each prints one JSON object on stdout; :func:`run_fresh` starts one and
returns it.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

import numpy as np

from workflows.benchsuite.batches import load_batches
from workflows.benchsuite.timing import time_range, trial_times


def run_fresh(*args: str, timeout: float = 1800.0) -> dict:
    """Run this module with ``args`` in a new interpreter; its JSON output."""
    cmd = [sys.executable, "-m", "workflows.benchsuite.fresh", *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        tail = " ".join(proc.stderr.strip().splitlines()[-1:])
        raise RuntimeError(f"benchmark process {' '.join(args[:1])} failed: {tail}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _engine(name: str, rve_path: str, **options):
    from coupler.micro import make_engine
    from coupler.rve import load_rve

    return make_engine(name, load_rve(rve_path), **options)


def per_gp(engine, F: np.ndarray, tangent: bool, trials: int) -> dict:
    """Range of the cost per Gauss point [us] of ``engine.evaluate(F, tangent=...)``."""
    times = trial_times(lambda: engine.evaluate(F, tangent=tangent), trials)
    return time_range(times, 1e6 / len(F))


def cost(args) -> dict:
    batches = load_batches(args.batches)
    t0 = time.perf_counter()
    engine = _engine(args.engine, args.rve)
    first_F = next(iter(batches.values()))
    engine.evaluate(first_F[:1], tangent=True)
    first = time.perf_counter() - t0
    out = {"engine": args.engine, "particles": engine.rve.n_particles, "first_call_s": first}
    rows = {}
    with engine:
        for label, F in batches.items():
            rows[label] = {
                "gauss_points": len(F),
                "us_per_gp_tangent": per_gp(engine, F, True, args.trials),
                "us_per_gp_stress": per_gp(engine, F, False, args.trials),
            }
    out["batches"] = rows
    return out


def order(args) -> dict:
    """LAMMPS per-GP cost before and after a native evaluation (module docstring)."""
    F = next(iter(load_batches(args.batches).values()))
    sample = F[: min(8, len(F))]
    out = {"first": args.first, "gauss_points": len(F)}
    if args.first == "native":
        native = _engine("native", args.rve)
        native.evaluate(F, tangent=True)  # the pool is launched before LAMMPS loads
        out["native_before"] = per_gp(native, F, True, args.trials)
        lammps = _engine("lammps", args.rve, threads=1)
    else:
        lammps = _engine("lammps", args.rve, threads=1)
    out["lammps_before"] = per_gp(lammps, F, True, args.trials)
    if args.first == "lammps":
        native = _engine("native", args.rve)
        out["native_before"] = per_gp(native, F, True, args.trials)  # after LAMMPS loaded
    native.evaluate(sample, tangent=False)  # what the slope's cross-check does
    native.evaluate(F, tangent=True)
    out["lammps_after"] = per_gp(lammps, F, True, args.trials)
    out["native_after"] = per_gp(native, F, True, args.trials)
    out["lammps_ratio"] = out["lammps_after"]["best"] / out["lammps_before"]["best"]
    out["native_ratio"] = out["native_after"]["best"] / out["native_before"]["best"]
    lammps.close()
    native.close()
    return out


def relaxed(args) -> dict:
    """Relaxed kinematics: ms per Gauss point from a committed state (benchsuite/relaxed.py)."""
    from workflows.benchsuite.relaxed import summary_row

    return summary_row(args.engine, args.rve, args.increment, args.directions, args.trials)


def friction(args) -> dict:
    """Frictional (or frictionless, ``--mu 0``) relaxed rows of the native engine, or the
    LAMMPS fixed-state cross-check row (``friction.py``): ``{"rows": [...]}``."""
    from workflows.benchsuite import friction as FR

    increments = [float(x) for x in args.increments.split(",")]
    if args.engine == "lammps":
        rows = [FR.lammps_row(args.rve, args.mu, args.kt, h, args.directions) for h in increments]
    else:
        rows = FR.native_rows(args.rve, args.mu, args.kt, increments, args.directions, args.trials)
    return {"rows": rows}


def pool(args) -> dict:
    """One LAMMPS instance against a pool on the batch's last F set (``pool.py``)."""
    from coupler.rve import load_rve
    from workflows.benchsuite.pool import pool_row

    F = list(load_batches(args.batches).values())[-1]
    return pool_row(load_rve(args.rve), F, args.trials, args.threads)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="python -m workflows.benchsuite.fresh")
    sub = p.add_subparsers(dest="mode", required=True)
    c = sub.add_parser("cost")
    c.add_argument("--engine", required=True)
    o = sub.add_parser("order")
    o.add_argument("--first", choices=("lammps", "native"), required=True)
    pl = sub.add_parser("pool")
    pl.add_argument("--threads", type=int, default=None)
    for q in (c, o, pl):
        q.add_argument("--rve", required=True)
        q.add_argument("--batches", required=True)
        q.add_argument("--trials", type=int, default=3)
    r = sub.add_parser("relaxed")
    r.add_argument("--engine", required=True)
    r.add_argument("--rve", required=True)
    r.add_argument("--increment", type=float, default=1e-4)
    r.add_argument("--directions", type=int, default=4)
    r.add_argument("--trials", type=int, default=2)
    f = sub.add_parser("friction")
    f.add_argument("--engine", choices=("native", "lammps"), required=True)
    f.add_argument("--rve", required=True)
    f.add_argument("--mu", type=float, default=0.5)
    f.add_argument("--kt", type=float, default=None)
    f.add_argument("--increments", default="1e-4,1e-3,1e-2")
    f.add_argument("--directions", type=int, default=16)
    f.add_argument("--trials", type=int, default=1)
    args = p.parse_args(argv)
    mode = {"cost": cost, "order": order, "relaxed": relaxed, "friction": friction, "pool": pool}
    mode = mode[args.mode]
    print(json.dumps(mode(args)))


if __name__ == "__main__":
    main()
