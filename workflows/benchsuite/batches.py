"""The F batches a slope run records: real work for the micro benchmarks.

The synthetic batch of ``benchmarks/bench_micro.py`` (G ~ N(0, 0.02^2)) is
milder than the slope at full load (sigma_min down to 0.7, rotations of a few
degrees, Gauss points with no contact), so the suite times the engines on
what a run produced: ``/steps/<kkk>/F`` of the dead-load step, the middle step
and the last step.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np


def pick_steps(n_steps: int) -> dict[str, int]:
    """Labels and indices of the dead-load, middle and last of ``n_steps`` steps."""
    last = n_steps - 1
    picks = {"dead load": 0, "middle": last // 2, "last": last}
    return {f"{label} (step {k})": k for label, k in picks.items() if k <= last}


def batches_from_run(run) -> dict[str, np.ndarray]:
    """{label: F (m, 2, 2)} from a :class:`~workflows.run.data.SlopeRun`."""
    return {
        label: np.ascontiguousarray(run.steps[k].F.reshape(-1, 2, 2))
        for label, k in pick_steps(len(run.steps)).items()
    }


def batches_from_results(path: str | Path) -> dict[str, np.ndarray]:
    """{label: F (m, 2, 2)} from a slope run's ``results.h5``, steps in the order of its
    ``/index/group`` table (older files without it: group names in numeric order)."""
    with h5py.File(path, "r") as f:
        if "index/group" in f:
            keys = [k.decode() if isinstance(k, bytes) else str(k) for k in f["index/group"][()]]
        else:
            keys = sorted(f["steps"].keys(), key=int)
        return {
            label: np.ascontiguousarray(f["steps"][keys[k]]["F"][()].reshape(-1, 2, 2))
            for label, k in pick_steps(len(keys)).items()
        }


def subsample(F: np.ndarray, size: int | None) -> np.ndarray:
    """Every k-th F so that at most ``size`` remain (the whole batch for None)."""
    if size is None or len(F) <= size:
        return F
    return np.ascontiguousarray(F[:: int(np.ceil(len(F) / size))])


def save_batches(path: str | Path, batches: dict[str, np.ndarray]) -> Path:
    """Write batches to an ``.npz`` for a fresh process (labels kept in order)."""
    labels = list(batches)
    np.savez(
        path, labels=np.array(labels), **{f"b{k}": batches[lab] for k, lab in enumerate(labels)}
    )
    return Path(path)


def load_batches(path: str | Path) -> dict[str, np.ndarray]:
    """The batches written by :func:`save_batches`."""
    with np.load(path) as z:
        return {str(lab): z[f"b{k}"] for k, lab in enumerate(z["labels"])}
