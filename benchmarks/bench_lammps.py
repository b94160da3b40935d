"""Overhead of the LAMMPS engine over bare LAMMPS, and its speed against the native engine.

    python benchmarks/bench_lammps.py [--particles 700] [--batch 40] [--trials 15]

Prints one JSON object.  ``overhead_ratio`` is the engine's time per
evaluation (``evaluate`` with tangent, a batch of slope-like F) divided by a
bare loop of the same LAMMPS work in the same instance and the same run:
``change_box`` with the same box, the same positions written, ``run 0 post
no`` and the virial pressure read (what any LAMMPS evaluation of P needs).
``overhead_ratio_stress`` is the same without the tangent.  The two loops
alternate and each keeps its best trial, so a shared, noisy machine affects
both alike.  ``native_speedup`` is LAMMPS time per evaluation over native
time per evaluation (same batch, tangent).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from bench_micro import make_rve, slope_like_batch

from coupler.micro import make_engine
from coupler.micro.lammps_kernels import place_affine_at


def bare_loop(engine, F):
    """The LAMMPS work of ``engine.evaluate(F)`` alone, as a closure (module docstring)."""
    from coupler.micro.lammps_box import lammps_boxes

    boxes = lammps_boxes(F, engine.rve.cell)
    lmp = engine._lmp
    ptr = engine._pointers
    run = engine._run_commands[0]
    cmds = [
        engine._box.render_commands(lx=float(h[0, 0]), ly=float(h[1, 1]), xy=float(h[0, 1]))[0]
        for h in boxes.h
    ]
    minv = boxes.cell_map_inverse.astype(float)
    n = engine.rve.n_particles

    def loop():
        for m in range(len(F)):
            lmp.command(cmds[m])
            place_affine_at(
                engine._fractional, minv[m], boxes.h[m], n, ptr.atom(b"x"), ptr.atom(b"id")
            )
            lmp.command(run)
            ptr.compute_vector(b"p", 6)

    return loop


def best_of(fns: dict, trials: int) -> dict:
    """Best wall time of each callable, the callables alternating trial by trial."""
    best = {k: np.inf for k in fns}
    for fn in fns.values():
        fn()  # warm-up
    for _ in range(trials):
        for k, fn in fns.items():
            t = time.perf_counter()
            fn()
            best[k] = min(best[k], time.perf_counter() - t)
    return best


def overhead_row(rve, batch: int = 40, trials: int = 15) -> dict:
    """The ``overhead_ratio`` row for one RVE (module docstring)."""
    F = slope_like_batch(batch)
    with make_engine("lammps", rve) as lmp_engine, make_engine("native", rve) as native:
        t = best_of(
            {
                "bare": bare_loop(lmp_engine, F),
                "tangent": lambda: lmp_engine.evaluate(F, tangent=True),
                "stress": lambda: lmp_engine.evaluate(F, tangent=False),
                "native": lambda: native.evaluate(F, tangent=True),
            },
            trials,
        )
    per = {k: 1e6 * v / batch for k, v in t.items()}
    return {
        "engine": "lammps",
        "particles": rve.n_particles,
        "batch": batch,
        "overhead_ratio": per["tangent"] / per["bare"],
        "overhead_ratio_stress": per["stress"] / per["bare"],
        "us_per_eval_bare": per["bare"],
        "us_per_eval_tangent": per["tangent"],
        "us_per_eval_stress": per["stress"],
        "us_per_eval_native": per["native"],
        "native_speedup": per["tangent"] / per["native"],
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--particles", type=int, default=700)
    p.add_argument("--batch", type=int, default=40)
    p.add_argument("--trials", type=int, default=15)
    a = p.parse_args(argv)
    print(json.dumps(overhead_row(make_rve(a.particles), a.batch, a.trials)))


if __name__ == "__main__":
    main()
