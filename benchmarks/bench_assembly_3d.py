"""The 3D tangent assembly (docs/theory.md (21)): the one einsum of the 2D path against the
two-step contraction of the 3D path, on n x n x n hexahedra; a table and a JSON file.

    python benchmarks/bench_assembly_3d.py [--sizes 2,4,6,8] [--repeats 5] [--newton]
                                           [--rve spheres64.h5] [--json out.json]

``contraction`` rows: the element tangents of a random A (ne, 8, 3, 3, 3, 3) by
``np.einsum("eqaJ,eqiJkL,eqbL,eq->eaibk")`` (``einsum_s``) and by
:func:`coupler.macro.assembly.hexahedral_element_stiffness` (``two_step_s``), best of
``--repeats``, their largest difference over the largest entry, and the whole
``stiffness()`` (element tangents and the sparse matrix, ``stiffness_s``).

``--newton`` rows: the compression of docs/3d.md (``benchmarks/box3d.py``: rollers,
gravity, P(I) N, the top pushed down by 0.1 % in two steps) solved once with each
contraction (the einsum put in place of the two-step one for the ``einsum`` rows), with
the system's timings (micro; assembly: f_int, K and the reduction; solve) and the largest
difference of the final displacements.  The RVE: ``--rve`` (an RVE file) or 64 spheres
packed by LAMMPS (seed 1).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from coupler.atomic_files import write_text
from coupler.macro import assembly
from coupler.macro.kinematics import gauss_gradients
from coupler.macro.mesh import box


def einsum_element_stiffness(grad, A, weight):
    """The 2D path's one einsum of (21), applied to hexahedra (the reference)."""
    return np.einsum("eqaJ,eqiJkL,eqbL,eq->eaibk", grad, A, grad, weight)


def best_time(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def contraction_row(n: int, repeats: int) -> dict:
    gg = gauss_gradients(box((1.0, 1.0, 1.0), (n, n, n)).mesh)
    A = np.random.default_rng(0).standard_normal(gg.shape + (3,) * 4)
    ref = einsum_element_stiffness(gg.grad, A, gg.weight)
    new = assembly.hexahedral_element_stiffness(gg.grad, A, gg.weight)
    t_ref = best_time(lambda: einsum_element_stiffness(gg.grad, A, gg.weight), repeats)
    t_new = best_time(lambda: assembly.hexahedral_element_stiffness(gg.grad, A, gg.weight), repeats)
    return {
        "part": "contraction",
        "elements": n**3,
        "gauss_points": 8 * n**3,
        "einsum_s": t_ref,
        "two_step_s": t_new,
        "speedup": t_ref / t_new,
        "stiffness_s": best_time(lambda: assembly.stiffness(gg, A), repeats),
        "max_rel_difference": float(np.abs(new - ref).max() / np.abs(ref).max()),
    }


def newton_rows(n: int, engine) -> list[dict]:
    from box3d import solve_box

    rows, u = [], {}
    for label in ("einsum", "two_step"):
        kept = assembly.hexahedral_element_stiffness
        if label == "einsum":
            assembly.hexahedral_element_stiffness = einsum_element_stiffness
        try:
            run = solve_box(n, engine)
        finally:
            assembly.hexahedral_element_stiffness = kept
        u[label] = run.pop("state").response.u
        run.pop("system")
        timings = run.pop("timings")
        run.pop("evaluations")
        rows.append(
            {
                "part": "newton",
                "contraction": label,
                **run,
                **{f"{k}_s": v for k, v in timings.items()},
            }
        )
    diff = float(np.abs(u["einsum"] - u["two_step"]).max() / np.abs(u["einsum"]).max())
    for r in rows:
        r["u_max_rel_difference"] = diff
    return rows


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="2,4,6,8", help="elements per side")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--newton", action="store_true", help="also the Newton compression")
    p.add_argument("--rve", default=None, help="3D RVE file for --newton (default: pack 64)")
    p.add_argument("--json", default=None, help="write the rows to this JSON file")
    a = p.parse_args(argv)
    sizes = [int(s) for s in a.sizes.split(",")]
    rows = []
    print("elements  einsum [s]  two-step [s]  speed-up  stiffness() [s]  max rel diff")
    for n in sizes:
        r = contraction_row(n, a.repeats)
        rows.append(r)
        print(f"{r['elements']:8d}  {r['einsum_s']:10.4f}  {r['two_step_s']:12.4f}  "
              f"{r['speedup']:8.1f}  {r['stiffness_s']:15.4f}  {r['max_rel_difference']:.1e}",
              flush=True)  # fmt: skip
    if a.newton:
        from coupler.micro.affine.native import NativeEngine

        if a.rve:
            from coupler.rve import load_rve

            rve = load_rve(a.rve)
        else:
            from rve_gen.packing import generate_rve

            rve = generate_rve(64, seed=1, dimension=3)
        engine = NativeEngine(rve)
        engine.evaluate(np.eye(3)[None])  # compile before the timed runs
        print("elements  contraction  iterations  wall [s]  micro [s]  assembly [s]  solve [s]"
              "  u rel diff")  # fmt: skip
        for n in sizes:
            for r in newton_rows(n, engine):
                rows.append(r)
                print(f"{r['elements']:8d}  {r['contraction']:11s}  {r['iterations']:10d}  "
                      f"{r['wall_s']:8.2f}  {r['micro_s']:9.2f}  {r['assembly_s']:12.2f}  "
                      f"{r['solve_s']:9.2f}  {r['u_max_rel_difference']:.1e}",
                      flush=True)  # fmt: skip
    if a.json:
        write_text(a.json, json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
