"""Micro-engine cost per Gauss point: one JSON object per line.

    python benchmarks/bench_micro.py [--engines native,lammps] [--sizes 70,350,700,2800]
                                     [--batches 1,1520] [--repeats 5] [--results results.h5]
                                     [--kinematics affine,relaxed] [--relaxed-batch 8]
                                     [--dimension 3 --rve-dir DIR] [--json rows.json]

Keys: engine, kinematics, dimension, particles, batch, us_per_gp_stress, us_per_gp_tangent
(microseconds per Gauss point, best of ``--repeats``), plus candidates (the
native engine's candidate-list length) and contacts_per_particle.  With the
LAMMPS engine, each size also gets the ``overhead_ratio`` row of
``bench_lammps.py`` (engine time per evaluation over a bare loop of the same
LAMMPS commands, same run) and the native/LAMMPS speed ratio.

RVEs: the LAMMPS generator (``rve_gen.packing.generate_rve``) when it is
available, else the jammed packings of ``rve_gen.jammed``; both give dense
packings with about two contacts per particle.  The batch imitates the slope:
F = R (I + G) with G ~ N(0, 0.02^2) per entry, rotations up to 5 degrees,
and one Gauss point in twenty compressed to sigma_min(F) = 0.8.

That batch is milder than the slope at full load (sigma_min down to 0.7,
rotations of a few degrees, Gauss points with no contact).  With
``--results`` (a slope run's ``results.h5``) every size and engine is also
timed on the recorded ``/steps/<kkk>/F`` of the dead-load, middle and last step
(rows with a ``recorded`` key); ``twoscale bench`` does the same in fresh
processes.

3D rows (``--dimension 3``, docs/3d.md "What it costs"): periodic sphere packings of
``rve_gen.packing.generate_rve(n, seed=--seed, dimension=3)`` (default 1); with
``--rve-dir`` each is generated once into ``DIR/spheres<n>.h5`` with its generation time in
``DIR/spheres<n>.json`` (a ``generation`` row), and read from there on later runs.  The 3D
batch is the 2D one's analogue: F = R (I + G), G ~ N(0, 0.02^2) per entry, R a rotation
about a random axis by up to 5 degrees, one Gauss point in twenty R diag(1, 1, 0.8).  The
LAMMPS rows' ``native_speedup`` (LAMMPS over native time, same batch, same run,
interleaved trials) is the native/LAMMPS ratio.  ``--json`` also writes every row to one
JSON file (atomically).

Relaxed rows (``--kinematics relaxed``, docs/relaxed.md): the engine's Gauss points
are committed at ``F_n = I + 1e-3 S`` (relaxed at I, then at F_n), and one macro
iteration is timed: each Gauss point relaxes from its committed state to
``F_n + 1e-4 D_m`` (D_m unit directions from a fixed seed) with P and A, over the
engine's threads (``threads``).  Extra keys: increment, newton_mean, newton_max
(Newton iterations per RVE solve), fire_steps_max, threads.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from coupler.micro import make_engine
from coupler.tensors import smallest_singular_value
from workflows.benchsuite.batches import batches_from_results
from workflows.benchsuite.overhead import overhead_row


def make_rve(n: int, seed: int = 1, dimension: int = 2, rve_dir=None):
    """An RVE of ``n`` particles (module docstring); 3D: spheres, cached in ``rve_dir``."""
    if dimension == 3:
        return sphere_rve(n, seed, rve_dir)[0]
    try:
        from rve_gen.packing import generate_rve
    except ImportError:
        from rve_gen.jammed import jammed_packing

        return jammed_packing(n, seed=seed, kn=2.8e7, side=np.sqrt(n) * 1e-3)
    return generate_rve(n, seed=seed)


def sphere_rve(n: int, seed: int = 1, rve_dir=None):
    """(RVE, generation row) of ``n`` spheres; with ``rve_dir`` generated once into it."""
    from coupler.atomic_files import write_text
    from coupler.rve import load_rve
    from rve_gen.packing import generate_rve, save_generated

    path = None if rve_dir is None else Path(rve_dir) / f"spheres{n}.h5"
    if path is not None and path.exists():
        made = json.loads(path.with_suffix(".json").read_text())
        keys = ("particles", "seed", "generation_s")
        return load_rve(path), {"part": "generation", "dimension": 3, **{k: made[k] for k in keys}}
    t = time.perf_counter()
    rve = generate_rve(n, seed=seed, dimension=3)
    row = {
        "part": "generation",
        "dimension": 3,
        "particles": n,
        "seed": seed,
        "generation_s": time.perf_counter() - t,
    }
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        save_generated(rve, path)
        write_text(path.with_suffix(".json"), json.dumps(row))
    return rve, row


def sphere_batch(m: int, seed: int = 0) -> np.ndarray:
    """The 3D analogue of :func:`slope_like_batch` (module docstring), (m, 3, 3)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    F = np.eye(3) + 0.02 * rng.standard_normal((m, 3, 3))
    axis = rng.standard_normal((m, 3))
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    R = Rotation.from_rotvec(axis * np.radians(rng.uniform(-5, 5, m))[:, None]).as_matrix()
    F = np.einsum("mij,mjk->mik", R, F)
    squeeze = np.arange(m) % 20 == 19
    F[squeeze] = np.einsum("mij,jk->mik", R[squeeze], np.diag([1.0, 1.0, 0.8]))
    return F


def slope_like_batch(m: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    G = 0.02 * rng.standard_normal((m, 2, 2))
    F = np.eye(2) + G
    th = np.radians(rng.uniform(-5, 5, m))
    R = np.stack(
        [np.stack([np.cos(th), -np.sin(th)], -1), np.stack([np.sin(th), np.cos(th)], -1)], -2
    )
    F = np.einsum("mij,mjk->mik", R, F)
    squeeze = np.arange(m) % 20 == 19
    F[squeeze] = np.einsum("mij,jk->mik", R[squeeze], np.diag([1.0, 0.8]))
    return F


def best_time(fn, repeats: int) -> float:
    fn()  # warm-up (JIT, candidate list)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def bench(engine_name, rve, batch, repeats, F=None):
    if F is None:
        F = sphere_batch(batch) if rve.dimension == 3 else slope_like_batch(batch)
    batch = len(F)
    with make_engine(engine_name, rve) as engine:
        t_s = best_time(lambda: engine.evaluate(F, tangent=False), repeats)
        t_a = best_time(lambda: engine.evaluate(F, tangent=True), repeats)
        res = engine.evaluate(np.eye(rve.dimension), tangent=False)  # contacts at F = I
        row = {
            "engine": engine_name,
            "kinematics": "affine",
            "dimension": rve.dimension,
            "particles": rve.n_particles,
            "batch": batch,
            "us_per_gp_stress": 1e6 * t_s / batch,
            "us_per_gp_tangent": 1e6 * t_a / batch,
            "contacts_per_particle": float(res.contacts[0]) / rve.n_particles,
            "sigma_min": float(smallest_singular_value(F).min()),
        }
        cand = getattr(engine, "_candidates", None)
        if cand is not None:
            row["candidates"] = len(cand)
    return row


RELAXED_SHEAR = np.array([[-0.2, 1.0], [0.0, -0.2]])
#: the 3D analogue: the same shear in the x-y plane, the same compression on all three axes
RELAXED_SHEAR_3D = np.array([[-0.2, 1.0, 0.0], [0.0, -0.2, 0.0], [0.0, 0.0, -0.2]])


def bench_relaxed(engine_name, rve, batch, repeats, increment=1e-4, threads=None):
    """One macro iteration of ``batch`` relaxed Gauss points from a committed state."""
    d = rve.dimension
    options = {} if threads is None or engine_name != "native" else {"threads": threads}
    with make_engine(engine_name, rve, kinematics="relaxed", **options) as engine:
        Fn = np.eye(d) + 1e-3 * (RELAXED_SHEAR if d == 2 else RELAXED_SHEAR_3D)
        engine.evaluate(np.repeat(Fn[None], batch, axis=0), tangent=False)
        engine.commit()
        rng = np.random.default_rng(12)
        D = rng.standard_normal((batch, d, d))
        F = Fn + increment * D / np.linalg.norm(D, axis=(1, 2))[:, None, None]
        t_a = best_time(lambda: engine.evaluate(F, tangent=True), repeats)
        its = np.asarray(engine.last_iterations)
        t_s = best_time(lambda: engine.evaluate(F, tangent=False), repeats)
        row = {
            "engine": engine_name,
            "kinematics": "relaxed",
            "dimension": d,
            "particles": rve.n_particles,
            "batch": batch,
            "increment": increment,
            "us_per_gp_stress": 1e6 * t_s / batch,
            "us_per_gp_tangent": 1e6 * t_a / batch,
            "newton_mean": float(its.mean()),
            "newton_max": int(its.max()),
            "threads": getattr(engine, "threads", 1),
        }
    return row


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--engines", default="native")
    p.add_argument("--sizes", default="70,350,700,2800")
    p.add_argument("--batches", default="1,1520")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--results", default=None, help="a slope run's results.h5: recorded batches")
    p.add_argument("--kinematics", default="affine", help="affine, relaxed or affine,relaxed")
    p.add_argument("--relaxed-batch", type=int, default=8, help="Gauss points per relaxed row")
    p.add_argument("--threads", type=int, default=None, help="relaxed native engine threads")
    p.add_argument("--dimension", type=int, default=2, choices=(2, 3))
    p.add_argument("--rve-dir", default=None, help="3D: generate the sphere RVEs once here")
    p.add_argument("--seed", type=int, default=1, help="3D: the packing seed of a new RVE")
    p.add_argument("--json", default=None, help="also write every row to this JSON file")
    a = p.parse_args(argv)
    kinematics = a.kinematics.split(",")
    recorded = batches_from_results(a.results) if a.results else {}
    rows = []

    def emit(row):
        rows.append(row)
        print(json.dumps(row), flush=True)

    for n in (int(s) for s in a.sizes.split(",")):
        if a.dimension == 3:
            rve, generation = sphere_rve(n, a.seed, rve_dir=a.rve_dir)
            emit(generation)
        else:
            rve = make_rve(n)
        for engine in a.engines.split(","):
            if "relaxed" in kinematics:
                row = bench_relaxed(
                    engine, rve, a.relaxed_batch, max(1, a.repeats // 5), threads=a.threads
                )
                emit(row)
            if "affine" not in kinematics:
                continue
            for batch in (int(b) for b in a.batches.split(",")):
                reps = a.repeats if engine == "native" or batch == 1 else max(1, a.repeats // 5)
                emit(bench(engine, rve, batch, reps))
            for label, F in recorded.items():
                reps = a.repeats if engine == "native" else max(1, a.repeats // 5)
                row = bench(engine, rve, None, reps, F=F)
                emit({**row, "recorded": label})
            if engine == "lammps":
                F = sphere_batch(40) if a.dimension == 3 else slope_like_batch(40)
                emit({**overhead_row(rve, F, trials=a.repeats), "dimension": a.dimension})
    if a.json:
        from coupler.atomic_files import write_text

        write_text(a.json, json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
