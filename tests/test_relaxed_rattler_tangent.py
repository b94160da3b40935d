"""The relaxed tangent (16) of an RVE with rattlers: their contacts (eps = 0 at the minimum)
carry no stiffness, so A_rel equals central differences of relaxed P (docs/theory.md §7)."""

import numpy as np
import pytest

from coupler.micro.relaxed import native as R
from coupler.rve import default_rve_path, load_rve

SHEAR = np.array([[0.3, 1.0], [0.0, -0.2]])


@pytest.fixture(scope="module")
def loaded():
    """The default RVE (700 discs, 79 rattlers) relaxed at I, then at F = I + 1e-5 S."""
    rve = load_rve(default_rve_path())
    start = R.evaluate(rve, np.eye(2), R.initial_state(rve), tangent=False)
    F = np.eye(2) + 1e-5 * SHEAR
    return rve, F, R.evaluate(rve, F, start.state, tangent=False).state


def test_rattler_contacts_touch_at_zero_overlap_and_are_left_out_of_the_tangent(loaded):
    rve, F, state = loaded
    res = R.evaluate(rve, F, state)
    c, rattler = res.relaxation.contacts, res.state["rattler"]
    touching = rattler[c.i] | rattler[c.j]
    assert touching.any()  # the case that failed: rattler contacts at eps ~ 1e-20
    assert np.max(c.overlap[touching]) < 1e-12 * np.max(c.overlap)  # round-off
    network = R.network_contacts(c, rattler)
    assert len(network) == len(c) - int(touching.sum())


def test_relaxed_tangent_with_rattlers_matches_central_differences(loaded):
    # before rattler contacts were left out of A_w and K_ww: 3.5e-2
    rve, F, state = loaded
    A = R.evaluate(rve, F, state).tangent
    h = 1e-8
    fd = np.zeros_like(A)
    for k in range(2):
        for L in range(2):
            E = np.zeros((2, 2))
            E[k, L] = h
            Pp = R.evaluate(rve, F + E, state, tangent=False).first_piola
            Pm = R.evaluate(rve, F - E, state, tangent=False).first_piola
            fd[:, :, k, L] = (Pp - Pm) / (2 * h)
    assert np.max(np.abs(A - fd)) / np.max(np.abs(fd)) < 1e-7
