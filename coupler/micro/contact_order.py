"""One canonical order of a contact set, so that engines can be compared contact by contact.

Each unordered pair/image appears once in a :class:`ContactSet`, but as
``(i, j, n)`` or as ``(j, i, -n)``.  The canonical form, the one the native
candidate list uses, has ``n`` lexicographically positive, or ``n = 0`` and
``i < j``; rows are sorted by ``(i, j, n)``.
"""

from __future__ import annotations

import numpy as np

from coupler.micro.engine import ContactSet


def _lexicographic_sign(image: np.ndarray) -> np.ndarray:
    """Sign of the first non-zero component of each image (0 for n = 0)."""
    nonzero = image != 0
    first = np.argmax(nonzero, axis=1)
    return np.sign(image[np.arange(len(image)), first]) * nonzero.any(axis=1)


def canonical_contacts(cs: ContactSet) -> ContactSet:
    """``cs`` with every contact in canonical orientation and canonical row order."""
    sign = _lexicographic_sign(cs.image)
    flip = (sign < 0) | ((sign == 0) & (cs.i > cs.j))
    s = np.where(flip, -1.0, 1.0)[:, None]
    i = np.where(flip, cs.j, cs.i)
    j = np.where(flip, cs.i, cs.j)
    image = np.where(flip[:, None], -cs.image, cs.image)
    keys = [image[:, k] for k in range(image.shape[1] - 1, -1, -1)] + [j, i]
    order = np.lexsort(keys)
    return ContactSet(
        i=i[order],
        j=j[order],
        image=image[order],
        branch=(s * cs.branch)[order],
        current_branch=(s * cs.current_branch)[order],
        overlap=cs.overlap[order],
        force=(s * cs.force)[order],
    )
