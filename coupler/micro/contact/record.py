"""The per-contact record: one type for every engine's contacts (docs/theory.md (2)-(7), (13)).

An engine's ``contacts(F)`` returns one, the relaxed kernels iterate on one, the
cross-checks compare two (in canonical order, :meth:`Contacts.canonical`), the plots
draw one.  Forces are a function of the law (:meth:`Contacts.with_forces`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from coupler.micro.contact import harmonic, keys


@dataclass(frozen=True)
class Contacts:
    """Touching pair/images of one RVE in one state (each contact once).

    Attributes
    ----------
    i, j : ndarray (C,) int
        Particle indices (0-based, RVE order); ``i == j`` is a self-image contact.
    image : ndarray (C, d) int
        Cell image n of j (docs/theory.md (2)).
    branch : ndarray (C, d)
        Reference branch vector ``L = X_j - X_i + H n`` [m].
    current_branch : ndarray (C, d)
        ``l = F L`` (affine, (3)) or ``F L + w_j - w_i`` (relaxed, (13)) [m].
    overlap : ndarray (C,)
        ``eps = r_i + r_j - |l|`` [m] (4); >= 0 for a contact, any sign in a held set.
    distance : ndarray (C,), optional
        ``|l|`` [m]; computed from ``current_branch`` where not given (the kernels give
        their own, so that the record holds the bits they summed).
    force : ndarray (C, d), optional
        Force on i from j [2D: N/m] ((7)); None until a law is applied.
    index : ndarray (C,) int, optional
        Rows of the candidate or neighbour list the contacts came from.
    sliding : ndarray (C,) bool, optional
        Frictional contacts: whether the contact slides (on the Coulomb cone,
        docs/theory.md (35)); None for a frictionless law.
    """

    i: np.ndarray
    j: np.ndarray
    image: np.ndarray
    branch: np.ndarray
    current_branch: np.ndarray
    overlap: np.ndarray
    distance: np.ndarray | None = None
    force: np.ndarray | None = None
    index: np.ndarray | None = None
    sliding: np.ndarray | None = None

    def __post_init__(self):
        if self.distance is None:
            l = self.current_branch
            object.__setattr__(self, "distance", np.sqrt(np.sum(l * l, axis=1)))

    def __len__(self) -> int:
        return len(self.i)

    @property
    def normal(self) -> np.ndarray:
        """Unit normals n_ij from i to j (docs/theory.md (5))."""
        return self.current_branch / self.distance[:, None]

    @property
    def pair(self) -> np.ndarray:
        """Mask of contacts between two particles (not self-images)."""
        return self.i != self.j

    def key(self) -> np.ndarray:
        """The contact identity rows (i, j, n) (C, 2 + d) (:func:`keys.rows`), in record order."""
        return keys.rows(self.i, self.j, self.image)

    def subset(self, mask: np.ndarray) -> Contacts:
        """The contacts selected by ``mask`` (C,) bool (or indices), in the same order."""
        return Contacts(
            self.i[mask],
            self.j[mask],
            self.image[mask],
            self.branch[mask],
            self.current_branch[mask],
            self.overlap[mask],
            self.distance[mask],
            None if self.force is None else self.force[mask],
            None if self.index is None else self.index[mask],
            None if self.sliding is None else self.sliding[mask],
        )

    def with_forces(self, kn: float) -> Contacts:
        """The record with the harmonic normal forces ``f = -kn eps n`` (docs/theory.md (7))."""
        f = harmonic.force(float(kn), self.overlap)[:, None] * self.normal
        return replace(self, force=f)

    def canonical(self) -> Contacts:
        """Every contact in canonical orientation (``keys.orient``) and the records sorted in
        canonical order (``keys.order``): two engines' records compared row by row."""
        i, j, image, flip = keys.orient(self.i, self.j, self.image)
        s = np.where(flip, -1.0, 1.0)[:, None]
        order = keys.order(i, j, image)
        return Contacts(
            i[order],
            j[order],
            image[order],
            (s * self.branch)[order],
            (s * self.current_branch)[order],
            self.overlap[order],
            self.distance[order],
            None if self.force is None else (s * self.force)[order],
            None if self.index is None else self.index[order],
            None if self.sliding is None else self.sliding[order],
        )


#: the name engines' ``contacts(F)`` return type has in the engine interface
ContactSet = Contacts
