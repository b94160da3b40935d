"""The linear tangential spring with a Coulomb slider: the frictional sub-model's arithmetic,
written once (docs/theory.md §8, (30)-(39)).

One 2D contact c = (i, j, n) over an increment from the committed state to the trial:
levers ``a = r - eps/2`` (33), the objective slip increment (34), the one-step return
mapping from the committed history ``xi_n`` (35) and the force and torques (36).  Scalar
inline kernels, as :mod:`~coupler.micro.contact.harmonic`: every kernel family calls
them with plain floats.

The history of a contact is one value in 2D, ``xi`` [m]: the elongation of its
tangential spring along ``t = R n`` (R: +90 degrees); its tangential force is
``f_t = kt xi`` on i (and ``-f_t t`` on j).  A contact that opens loses it; a new one
starts at zero (:func:`coupler.micro.contact.keys.carry`).

Two conventions of the slip increment (:data:`PROJECT`, :data:`LAMMPS`):

* ``project`` (34): ``du = a_i (dphi - dth_i) + a_j (dphi - dth_j)`` with dphi the
  rotation of the branch: exactly objective (a superposed rigid rotation adds the same
  angle to dphi and to every dth);
* ``lammps``: what ``pair_style granular`` (``tangential linear_history``) accumulates in
  one step: ``du = dx_rel . t - (R_i dth_i + R_j dth_j)`` with the full radii, the
  history first rotated onto the current tangent plane keeping its length (in 2D: the
  scalar is kept).  Not objective at O(eps/R): a rigid rotation dth of a touching pair
  gives ``du = -eps dth``.  Kept for the path driver, which compares with LAMMPS step by
  step (docs/friction.md).
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: per-contact history values in 2D (the tangential elongation)
HISTORY = 1
#: the slip conventions (module docstring)
PROJECT, LAMMPS = 0, 1
CONVENTIONS = {"project": PROJECT, "lammps": LAMMPS}


@njit(cache=True, inline="always", error_model="numpy")
def levers(r_i, r_j, eps):
    """``(a_i, a_j) = (r_i - eps/2, r_j - eps/2)`` [m] (33): the distance from each centre to
    the contact point; ``a_i + a_j = |l|``."""
    return r_i - 0.5 * eps, r_j - 0.5 * eps


@njit(cache=True, inline="always", error_model="numpy")
def branch_rotation(ln0, ln1, l0, l1):
    """``dphi = atan2(l_n x l, l_n . l)`` [rad] (32): the rotation of the branch from the
    committed ``l_n`` to the trial ``l``, in (-pi, pi]."""
    return np.arctan2(ln0 * l1 - ln1 * l0, ln0 * l0 + ln1 * l1)


@njit(cache=True, inline="always", error_model="numpy")
def slip(a_i, a_j, dphi, dth_i, dth_j):
    """The tangential displacement of j's contact point relative to i's over the increment,
    ``du = a_i (dphi - dth_i) + a_j (dphi - dth_j)`` [m] (34)."""
    return a_i * (dphi - dth_i) + a_j * (dphi - dth_j)


@njit(cache=True, inline="always", error_model="numpy")
def return_map(kt, mu, fn, xi_trial):
    """``(xi, sliding, sign)`` of the one-step return mapping (35): stick where
    ``kt |xi_tr| <= mu fn`` (``xi = xi_tr``), else slip onto the Coulomb cone
    (``xi = sign(xi_tr) mu fn / kt``); ``fn = kn eps >= 0`` [N/m], ``kt`` [N/m^2]."""
    cap = mu * fn
    sign = 1.0 if xi_trial >= 0.0 else -1.0
    if kt * abs(xi_trial) <= cap:
        return xi_trial, False, sign
    return sign * cap / kt, True, sign


@njit(cache=True, inline="always", error_model="numpy")
def force(kt, xi):
    """``f_t = kt xi`` [N/m]: the tangential force on i along t (36)."""
    return kt * xi


@njit(cache=True, inline="always", error_model="numpy")
def dissipation(kt, xi, xi_trial):
    """The work dissipated by the slider over the step, ``f_t (du - (xi - xi_n))`` =
    ``kt xi (xi_tr - xi)`` [J/m] >= 0 (zero where the contact sticks)."""
    return kt * xi * (xi_trial - xi)


def lammps_step(h, dx, vr, w_sum, kt, mu, fn):
    """One step of LAMMPS's ``tangential linear_history`` (22 Jul 2025, zero damping) for a
    touching 2D pair, in LAMMPS's own variables: the history ``h`` (2,) [m], the branch
    ``dx = x_i - x_j`` (2,) [m], the relative velocity times dt ``vr = (v_i - v_j) dt``
    (2,) [m], ``w_sum = (R_i omega_i + R_j omega_j) dt`` [m] (full radii), ``fn`` = kn delta.

    The history is turned onto the current tangent plane keeping its length (where its
    normal part is above LAMMPS's threshold), incremented by the tangential relative
    displacement ``vt - w_sum z x nx`` and capped at ``mu fn`` (radial return).  Returns
    ``(h, fs, sliding)``: the new history, the tangential force on i ``fs = -kt h`` (2,)
    and whether the cap acted.  (``coupler.validation.contact_path`` runs LAMMPS itself on
    the same path.)
    """
    h = np.array(h, dtype=float)
    r = np.sqrt(dx[0] * dx[0] + dx[1] * dx[1])
    nx = np.array([dx[0] / r, dx[1] / r])
    fscrit = mu * fn
    rsht = h[0] * nx[0] + h[1] * nx[1]
    if abs(rsht) * kt > 1e-10 * fscrit:  # rotate_rescale_vec(history, nx)
        length = np.sqrt(h[0] * h[0] + h[1] * h[1])
        h = h - rsht * nx
        plen = np.sqrt(h[0] * h[0] + h[1] * h[1])
        h = h * (length / plen) if plen > 0.0 else h * 0.0
    vn = vr[0] * nx[0] + vr[1] * nx[1]
    vt = np.array([vr[0] - vn * nx[0], vr[1] - vn * nx[1]])
    # wr x nx with wr = (0, 0, w_sum): (-w_sum nx_y, w_sum nx_x)
    vtr = np.array([vt[0] + w_sum * nx[1], vt[1] - w_sum * nx[0]])
    h = h + vtr
    fs = -kt * h
    mag = np.sqrt(fs[0] * fs[0] + fs[1] * fs[1])
    sliding = bool(mag > fscrit)
    if sliding:
        if np.sqrt(h[0] * h[0] + h[1] * h[1]) != 0.0:
            fs = fs * (fscrit / mag)
            h = -fs / kt
        else:
            fs = fs * 0.0
    return h, fs, sliding
