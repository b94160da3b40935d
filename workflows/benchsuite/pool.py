"""One LAMMPS instance against a pool of N in one process (``twoscale bench``'s pool row).

On a batch the slope records (its last step), the LAMMPS engine with ``threads=1``
and with ``threads=N`` (N: ``parallel.gauss_point_threads()``, at least 2) evaluate P
and A alternately, trial by trial (:func:`~workflows.benchsuite.timing.interleaved_times`),
in one fresh process (``fresh.py pool``).  The row has both costs per Gauss point, the
speed-up of the best trials, whether the two responses are bitwise equal, and the
process's CPU time over its wall time while the pool ran (the cores it got: on a
loaded machine the speed-up is bounded by it) with the load average before and after.
What a shared machine gives at that moment is measured too: the speed-up of a
reference that needs no GIL (SHA-256 of a 16 MB buffer, 1 vs N threads) just before and
after, and the pool's ``efficiency``, its speed-up over the reference's.  And, where
Linux keeps scheduler statistics, how each pool thread spent one pooled evaluation
(``threads_time``: on a core, runnable but waiting for one, blocked), as fractions of
its wall time: a thread that waits for the GIL (or another lock, or idles at the end of
a batch) is blocked, one that waits for a core (a loaded machine) is runnable, so
``blocked`` is what the threads lose among themselves, whatever the load.
"""

from __future__ import annotations

import hashlib
import threading
import time

import numpy as np

from workflows.benchsuite.machine import load_average
from workflows.benchsuite.timing import interleaved_times, time_range

_BUFFER = bytes(16 << 20)


def _hashes(rounds: int) -> None:
    for _ in range(rounds):
        hashlib.sha256(_BUFFER).digest()  # releases the GIL for buffers over 2 KiB


def reference_speedup(threads: int, rounds: int = 8) -> float:
    """Wall time of ``rounds`` hashes in one thread over ``threads`` x ``rounds`` hashes in
    ``threads`` threads: the parallel speed-up this machine gives now (``threads`` at best)."""

    def wall(n: int) -> float:
        workers = [threading.Thread(target=_hashes, args=(rounds,)) for _ in range(n)]
        t0 = time.perf_counter()
        for w in workers:
            w.start()
        for w in workers:
            w.join()
        return time.perf_counter() - t0

    _hashes(1)
    return threads * wall(1) / wall(threads)


def _schedstat(tid: int) -> tuple[float, float] | None:
    """(on a core, runnable waiting) [s] of thread ``tid`` so far (Linux), else None."""
    try:
        with open(f"/proc/self/task/{tid}/schedstat") as f:
            run, wait, _ = map(int, f.read().split())
    except (OSError, ValueError):
        return None
    return run / 1e9, wait / 1e9


def thread_time_split(pool, F: np.ndarray) -> dict | None:
    """How the pool's threads spent one ``pool.evaluate(F)`` (module docstring): the mean
    over its threads of the fractions on a core, waiting for one, and blocked."""
    tids = [threading.get_native_id()]
    tids += [t.native_id for t in getattr(pool.pool._executor, "_threads", ())]
    before = [_schedstat(t) for t in tids]
    t0 = time.perf_counter()
    pool.evaluate(F)
    wall = time.perf_counter() - t0
    after = [_schedstat(t) for t in tids]
    if len(tids) < 2 or None in before or None in after:
        return None
    run = np.mean([(b[0] - a[0]) / wall for a, b in zip(before, after, strict=True)])
    wait = np.mean([(b[1] - a[1]) / wall for a, b in zip(before, after, strict=True)])
    return {"on_core": float(run), "waiting_for_core": float(wait),
            "blocked": float(max(0.0, 1.0 - run - wait))}  # fmt: skip


def pool_row(rve, F: np.ndarray, trials: int = 3, threads: int | None = None) -> dict:
    """1 vs ``threads`` LAMMPS instances on the batch ``F`` (module docstring)."""
    from coupler.micro import make_engine
    from coupler.parallel import gauss_point_threads

    n = max(2, gauss_point_threads()) if threads is None else int(threads)
    before = load_average()
    reference = [reference_speedup(n)]
    with (
        make_engine("lammps", rve, threads=1) as one,
        make_engine("lammps", rve, threads=n) as pool,
    ):
        a, b = one.evaluate(F), pool.evaluate(F)
        equal = all(
            np.array_equal(x, y)
            for x, y in [
                (a.energy, b.energy),
                (a.first_piola, b.first_piola),
                (a.tangent, b.tangent),
                (a.contacts, b.contacts),
            ]
        )
        cpu0, wall0 = time.process_time(), time.perf_counter()
        times = interleaved_times(
            {"one": lambda: one.evaluate(F), "pool": lambda: pool.evaluate(F)}, trials
        )
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
        split = thread_time_split(pool, F)
    reference.append(reference_speedup(n))
    per = {k: time_range(v, 1e6 / len(F)) for k, v in times.items()}
    speedup = per["one"]["best"] / per["pool"]["best"]
    return {
        "engine": "lammps",
        "particles": rve.n_particles,
        "gauss_points": len(F),
        "threads": n,
        "us_per_gp_one": per["one"],
        "us_per_gp_pool": per["pool"],
        "speedup": speedup,
        "reference_speedup": float(np.mean(reference)),
        "efficiency": speedup / float(np.mean(reference)),
        "bitwise_equal": bool(equal),
        "threads_time": split,
        "cores_got": cpu / wall,
        "load_average": {"before": before, "after": load_average()},
    }
