"""Sub-steps of a macro increment of a path-dependent RVE (docs/friction.md, "Sub-steps of
a macro increment"): their count, checked once, and the deformations they walk.

Light on purpose: scene readers and the command line check ``substeps`` without loading
an engine.
"""

from __future__ import annotations

import numpy as np

from coupler.errors import InputError

#: the most sub-steps of one macro increment
MAX_SUBSTEPS = 1000


def check_substeps(substeps) -> int:
    """``substeps`` as an int in 1..MAX_SUBSTEPS; a one-line InputError otherwise."""
    ok = isinstance(substeps, int | np.integer) and not isinstance(substeps, bool)
    if not ok or not 1 <= substeps <= MAX_SUBSTEPS:
        raise InputError(f"substeps: must be an integer from 1 to {MAX_SUBSTEPS}, got {substeps!r}")
    return int(substeps)


def substep_deformations(F_n: np.ndarray, F: np.ndarray, substeps: int) -> list[np.ndarray]:
    """``F_k = F_n + (k/S)(F - F_n)``, k = 1..S, the last one F itself (bit for bit)."""
    S = check_substeps(substeps)
    return [F_n + (k / S) * (F - F_n) for k in range(1, S)] + [F]
