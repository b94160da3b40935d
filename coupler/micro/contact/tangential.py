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
    half = 0.5 * eps  # once: test_layering reads "0.5 * eps ... * eps" as the energy
    return r_i - half, r_j - half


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


#: LAMMPS's threshold of the frame update (``EPSILON`` in gran_sub_mod_tangential.cpp): the
#: history is turned onto the tangent plane only where ``|h . nx| kt > LAMMPS_EPSILON mu fn``
LAMMPS_EPSILON = 1e-10


def lammps_geometry(xi, xj, ri, rj):
    """LAMMPS's contact geometry of a 2D pair (``GranularModel::check_contact`` and the start
    of ``calculate_forces``, 22 Jul 2025), in its own arithmetic.

    Parameters
    ----------
    xi, xj : sequence of 2 floats
        The centres [m].
    ri, rj : float
        The radii [m].

    Returns
    -------
    touch : bool
        ``rsq < radsum**2`` (the ``hooke`` model's test; not ``r < radsum``: the two
        can differ in the last bit).
    delta : float
        The overlap ``radsum - sqrt(rsq)`` [m] (the eps of docs/theory.md (31)).
    nx : tuple of 2 floats
        The unit normal ``(x_i - x_j) / r``, **from j to i** (``-n`` of (31)), as
        ``dx * (1 / r)``.
    """
    dx0, dx1 = xi[0] - xj[0], xi[1] - xj[1]
    rsq = dx0 * dx0 + dx1 * dx1
    radsum = ri + rj
    touch = bool(rsq < radsum * radsum)
    r = float(np.sqrt(rsq))
    rinv = 1.0 / r
    return touch, radsum - r, (dx0 * rinv, dx1 * rinv)


def lammps_step(h, nx, vr, wr, dt, kt, mu, fn, update=True):
    """One force computation of LAMMPS's ``tangential linear_history``
    (``GranSubModTangentialLinearHistory::calculate_forces``, 22 Jul 2025, zero damping)
    for a touching 2D pair, in LAMMPS's own variables and order of operations.

    Parameters
    ----------
    h : sequence of 2 floats
        The stored history [m] (``-F_t / k_t``; zero for a new contact).
    nx : sequence of 2 floats
        The unit normal from j to i (:func:`lammps_geometry`).
    vr : sequence of 2 floats
        ``v_i - v_j`` [m/s].
    wr : float
        ``R_i omega_i + R_j omega_j`` [m/s] (full radii, z components).
    dt : float
        The time step [s].
    kt, mu : float
        Tangential stiffness [N/m^2] and friction coefficient.
    fn : float
        The normal force ``kn delta`` [N/m] (``Fncrit``).
    update : bool
        True: a step of a run (LAMMPS's ``history_update``); False: a computation that
        does not update the history (a run's setup, ``compute pair/local``) but whose cap
        still acts on it.

    Returns
    -------
    h : tuple
        The history [m] after the computation.
    fs : tuple
        The tangential force on i [N/m] (``-kt h``, capped).
    sliding : bool
        Whether the cap ``mu fn`` acted (radial return).

    Notes
    -----
    What LAMMPS does, checked bit for bit against the wheel (tests/test_contact_path.py):

    * with ``update``, the history is turned onto the current tangent plane keeping its
      length only where ``|h . nx| kt > 1e-10 mu fn`` (:data:`LAMMPS_EPSILON`); below that
      its small normal part is kept and grows with slow rotations of the branch until the
      threshold is passed;
    * then ``h += dt vtr`` with ``vtr = vt - wr z x nx``, ``vt`` the tangential part of
      ``vr`` at the current normal: the full radii, not the levers of (33);
    * always, the cap: where ``|kt h| > mu fn``, ``fs = (mu fn (1/|fs|)) fs`` and
      ``h = (mu fn (1/|fs|)) fs (-1/kt)`` (in this order: ``-kt h`` then differs from
      ``fs`` in the last bit, and a later computation without update can cap again);
    * a contact is new when the pair did not touch at the previous force computation:
      LAMMPS zeroes the history of every non-touching pair, so the first touching step
      starts from ``h = 0`` and adds the whole step's ``dt vtr`` (also the part of the
      motion before the discs met);
    * ``run N pre no`` computes no forces at its start: one ``run 1 pre no post no`` per
      state is one call with ``update``.  A run with its setup (``run 0``) computes forces
      once without update, and so does ``compute pair/local`` (``PairGranular::single``,
      on the stored history): both cap the stored history at the ``mu fn`` of the current
      state (a setup at a smaller overlap cuts it; after a step only the last bit moves).
    """
    h0, h1 = float(h[0]), float(h[1])
    n0, n1 = float(nx[0]), float(nx[1])
    fscrit = fn * mu
    if update:
        rsht = h0 * n0 + h1 * n1
        if abs(rsht) * kt > LAMMPS_EPSILON * fscrit:  # GranSubMod::rotate_rescale_vec
            shrmag = np.sqrt(h0 * h0 + h1 * h1)
            h0, h1 = h0 - rsht * n0, h1 - rsht * n1
            prjmag = np.sqrt(h0 * h0 + h1 * h1)
            scale = shrmag / prjmag if prjmag > 0.0 else 0.0
            h0, h1 = scale * h0, scale * h1
        vnnr = vr[0] * n0 + vr[1] * n1
        vt0, vt1 = vr[0] - vnnr * n0, vr[1] - vnnr * n1
        # vtr = vt - wr x nx with wr = (0, 0, wr): wr x nx = (-wr nx_y, wr nx_x)
        vtr0, vtr1 = vt0 + wr * n1, vt1 - wr * n0
        h0, h1 = h0 + dt * vtr0, h1 + dt * vtr1
    fs0, fs1 = -kt * h0, -kt * h1
    magfs = np.sqrt(fs0 * fs0 + fs1 * fs1)
    sliding = bool(magfs > fscrit)
    if sliding:
        if np.sqrt(h0 * h0 + h1 * h1) != 0.0:
            ratio = fscrit * (1.0 / magfs)
            k_inv = -1.0 / kt
            h0, h1 = (ratio * fs0) * k_inv, (ratio * fs1) * k_inv
            fs0, fs1 = ratio * fs0, ratio * fs1
        else:
            fs0, fs1 = 0.0, 0.0
    return (float(h0), float(h1)), (float(fs0), float(fs1)), sliding


def lammps_torques(nx, fs, ri, rj, delta):
    """``(torque_i, torque_j)`` [N] (z components) of the tangential force ``fs`` on i:
    LAMMPS's ``-(nx x fs) (R - delta/2)`` for both discs (the levers of docs/theory.md
    (33)), in its order of operations."""
    c = -(nx[0] * fs[1] - nx[1] * fs[0])
    return float(c * (ri - 0.5 * delta)), float(c * (rj - 0.5 * delta))
