"""Comparisons the tests share."""

import numpy as np


def rel(a, b):
    """``max |a - b| / max |b|``: the largest difference relative to the largest entry of b."""
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


def near_touching_offsets(rng, K):
    """K relative offsets of |l| from r_i + r_j that straddle touching: half of them
    within 40 ulps, half across the margin of the kernels' skipped sqrt
    (``relaxed.model.APART``: |l|^2 > (r_i + r_j)^2 (1 + APART)), both signs."""
    from coupler.micro.relaxed.model import APART

    ulps = rng.integers(-40, 41, K) * np.finfo(float).eps
    margin = rng.uniform(-2.0, 2.0, K) * APART
    return np.where(np.arange(K) % 2 == 0, ulps, margin)
