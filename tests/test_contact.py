"""The contact home (coupler/micro/contact): the harmonic law against docs/theory.md (4)-(10),
the contact identity (orientation, order, matching, history), the law as data and its
LAMMPS lines."""

import numpy as np
import pytest

from coupler.errors import InputError
from coupler.lammps.runtime import render_template
from coupler.micro.contact import ContactLaw, harmonic, keys
from coupler.micro.contact.record import Contacts


def test_harmonic_terms_are_those_of_the_theory():
    kn, rs, dist = 2.8e7, 1.0e-3, 0.9995e-3
    eps = harmonic.overlap(rs, dist)
    assert eps == rs - dist  # (4)
    assert harmonic.energy(kn, eps) == pytest.approx(0.5 * kn * eps**2, rel=1e-15)  # (6)
    assert harmonic.force(kn, eps) == -kn * eps  # (7): f = force n
    assert harmonic.force(1.0, eps) == -eps and harmonic.energy(1.0, eps) == 0.5 * eps * eps


def test_harmonic_stiffness_is_the_derivative_of_the_force():
    """k_c = d f_c / d l = kn (a l l - b I) (10), by central differences of f(l) = force n."""
    kn, rs = 3.0, 2.0
    l = np.array([1.3, 0.55])

    def f(v):
        dist = np.linalg.norm(v)
        return harmonic.force(kn, harmonic.overlap(rs, dist)) * v / dist

    dist = np.linalg.norm(l)
    a, b = harmonic.stiffness(harmonic.overlap(rs, dist), dist)
    k = kn * (a * np.outer(l, l) - b * np.eye(2))
    h = 1e-6
    fd = np.column_stack([(f(l + h * e) - f(l - h * e)) / (2 * h) for e in np.eye(2)])
    assert np.abs(k - fd).max() <= 1e-8 * np.abs(k).max()
    # the n n form of (10): (r_i + r_j)/|l| n n - eps/|l| I
    n = l / dist
    eps = rs - dist
    assert np.allclose(k, kn * ((rs / dist) * np.outer(n, n) - (eps / dist) * np.eye(2)))
    assert harmonic.geometric_bound(eps, dist) == pytest.approx(b, rel=1e-15)
    assert kn * harmonic.gauss_newton(dist) * np.outer(l, l) == pytest.approx(kn * np.outer(n, n))


def test_helpers_take_arrays_as_well_as_scalars():
    eps = np.array([0.0, 1e-3, 2e-3])
    assert np.array_equal(harmonic.force(2.0, eps), -2.0 * eps)
    assert np.array_equal(harmonic.overlap(np.ones(3), eps), 1.0 - eps)


def _contacts():
    i = np.array([3, 1, 2, 2, 0])
    j = np.array([1, 3, 2, 0, 0])
    image = np.array([[0, 0], [0, -1], [-1, 0], [0, 1], [1, -1]])
    return i, j, image


def test_orientation_is_canonical_and_flips_what_it_must():
    i, j, image = _contacts()
    oi, oj, oimage, flip = keys.orient(i, j, image)
    assert flip.tolist() == [True, True, True, False, False]
    # n lexicographically positive, or n = 0 and i < j
    for a, b, n in zip(oi, oj, oimage, strict=True):
        nz = n[n != 0]
        assert (nz[0] > 0) if len(nz) else a < b
    # the scalar form agrees
    for a, b, n, f in zip(i, j, image, flip, strict=True):
        nz = n[n != 0]
        lead = 0 if not len(nz) else int(np.sign(nz[0]))
        assert keys.flips(lead, a, b) == f


def test_orders_packed_and_lexicographic_agree_and_sort_by_i_j_n():
    rng = np.random.default_rng(0)
    i, j = rng.integers(0, 40, 300), rng.integers(0, 40, 300)
    image = rng.integers(-3, 4, (300, 2))
    key = np.unique(np.column_stack([i, j, image]), axis=0)
    key = key[rng.permutation(len(key))]
    i, j, image = key[:, 0], key[:, 1], key[:, 2:]
    o = keys.order(i, j, image)
    assert np.array_equal(keys.packed_order(i, j, image, 40), o)
    sorted_rows = key[o].tolist()
    assert sorted_rows == sorted(sorted_rows)
    reach = rng.random(len(key))
    o2 = keys.order(i, j, image, first=reach)
    assert np.all(np.diff(reach[o2]) >= 0)
    # codes increase with the canonical order; a too large image has none
    c = keys.codes(i, j, image, 40)
    assert np.all(np.diff(c[o]) > 0)
    assert keys.codes(np.array([1]), np.array([2]), np.array([[keys.IMAGE_HALF, 0]]), 10) is None
    assert keys.code(1, 2, np.array([keys.IMAGE_HALF, 0]), 10) == -1


@pytest.mark.parametrize("packed", [True, False])
def test_matching_finds_exactly_the_shared_contacts(packed):
    rng = np.random.default_rng(1)
    big = 0 if packed else 5000  # an image beyond the packed codes takes the row comparison
    key = np.unique(rng.integers(0, 30, (200, 4)), axis=0)
    key[-1, 2] = big or key[-1, 2]
    wanted = np.concatenate([key[rng.random(len(key)) < 0.5], [[99, 98, 7, 7]]])
    wanted = wanted[rng.permutation(len(wanted))]
    want_set = set(map(tuple, wanted.tolist()))
    expect = np.flatnonzero([tuple(r) in want_set for r in key.tolist()])
    assert np.array_equal(keys.member(key[:, 0], key[:, 1], key[:, 2:], wanted), expect)
    at = keys.find(key, wanted)
    for t, row in enumerate(wanted.tolist()):
        assert (
            (at[t] < 0)
            if tuple(row) not in set(map(tuple, key.tolist()))
            else (key[at[t]].tolist() == row)
        )
    ordered = key[keys.order(key[:, 0], key[:, 1], key[:, 2:])]
    wanted_sorted = wanted[keys.order(wanted[:, 0], wanted[:, 1], wanted[:, 2:])]
    got = keys.match_sorted(ordered, wanted_sorted)
    for t, row in enumerate(wanted_sorted.tolist()):
        assert (got[t] < 0) == (tuple(row) not in set(map(tuple, key.tolist())))
        if got[t] >= 0:
            assert ordered[got[t]].tolist() == row


def test_history_is_carried_by_contact_identity():
    old = np.array([[0, 1, 0, 0], [0, 2, 1, 0], [3, 4, 0, -1]])
    values = np.array([[1.5], [-2.0], [4.0]])
    new = np.array([[3, 4, 0, -1], [5, 6, 0, 0], [0, 1, 0, 0]])  # one kept, one new, order
    assert keys.carry(old, values, new).tolist() == [[4.0], [0.0], [1.5]]
    assert keys.carry(old, values[:, 0], new[:0]).shape == (0, 1)


def test_digest_depends_on_the_set_and_its_order():
    key = np.array([[0, 1, 0, 0], [2, 3, 1, 0]])
    assert np.array_equal(keys.digest(key), keys.digest(key.copy()))
    assert not np.array_equal(keys.digest(key), keys.digest(key[::-1]))
    assert keys.digest(key).shape == (16,) and keys.digest(key).dtype == np.uint8


def test_canonical_record_flips_branches_and_forces_with_the_orientation():
    i, j, image = _contacts()
    L = np.arange(10.0).reshape(5, 2) + 1.0
    c = Contacts(i, j, image, L, 2.0 * L, np.full(5, 1e-3)).with_forces(10.0)
    cc = c.canonical()
    _, _, _, flip = keys.orient(i, j, image)
    o = keys.order(*keys.orient(i, j, image)[:3])
    s = np.where(flip, -1.0, 1.0)[o, None]
    assert np.array_equal(cc.branch, s * L[o]) and np.array_equal(cc.force, s * c.force[o])
    # f = -kn eps n (7)
    assert np.allclose(c.force, -10.0 * 1e-3 * (2.0 * L) / c.distance[:, None])
    assert np.array_equal(c.subset(c.i > 1).i, i[i > 1])


def test_contact_law_validates_its_stiffness_in_one_line():
    assert ContactLaw(2.8e7).kn == 2.8e7
    for bad in (0.0, -1.0, np.inf, np.nan, 1.7e308, "x"):
        with pytest.raises(InputError, match="kn"):
            ContactLaw(bad)
    with pytest.raises(InputError, match="normal contact model"):
        ContactLaw(1.0, normal="hertz")
    assert ContactLaw(1.0).history_size() == 0 and not ContactLaw(1.0).frictional


def test_lammps_lines_render_the_law_as_the_templates_had_it():
    law = ContactLaw(2.8e7)
    g = law.lammps_pair("granular")
    assert g == {
        "pair_style": "granular",
        "pair_coeff": "* * hooke 28000000.0 0.0 tangential linear_nohistory 0.0 0.0 damping "
        "velocity",
    }
    assert law.lammps_pair("gran/hooke") == {
        "pair_style": "gran/hooke 28000000.0 0.0 0.0 0.0 0.0 0",
        "pair_coeff": "* *",
    }
    text = render_template("pack_setup", side=1.0, skin=0.1, dimension=2, zlo=-0.5, zhi=0.5, **g)
    assert "pair_coeff      * * hooke 28000000.0 0.0 tangential linear_nohistory" in text
    with pytest.raises(ValueError):
        law.lammps_pair("lj/cut")
