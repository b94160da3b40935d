"""The harmonic normal contact: the law's arithmetic, written once (docs/theory.md (4)-(10)).

One contact c between particles i and j with current branch ``l`` (from i to j),
distance ``|l|``, unit normal ``n = l / |l|`` and radius sum ``r_i + r_j``:

    eps  = r_i + r_j - |l|                           (4)   overlap, contact iff eps >= 0
    E_c  = kn eps^2 / 2                              (6)   [J per unit thickness]
    f_c  = -kn eps n                                 (7)   force on i from j
    k_c  = d f_c / d l = kn [(r_i + r_j)/|l| n (x) n - (eps/|l|) I]     (10), §7
         = kn (a l (x) l - b I),  a = (r_i + r_j)/|l|^3,  b = eps/|l|

Every kernel (native affine, native relaxed, FIRE, the LAMMPS engines' sums, the
generator) calls these helpers with scalars: ``inline="always"``, no arrays or
tuples, so numba inlines them into the loops at no measurable cost (a helper
that took a tuple of arrays once made a loop 2.2x slower).  They are plain
arithmetic, so numpy arrays work too (called from Python, numba compiles an
array version with the same IEEE operations).

The law is linear in kn.  The affine kernels and FIRE sum it at ``kn = 1`` and
scale by kn (and 1/V) once at the end; the relaxed kernels pass kn.  Either way
the operations of a term are the ones written here: ``force(1.0, eps)`` is
``-eps`` exactly, and ``energy(1.0, eps)`` is ``0.5 eps eps``.

This module is the ``harmonic`` normal sub-model of :mod:`coupler.micro.contact`;
it keeps no per-contact history (``HISTORY = 0``).  LAMMPS's ``hooke`` normal
model with zero damping is the same spring (``coupler.micro.contact.law``).
"""

from __future__ import annotations

from numba import njit

#: per-contact history values this sub-model keeps (none: the normal spring is elastic)
HISTORY = 0


@njit(cache=True, inline="always", error_model="numpy")
def overlap(radius_sum, distance):
    """``eps = r_i + r_j - |l|`` [m] (docs/theory.md (4)); a contact iff eps >= 0."""
    return radius_sum - distance


@njit(cache=True, inline="always", error_model="numpy")
def energy(kn, eps):
    """``E_c = kn eps^2 / 2`` [J per unit thickness in 2D] (docs/theory.md (6)) of a contact
    with overlap ``eps`` >= 0 [m] and stiffness ``kn`` [2D: N/m^2]."""
    return 0.5 * kn * eps * eps


@njit(cache=True, inline="always", error_model="numpy")
def force(kn, eps):
    """The normal force on i from j along n, ``-kn eps`` [2D: N/m] (docs/theory.md (7)):
    ``f_c = force(kn, eps) n``."""
    return -kn * eps


@njit(cache=True, inline="always", error_model="numpy")
def stiffness(eps, distance):
    """``(a, b)`` of ``k_c = kn (a l (x) l - b I)`` [1/m^2, 1/m] (docs/theory.md (10), §7):
    ``a = (r_i + r_j) / |l|^3``, written ``(eps + |l|) / |l|^3``, and ``b = eps / |l|``.

    The stiffness is linear in kn, so these are its coefficients per unit kn; a kernel
    that needs the ``n (x) n`` form has ``k_n / kn = a |l|^2`` and ``k_g / kn = b``.
    """
    q = 1.0 / distance
    return (eps + distance) * q * q * q, eps * q


@njit(cache=True, inline="always", error_model="numpy")
def geometric_bound(eps, distance):
    """``eps / |l|``, by division: the geometric stiffness per unit kn (``b`` of
    :func:`stiffness`, which multiplies by ``1/|l|`` instead) as the Gershgorin bound of
    K_ww's negative part sums it (``relaxed.newton.newton_direction``).  Kept apart on
    purpose: near jamming the minimum a relaxation finds depends on the last bit of that
    bound (the shifts it sets decide between saddles)."""
    return eps / distance


@njit(cache=True, inline="always", error_model="numpy")
def gauss_newton(distance):
    """``1 / |l|^2``: the Gauss-Newton part of k_c is ``kn l (x) l / |l|^2 = kn n (x) n`` (the
    stiffness along n at a fixed normal, ``d|f_c|/d eps = kn``), which is all a rattler's
    contacts keep in K_ww."""
    return 1.0 / (distance * distance)
