"""Rolling resistance: a spring k_r with a slider mu_r on the relative rolling of two discs,
written once (LAMMPS's ``rolling sds KR 0 MUR``; docs/friction.md, "The contact law along
a path").

One 2D contact c = (i, j, n) with the effective radius ``R_eff = r_i r_j / (r_i + r_j)``
over an increment from the committed state to the trial: the rolling displacement
``drho = R_eff (dth_i - dth_j)`` [m] (the relative rotation of the discs: a superposed
rigid rotation adds the same angle to both, so it is objective, like docs/theory.md
(34)), the one-step return mapping of the rolling history ``rho`` against ``mu_r fn``
(the same spring-slider as (35), :func:`coupler.micro.contact.tangential.return_map`
with ``k_r, mu_r``), and the rolling torques ``-R_eff k_r rho`` on i and ``+R_eff k_r rho``
on j (they add to the torques of (36); the rolling moment has no force).  Scalar inline
kernels, as :mod:`~coupler.micro.contact.tangential`; ``lammps_step`` and
``lammps_torque`` are LAMMPS's own arithmetic for the path driver.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from coupler.micro.contact import tangential

#: per-contact history values in 2D (the rolling spring's elongation rho [m])
HISTORY = 1


@njit(cache=True, inline="always", error_model="numpy")
def effective_radius(r_i, r_j):
    """``R_eff = r_i r_j / (r_i + r_j)`` [m], in LAMMPS's order of operations."""
    return r_i * r_j / (r_i + r_j)


@njit(cache=True, inline="always", error_model="numpy")
def slip(reff, dth_i, dth_j):
    """The rolling displacement over the increment, ``R_eff (dth_i - dth_j)`` [m]."""
    return reff * (dth_i - dth_j)


@njit(cache=True, inline="always", error_model="numpy")
def torque(reff, kr, rho):
    """The rolling torque on i, ``-R_eff k_r rho`` [N] (on j: its opposite)."""
    return -reff * (kr * rho)


def return_map(kr, mur, fn, rho_trial):
    """``(rho, sliding)``: the spring-slider of (35) with ``k_r`` [N/m^2] and ``mu_r``."""
    rho, sliding, _ = tangential.return_map(kr, mur, fn, rho_trial)
    return rho, sliding


def lammps_step(hr, nx, w_rel, reff, dt, kr, mur, fn, update=True):
    """One force computation of LAMMPS's ``rolling sds KR 0 MUR``
    (``GranSubModRollingSDS::calculate_forces``, 22 Jul 2025, zero damping) for a
    touching 2D pair, in LAMMPS's own variables and order of operations.

    Parameters
    ----------
    hr : sequence of 2 floats
        The stored rolling history [m] (zero for a new contact).
    nx : sequence of 2 floats
        The unit normal from j to i (:func:`coupler.micro.contact.tangential.lammps_geometry`).
    w_rel : float
        ``omega_i - omega_j`` [rad/s] (z components).
    reff : float
        :func:`effective_radius` [m].
    dt : float
        The time step [s].
    kr, mur : float
        Rolling stiffness [N/m^2] and rolling friction coefficient.
    fn : float
        The normal force ``kn delta`` [N/m].
    update : bool
        False: a computation without history update (a run's setup, ``compute
        pair/local``): unlike the tangential model's, it leaves the stored history as it was.

    Returns
    -------
    hr : tuple
        The stored rolling history after the computation [m].
    fr : tuple
        LAMMPS's rolling "force" ``-kr hr``, capped at ``mur fn`` [N/m].
    sliding : bool
        Whether the cap acted.

    Notes
    -----
    ``vrl = R_eff (omega_i - omega_j) z x nx``; the history is turned onto the tangent
    plane keeping its length where ``|hr . nx| kr > 1e-10 mur fn``, then ``hr += dt vrl``,
    then the cap (``hr = (-mur fn (1/kr)(1/|fr|)) fr``).  In 2D the history is
    ``rho z x nx`` with rho the rolling displacement of :func:`slip`.  LAMMPS negates this
    history where its neighbour list stores the pair the other way round (as it must for
    the tangential one, but ``vrl`` does not change sign when i and j swap): a pair that
    turns past 180 degrees in LAMMPS's bins gets its rolling torque reversed
    (tests/test_contact_path.py); the path driver does not model the neighbour list.
    """
    h0, h1 = float(hr[0]), float(hr[1])
    n0, n1 = float(nx[0]), float(nx[1])
    frcrit = mur * fn
    # vrl = reff (relrot x nx), relrot = (0, 0, w_rel)
    vrl0, vrl1 = reff * (0.0 - w_rel * n1), reff * (w_rel * n0)
    if update:
        rolldotn = h0 * n0 + h1 * n1
        if abs(rolldotn) * kr > tangential.LAMMPS_EPSILON * frcrit:
            rollmag = np.sqrt(h0 * h0 + h1 * h1)
            h0, h1 = h0 - rolldotn * n0, h1 - rolldotn * n1
            prjmag = np.sqrt(h0 * h0 + h1 * h1)
            scale = rollmag / prjmag if prjmag > 0.0 else 0.0
            h0, h1 = scale * h0, scale * h1
        h0, h1 = h0 + dt * vrl0, h1 + dt * vrl1
    t0, t1 = h0, h1
    fr0, fr1 = -kr * t0, -kr * t1
    magfr = np.sqrt(fr0 * fr0 + fr1 * fr1)
    sliding = bool(magfr > frcrit)
    if sliding:
        if np.sqrt(t0 * t0 + t1 * t1) != 0.0:
            k_inv, magfr_inv = 1.0 / kr, 1.0 / magfr
            factor = -frcrit * k_inv * magfr_inv
            t0, t1 = factor * fr0, factor * fr1
            ratio = frcrit * magfr_inv
            fr0, fr1 = ratio * fr0, ratio * fr1
        else:
            fr0, fr1 = 0.0, 0.0
    if update:
        h0, h1 = t0, t1
    return (float(h0), float(h1)), (float(fr0), float(fr1)), sliding


def lammps_torque(nx, fr, reff):
    """LAMMPS's rolling torque on i, ``R_eff (nx x fr)`` [N] (z; on j: its opposite)."""
    return float(reff * (nx[0] * fr[1] - nx[1] * fr[0]))
