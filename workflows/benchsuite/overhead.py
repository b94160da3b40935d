"""The LAMMPS engine's time over a bare loop of the same LAMMPS work (same instance, same run).

The bare loop is ``change_box`` with the same box, the same positions
written, ``run 0 post no`` and the virial pressure read: what any LAMMPS
evaluation of P needs.  The engine adds the box reduction, the neighbour-list
sums for W and A and the conversions.  The loops alternate trial by trial
(:func:`~workflows.benchsuite.timing.interleaved_times`).
"""

from __future__ import annotations

import numpy as np

from coupler.lammps.box import lammps_boxes
from coupler.micro import make_engine
from coupler.micro.affine.lammps_kernels import place_affine_at
from workflows.benchsuite.timing import interleaved_times


def bare_loop(engine, F: np.ndarray):
    """The LAMMPS work of ``engine.evaluate(F)`` alone, as a closure (module docstring)."""
    boxes = lammps_boxes(F, engine.rve.cell)
    lmp = engine.box.lmp
    ptr = engine.box.pointers
    run = engine.box.run_commands[0]
    cmds = [engine.box.box_commands(h)[0] for h in boxes.h]
    minv = boxes.cell_map_inverse.astype(float)
    n = engine.rve.n_particles

    def loop():
        for m in range(len(F)):
            lmp.command(cmds[m])
            place_affine_at(
                engine.box.fractional, minv[m], boxes.h[m], n, ptr.atom(b"x"), ptr.atom(b"id")
            )
            lmp.command(run)
            ptr.compute_vector(b"p", 6)

    return loop


def overhead_row(rve, F: np.ndarray, trials: int = 15) -> dict:
    """Engine vs bare LAMMPS vs native per evaluation [us] on the batch ``F``."""
    with make_engine("lammps", rve, threads=1) as lmp_engine, make_engine("native", rve) as native:
        t = interleaved_times(
            {
                "bare": bare_loop(lmp_engine, F),
                "tangent": lambda: lmp_engine.evaluate(F, tangent=True),
                "stress": lambda: lmp_engine.evaluate(F, tangent=False),
                "native": lambda: native.evaluate(F, tangent=True),
            },
            trials,
        )
    per = {k: 1e6 * min(v) / len(F) for k, v in t.items()}
    return {
        "engine": "lammps",
        "particles": rve.n_particles,
        "batch": len(F),
        "overhead_ratio": per["tangent"] / per["bare"],
        "overhead_ratio_stress": per["stress"] / per["bare"],
        "us_per_eval_bare": per["bare"],
        "us_per_eval_tangent": per["tangent"],
        "us_per_eval_stress": per["stress"],
        "us_per_eval_native": per["native"],
        "native_speedup": per["tangent"] / per["native"],
    }
