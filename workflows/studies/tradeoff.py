"""The speed/accuracy trade of the RVE size, measured (issue 5, item 3).

For each RVE size N (default 70, 350, 700, 1400, 2800) and index k (default
5 per size, seed ``1000 N + k`` as in ``rve_gen.sets``) one task of the
job-array runner (:mod:`workflows.studies.tasks`):

1. generates the RVE (timed) with the LAMMPS generator
   (``rve_gen.packing.generate_rve``) or, where that is not installed, the
   quick ``rve_gen.jammed.jammed_packing`` (recorded as ``generator``);
2. evaluates it at a fixed strain: uniaxial compression ``F11 = 0.95``
   (about the median Gauss-point strain of the slope) for sigma11, sigma22 and the tangent
   moduli A1111, A2222, A1122, A1212 (docs/theory.md (10), A[i,J,k,L] = dP_iJ/dF_kL),
   and simple shear ``F12 = 0.05`` for sigma12;
3. times one Gauss point with each engine (stress only, stress + tangent;
   also per Gauss point in a batch of 64), best of repeats, on one core;
4. compares the analytic tangent with a central finite-difference tangent
   of P (2 d^2 = 8 stress evaluations) for several steps h: relative error
   ``|A_fd - A|_F / |A|_F`` and cost per evaluation.

:func:`summarise` reduces over the seeds: spread = sample std (ddof=1) /
|mean| of each quantity, medians over the seeds of the timings; the table (CSV, Markdown),
the raw data (HDF5) and a figure go to ``out_dir``.  Timings are wall clock
on whatever machine runs it (noisy on a shared machine: compare ratios
within one run).
"""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from coupler.errors import InputError
from coupler.provenance import file_sha256
from coupler.rve import load_rve, save_rve
from coupler.units import ONE, PA
from workflows.studies.tasks import Task, TaskResult, run_task, write_task_list
from workflows.studies.tradeoff_cases import FD_HEADLINE, FD_STEPS, MODULI

DEFAULT_SIZES = (70, 350, 700, 1400, 2800)
DEFAULT_SEEDS = 5
KN = 2.8e7  # N/m^2, the paper's Table 1
F_COMPRESSION = np.array([[0.95, 0.0], [0.0, 1.0]])
F_SHEAR = np.array([[1.0, 0.05], [0.0, 1.0]])
BATCH = 64
TIME_BUDGET_S = 1.0  # per timed quantity [s]
TIMING_THREADS = 1  # numba threads while timing (see engine_timings)


# ------------------------------------------------------------ generation


def generator_name() -> str:
    """``"lammps"`` when ``rve_gen.packing`` is installed, else ``"jammed"`` (fallback)."""
    try:
        import rve_gen.packing  # noqa: F401
    except ImportError:
        return "jammed"
    return "lammps"


def generate(n: int, seed: int, generator: str):
    """One RVE of n discs, kn of Table 1; returns (RVE, wall seconds)."""
    t0 = time.perf_counter()
    if generator == "lammps":
        from rve_gen.packing import generate_rve

        rve = generate_rve(n, seed=seed, kn=KN)
    else:
        from rve_gen.jammed import jammed_packing

        rve = jammed_packing(n, seed=seed, kn=KN)
    return rve, time.perf_counter() - t0


# ------------------------------------------------------------ measuring


def best_time(
    fn, *, budget_s: float | None = None, min_repeats: int = 10, max_repeats: int = 500
) -> float:
    """Best (smallest) wall time of ``fn()`` [s] over repeats within about ``budget_s``.

    The minimum, as ``timeit`` recommends: on a shared machine the other
    repeats measure the neighbours' load, not the code.  ``budget_s``
    defaults to ``TIME_BUDGET_S``.
    """
    budget_s = TIME_BUDGET_S if budget_s is None else budget_s
    times = []
    t_start = time.perf_counter()
    while len(times) < max_repeats:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
        if len(times) >= min_repeats and time.perf_counter() - t_start > budget_s:
            break
    return float(np.min(times))


def fd_tangent(engine, F: np.ndarray, h: float) -> np.ndarray:
    """Central finite differences of P: ``A[:, :, k, L] = (P(F+h E_kL) - P(F-h E_kL)) / 2h``.

    The 2 d^2 perturbed F go to the engine as one batch.
    """
    d = F.shape[0]
    E = np.eye(d * d).reshape(d * d, d, d) * h
    P = engine.evaluate(np.concatenate([F + E, F - E]), tangent=False).first_piola
    dP = (P[: d * d] - P[d * d :]) / (2.0 * h)  # (kL, i, J)
    return np.moveaxis(dP.reshape(d, d, d, d), (0, 1), (2, 3))


def fixed_strain_values(engine) -> dict:
    """sigma11, sigma22, moduli at F_COMPRESSION; sigma12 at F_SHEAR [Pa].

    From docs/theory.md (9)-(11).
    """
    from coupler.tensors import cauchy_from_first_piola

    res = engine.evaluate(F_COMPRESSION, tangent=True)
    sig = cauchy_from_first_piola(F_COMPRESSION, res.first_piola[0])
    shear = engine.evaluate(F_SHEAR, tangent=False).first_piola[0]
    out = {
        "s11": sig[0, 0],
        "s22": sig[1, 1],
        "s12_shear": cauchy_from_first_piola(F_SHEAR, shear)[0, 1],
        "contacts": res.contacts[0],
    }
    out.update({name: res.tangent[0][ix] for name, ix in MODULI.items()})
    return {k: float(v) for k, v in out.items()}, res.tangent[0]


@contextmanager
def timing_threads(n: int):
    """Run numba kernels on ``n`` threads inside the block (restored afterwards)."""
    import numba

    old = numba.get_num_threads()
    numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
    try:
        yield
    finally:
        numba.set_num_threads(old)


def engine_timings(engine, prefix: str, *, batched: bool) -> dict:
    """Seconds per Gauss point: stress only, stress + tangent, FD tangent (8 evaluations).

    On ``TIMING_THREADS`` threads: with one, both engines are timed serially
    (one core each, LAMMPS on one MPI rank), which is comparable and robust
    on a shared machine; a parallel region waits for every thread's core.
    """
    with timing_threads(TIMING_THREADS):
        return _engine_timings(engine, prefix, batched=batched)


def _engine_timings(engine, prefix: str, *, batched: bool) -> dict:
    F = F_COMPRESSION
    engine.evaluate(F, tangent=True)  # warm-up (JIT, neighbour lists)
    t = {
        f"{prefix}_stress_s": best_time(lambda: engine.evaluate(F, tangent=False)),
        f"{prefix}_tangent_s": best_time(lambda: engine.evaluate(F, tangent=True)),
        f"{prefix}_fd_tangent_s": best_time(lambda: fd_tangent(engine, F, FD_HEADLINE)),
    }
    if batched:
        rng = np.random.default_rng(0)
        Fb = F + 1e-3 * rng.standard_normal((BATCH, 2, 2))
        Fd = fd_batch(Fb, FD_HEADLINE)
        engine.evaluate(np.concatenate([Fb, Fd]), tangent=True)  # neighbour lists for all
        for name, G, tangent in (
            ("batch_tangent", Fb, True),
            ("batch_stress", Fb, False),
            ("batch_fd_tangent", Fd, False),
        ):
            seconds = best_time(lambda G=G, tangent=tangent: engine.evaluate(G, tangent=tangent))
            t[f"{prefix}_{name}_s"] = seconds / BATCH
    return t


def fd_batch(F: np.ndarray, h: float) -> np.ndarray:
    """The 2 d^2 perturbed copies ``F +- h E_kL`` of every F in a batch (M, d, d)."""
    d = F.shape[-1]
    E = np.eye(d * d).reshape(d * d, d, d) * h
    return np.concatenate([F[:, None] + E, F[:, None] - E], axis=1).reshape(-1, d, d)


def fd_errors(engine, A: np.ndarray) -> np.ndarray:
    """Relative Frobenius error of the FD tangent for each step in FD_STEPS."""
    norm = np.linalg.norm(A)
    return np.array(
        [np.linalg.norm(fd_tangent(engine, F_COMPRESSION, h) - A) / norm for h in FD_STEPS]
    )


def lammps_available() -> bool:
    try:
        import coupler.micro.affine.lammps  # noqa: F401
    except ImportError:
        return False
    return True


def compute_tradeoff_task(task: Task, out_dir: Path) -> TaskResult:
    """Generate, evaluate and time one (size, seed) RVE (see module docstring)."""
    from coupler.micro import make_engine

    p = task.params
    rve_file = out_dir / "rves" / f"{task.key}.h5"
    rve, gen_s = generate(p["size"], p["seed"], p["generator"])
    save_rve(rve, rve_file)
    rve = load_rve(rve_file)
    attrs = {
        "size": p["size"],
        "seed": p["seed"],
        "generator": p["generator"],
        "generation_s": gen_s,
        "n_particles": rve.n_particles,
        "rve": str(rve_file),
        "rve_sha256": file_sha256(rve_file),
        "timing_threads": TIMING_THREADS,
    }
    with make_engine("native", rve) as eng:
        values, A = fixed_strain_values(eng)
        attrs.update(values)
        attrs.update(engine_timings(eng, "native", batched=True))
        errors = fd_errors(eng, A)
    arrays = {"tangent": A, "fd_steps": np.array(FD_STEPS), "fd_rel_error": errors}
    if p["lammps"]:
        t0 = time.perf_counter()
        with make_engine("lammps", rve) as eng:
            attrs["lammps_setup_s"] = time.perf_counter() - t0
            _, A_l = fixed_strain_values(eng)
            attrs.update(engine_timings(eng, "lammps", batched=True))
            arrays["lammps_fd_rel_error"] = fd_errors(eng, A_l)
        attrs["lammps_vs_native_tangent"] = float(np.linalg.norm(A_l - A) / np.linalg.norm(A))
    return TaskResult(arrays, attrs, {k: ONE if "error" in k or k == "fd_steps" else PA
                                      for k in arrays})  # fmt: skip


# ------------------------------------------------------------ driver


def tradeoff_tasks(sizes, seeds: int, generator: str, lammps: bool) -> list[Task]:
    """One task per (size, seed); the key names generator and engines, so that a rerun
    after the LAMMPS generator or engine became available measures afresh."""
    tag = f"{generator}_{'lmp' if lammps else 'nolmp'}"
    return [
        Task(
            f"{tag}_n{n}_{k}",
            {
                "size": int(n),
                "index": k,
                "seed": rve_seed(n, k),
                "generator": generator,
                "lammps": lammps,
            },
        )
        for n in sizes
        for k in range(seeds)
    ]


def rve_seed(n: int, k: int) -> int:
    """Seed of the k-th RVE of n discs: ``1000 n + k``, the convention of ``rve_gen.sets``,
    so that the trade's 70/350/700-disc RVEs are those of the paper's sets."""
    return 1000 * int(n) + int(k)


def run_tradeoff(
    out_dir,
    *,
    sizes=DEFAULT_SIZES,
    seeds: int = DEFAULT_SEEDS,
    generator: str = "auto",
    lammps: bool | None = None,
    log=None,
):
    """Measure every (size, seed) task not yet finished, then summarise (table, figure).

    ``generator``: ``"lammps"``, ``"jammed"`` or ``"auto"`` (LAMMPS where installed);
    ``lammps``: also time the LAMMPS engine (default: where installed).
    """
    log = sys.stderr if log is None else log
    out_dir = Path(out_dir)
    if generator not in ("auto", "lammps", "jammed"):
        raise InputError(f"unknown generator {generator!r}; choose auto, lammps or jammed")
    generator = generator_name() if generator == "auto" else generator
    lammps = lammps_available() if lammps is None else lammps
    if generator == "jammed":
        print(
            "tradeoff: rve_gen.packing not installed; generating with the fallback "
            "jammed_packing (its times are not those of the LAMMPS generator)",
            file=log,
        )
    tasks = tradeoff_tasks(sizes, seeds, generator, lammps)
    write_task_list(
        out_dir,
        tasks,
        {
            "kind": "tradeoff",
            "sizes": list(sizes),
            "seeds": seeds,
            "generator": generator,
            "lammps": lammps,
        },
    )
    for k, t in enumerate(tasks):
        run_task(
            out_dir,
            t,
            lambda t: compute_tradeoff_task(t, out_dir),
            label=f"tradeoff {k + 1}/{len(tasks)} ",
            log=log,
        )
    from workflows.studies.tradeoff_report import summarise

    return summarise(
        out_dir,
        tasks,
        study={"generator": generator, "lammps": lammps, "sizes": list(sizes), "seeds": seeds},
    )
