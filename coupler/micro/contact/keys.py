"""The identity of a contact: (i, j, n), its canonical orientation and order, written once.

A contact is an unordered pair of particles and the periodic image of the
second (docs/theory.md (2)): ``(i, j, n)`` and ``(j, i, -n)`` are the same
contact, with branch vectors of opposite sign.  Its **canonical form** has
``n`` lexicographically positive (first non-zero component > 0), or ``n = 0``
and ``i < j``; a self-image contact (``i == j``) always has ``n != 0``.
Contact sets are kept in the **canonical order**, sorted by ``(i, j, n)``
(candidate lists by reach first, then the same keys), so that sums over
contacts, comparisons between engines and per-contact history do not depend
on how a contact was found.

The key of a contact set is the ``(C, 2 + d)`` int64 array of rows
``(i, j, n_0, .., n_{d-1})`` (:func:`rows`); two sets are compared, and a
history carried from one to the other, by these rows.  A packed int64 code
(:func:`code`, :func:`codes`) orders keys as the rows do while every image
component is below ``IMAGE_HALF`` and the particle count fits 63 bits.

Per-contact history (the slot of the frictional sub-models of
:mod:`coupler.micro.contact`): a set's values ``(C, h)``, ``h`` the history
size the law declares, travel with its key rows; :func:`carry` moves them to
another set's rows (new contacts start at zero, opened ones are dropped).
"""

from __future__ import annotations

import hashlib

import numpy as np
from numba import njit

#: half-width of the image components a packed code holds
IMAGE_HALF = 1 << 10


# ------------------------------------------------------------------ orientation


def lexicographic_sign(image: np.ndarray) -> np.ndarray:
    """Sign of the first non-zero component of each image (C, d) (0 for n = 0)."""
    nonzero = image != 0
    first = np.argmax(nonzero, axis=1)
    return np.sign(image[np.arange(len(image)), first]) * nonzero.any(axis=1)


def flipped(i: np.ndarray, j: np.ndarray, image: np.ndarray) -> np.ndarray:
    """Mask of the contacts (C,) not in canonical orientation (module docstring)."""
    sign = lexicographic_sign(image)
    return (sign < 0) | ((sign == 0) & (i > j))


def orient(i: np.ndarray, j: np.ndarray, image: np.ndarray):
    """``(i, j, image, flip)``: every contact in canonical orientation, and the mask of
    those that were flipped (their branch vectors change sign)."""
    flip = flipped(i, j, image)
    return (
        np.where(flip, j, i),
        np.where(flip, i, j),
        np.where(flip[:, None], -image, image),
        flip,
    )


@njit(cache=True, inline="always")
def flips(lead, a, b):
    """Whether the contact (a, b, n) is flipped to its canonical form, given ``lead``, the
    sign of the first non-zero component of n (0 for n = 0): the scalar form of
    :func:`flipped`, for compiled loops."""
    return lead < 0 or (lead == 0 and a > b)


# ------------------------------------------------------------------ order


def _images(image) -> np.ndarray:
    """Images as a (C, d) array (a (C,) array is d = 1)."""
    image = np.asarray(image)
    return image[:, None] if image.ndim == 1 else image


def order(i: np.ndarray, j: np.ndarray, image: np.ndarray, first=None) -> np.ndarray:
    """The permutation sorting contacts by ``(first, i, j, n_0, .., n_{d-1})`` (``first``,
    e.g. a candidate's reach, optional): the canonical order (a stable lexicographic
    sort, so equal keys keep their order)."""
    image = _images(image)
    keys = [image[:, k] for k in range(image.shape[1] - 1, -1, -1)] + [j, i]
    if first is not None:
        keys.append(first)
    return np.lexsort(keys)


def rows(i: np.ndarray, j: np.ndarray, image: np.ndarray) -> np.ndarray:
    """The key of a contact set: rows ``(i, j, n...)`` (C, 2 + d) int64, in the set's order."""
    return np.column_stack([i, j, _images(image)]).astype(np.int64)


def digest(key: np.ndarray) -> np.ndarray:
    """A 16-byte BLAKE2 digest (16,) uint8 of a contact set's key rows (order matters)."""
    data = np.ascontiguousarray(np.asarray(key, dtype=np.int64)).tobytes()
    return np.frombuffer(hashlib.blake2b(data, digest_size=16).digest(), dtype=np.uint8).copy()


# ------------------------------------------------------------------ packed codes


@njit(cache=True)
def fits(n_particles, d):
    """Whether :func:`code` is injective in 63 bits for this many particles in d dimensions."""
    return float(n_particles) ** 2 * float(2 * IMAGE_HALF) ** d < 2.0**62


@njit(cache=True)
def code(i, j, image, n_particles):
    """One int64 per contact (i, j, image (d,)), increasing in the canonical order while every
    image component is below ``IMAGE_HALF`` in magnitude (-1 otherwise)."""
    v = i * n_particles + j
    for r in range(len(image)):
        if abs(image[r]) >= IMAGE_HALF:
            return -1
        v = v * (2 * IMAGE_HALF) + (image[r] + IMAGE_HALF)
    return v


def codes(i, j, image, n_particles: int) -> np.ndarray | None:
    """:func:`code` of every contact (C,) int64, or None where an image component or the
    particle count is too large for 63 bits (compare :func:`rows` then)."""
    image = _images(np.asarray(image, dtype=np.int64))
    d = image.shape[1]
    if not fits(n_particles, d) or np.abs(image).max(initial=0) >= IMAGE_HALF:
        return None
    base = 2 * IMAGE_HALF
    out = np.asarray(i, dtype=np.int64) * n_particles + np.asarray(j, dtype=np.int64)
    for a in range(d):
        out = out * base + (image[:, a] + IMAGE_HALF)
    return out


def packed_order(i, j, image, n_particles: int) -> np.ndarray:
    """:func:`order` (without ``first``) through the packed codes where they fit: the same
    permutation for distinct contacts, one argsort of an int64 array instead of a
    lexicographic sort over 2 + d keys."""
    c = codes(i, j, image, n_particles)
    if c is None:
        return order(i, j, image)
    return np.argsort(c)


# ------------------------------------------------------------------ matching sets


def find(key: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """Positions in ``key`` (K, 2 + d) of the rows of ``wanted`` (W, 2 + d), -1 where absent.

    Neither needs to be sorted; rows are distinct within each.
    """
    key = np.asarray(key, dtype=np.int64)
    wanted = np.asarray(wanted, dtype=np.int64)
    out = np.full(len(wanted), -1, dtype=np.int64)
    if len(key) == 0 or len(wanted) == 0:
        return out
    n = int(max(key[:, :2].max(), wanted[:, :2].max())) + 1
    mine = codes(key[:, 0], key[:, 1], key[:, 2:], n)
    want = codes(wanted[:, 0], wanted[:, 1], wanted[:, 2:], n)
    if mine is not None and want is not None:
        at = np.argsort(mine)
        pos = np.searchsorted(mine[at], want)
        pos[pos == len(mine)] = 0
        hit = mine[at][pos] == want
        out[hit] = at[pos[hit]]
        return out
    both = np.concatenate([key, wanted])
    _, inverse = np.unique(both, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    where = np.full(inverse.max() + 1, -1, dtype=np.int64)
    where[inverse[: len(key)]] = np.arange(len(key))
    return where[inverse[len(key) :]]


def member(i, j, image, wanted: np.ndarray) -> np.ndarray:
    """Positions (ascending) of the contacts ``(i, j, image)`` (K,), (K,), (K, d) whose key is
    among the rows of ``wanted`` (W, 2 + d) (one int64 search each where the packed codes
    fit)."""
    wanted = np.asarray(wanted, dtype=np.int64)
    if len(i) == 0 or len(wanted) == 0:
        return np.zeros(0, dtype=np.int64)
    n = int(max(i.max(), j.max(), wanted[:, :2].max())) + 1
    mine = codes(i, j, image, n)
    want = codes(wanted[:, 0], wanted[:, 1], wanted[:, 2:], n)
    if mine is not None and want is not None:
        want = np.sort(want)
        at = np.searchsorted(want, mine)
        at[at == len(want)] = 0
        return np.flatnonzero(want[at] == mine)
    key = rows(i, j, image)
    both = np.concatenate([key, wanted])
    _, inverse = np.unique(both, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    hit = np.zeros(inverse.max() + 1, dtype=bool)
    hit[inverse[len(key) :]] = True
    return np.flatnonzero(hit[inverse[: len(key)]])


@njit(cache=True)
def match_sorted(key, wanted):
    """Index in ``key`` of each row of ``wanted`` (-1 where absent); both (K, m) int64 and in
    the canonical order (a merge, compiled)."""
    K, m = key.shape
    out = np.full(len(wanted), -1, dtype=np.int64)
    k = 0
    for t in range(len(wanted)):
        while k < K:
            cmp = 0
            for r in range(m):
                if key[k, r] != wanted[t, r]:
                    cmp = -1 if key[k, r] < wanted[t, r] else 1
                    break
            if cmp < 0:
                k += 1
                continue
            if cmp == 0:
                out[t] = k
            break
    return out


def carry(old_key: np.ndarray, old_values: np.ndarray, new_key: np.ndarray) -> np.ndarray:
    """Per-contact history values (C_new, h) of the set ``new_key``, taken from the set
    ``old_key`` with values ``old_values`` (C_old, h): a contact in both keeps its values,
    a new contact starts at zero, a contact no longer in the set is dropped."""
    old_values = np.asarray(old_values, dtype=float)
    old_values = old_values[:, None] if old_values.ndim == 1 else old_values
    out = np.zeros((len(new_key), old_values.shape[1]))
    at = find(old_key, new_key)
    hit = at >= 0
    out[hit] = old_values[at[hit]]
    return out
