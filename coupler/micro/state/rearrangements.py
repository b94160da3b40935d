"""Rearrangements of relaxed RVEs between load steps (issue 12 item 5, docs/relaxed.md).

A frictionless relaxed RVE is elastic between rearrangements: jumps of its
committed state to another local minimum of E (docs/theory.md §7).  After each
converged load step k the run compares, per Gauss point, the committed state
``(F_k, w_k)`` with the one of step k - 1 ``(F_{k-1}, w_{k-1})`` (step 0: the
RVE relaxed at F = I):

* **contact set changed**: the set of touching pair/images (i, j, n) differs
  (compared through a BLAKE2 digest of the canonical contact list);
* **energy dropped**: ``W_k < W_{k-1}`` (the energy density of the committed
  state, (8)).

A Gauss point is counted as **jumped** when both hold: a change of the contact
network while the stored energy falls is the signature of a rearrangement
(under loading, elastic branches raise W).  It is an upper estimate: a point that
unloads elastically while one of its contacts opens counts as well.

The digest and W of the committed state are kept as fields of the state
itself (``contact_digest`` (16,) uint8, ``energy`` () [Pa]), so they travel with
it into checkpoints and between MPI ranks; an evaluation ignores them (it is a
function of (F, w_n) only).
"""

from __future__ import annotations

import numpy as np

from coupler.micro.contact import keys
from coupler.micro.geometry.neighbours import build_neighbours
from coupler.micro.relaxed import model as rk
from coupler.micro.state.store import MicroState, StateStore
from coupler.rve import RVE

#: neighbour-list margin for the contact set of a committed state, in smallest radii
_GAP_RADII = 0.5


def contact_signature(rve: RVE, F: np.ndarray, state: MicroState) -> tuple[np.ndarray, float]:
    """Digest (16,) uint8 of the contact set (i, j, n) at (F, w) and W = E / V [Pa] there."""
    w = np.asarray(state["fluctuation"], dtype=float)
    F = np.asarray(F, dtype=float)
    nb = build_neighbours(rve, F, w, _GAP_RADII * float(rve.radii.min()))
    c = rk.touching(nb, F, w)
    return keys.digest(c.key()), rk.energy(rve.kn, c) / rve.volume


def annotate(rve: RVE, store: StateStore, F: np.ndarray, F_initial=None) -> dict:
    """Compare the committed states of Gauss points 0..M-1 with their previous ones.

    ``F`` (M, d, d) is the converged step's.  Every call gives the committed states
    this step's digest and energy, and an evaluation's trial carries the fields of
    the state it started from over (``MicroState.replace``), so a committed state
    without a digest has only ever been compared with ``store.initial``: its
    previous state is the initial one, signed at ``F_initial`` (default I).

    Returns
    -------
    dict of ndarray (M,)
        ``changed`` (bool: contact set changed), ``dropped`` (bool: W fell),
        ``jumped`` (both), ``energy_change`` (W_k - W_{k-1} [Pa]).
    """
    F = np.asarray(F, dtype=float).reshape(-1, rve.dimension, rve.dimension)
    M = len(F)
    F0 = np.eye(rve.dimension) if F_initial is None else np.asarray(F_initial, dtype=float)
    changed = np.zeros(M, dtype=bool)
    dW = np.zeros(M)
    initial = None
    for m in range(M):
        state = store.committed(m)
        if "contact_digest" in state:
            old_digest, old_W = state["contact_digest"], float(state["energy"])
        else:
            if initial is None:
                initial = contact_signature(rve, F0, store.initial)
            old_digest, old_W = initial
        digest, W = contact_signature(rve, F[m], state)
        changed[m] = not np.array_equal(digest, old_digest)
        dW[m] = W - old_W
        store.update_committed(m, state.replace(contact_digest=digest, energy=np.float64(W)))
    dropped = dW < 0.0
    jumped = changed & dropped
    return {"changed": changed, "dropped": dropped, "jumped": jumped, "energy_change": dW}


def summary(flags: dict) -> dict:
    """Counts of one step's :func:`annotate` flags (JSON-able)."""
    return {
        "jumped": int(np.sum(flags["jumped"])),
        "contact_set_changed": int(np.sum(flags["changed"])),
        "energy_dropped": int(np.sum(flags["dropped"])),
    }


__all__ = ["annotate", "contact_signature", "summary"]
