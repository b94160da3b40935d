"""Comparisons the tests share."""

import numpy as np


def rel(a, b):
    """``max |a - b| / max |b|``: the largest difference relative to the largest entry of b."""
    return np.max(np.abs(a - b)) / np.max(np.abs(b))
