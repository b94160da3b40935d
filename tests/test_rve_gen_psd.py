"""Sieve curves: the sampled radii follow the mass curve; bad CSV curves are rejected."""

import numpy as np
import pytest

from coupler.errors import InputError
from rve_gen.psd import QUARTZ_SAND, SieveCurve, load_sieve_curve, sample_passing, sample_radii


def iid_sigma(curve, n, dimension=2, m=200_000):
    """Std of the sample's mass percent passing for n iid grains (delta method).

    ``F̂ = Σ a_i 1[D_i <= x] / Σ a_i`` with ``a = D^d``; to first order
    ``Var F̂ = E[a² (1[D <= x] - F)²] / (n E[a]²)``.  Expectations by the
    midpoint rule in number-quantile space (m points).
    """
    D = curve.diameters_from_quantiles((np.arange(m) + 0.5) / m, dimension)
    a = D**dimension
    F = curve.passing_percent / 100.0
    ind = D[None, :] <= curve.aperture_mm[:, None]
    var = np.mean(a**2 * (ind - F[:, None]) ** 2, axis=1) / (n * np.mean(a) ** 2)
    return 100.0 * np.sqrt(var)


@pytest.mark.parametrize("n", [70, 700, 100_000])
def test_sampled_mass_curve_follows_sieve_curve(n):
    # tolerance: 4 standard deviations of iid sampling; the stratified sampler does better
    r = sample_radii(QUARTZ_SAND, n, np.random.default_rng(12345))
    got = sample_passing(r, QUARTZ_SAND.aperture_mm)
    tol = 4.0 * iid_sigma(QUARTZ_SAND, n)
    inner = slice(1, -1)  # 0 % and 100 % hold exactly
    assert np.all(np.abs(got - QUARTZ_SAND.passing_percent)[inner] <= tol[inner])
    assert got[0] == 0.0 and got[-1] == pytest.approx(100.0, abs=1e-9)


def test_number_weighted_sampling_would_fail_the_mass_test():
    # the mass curve used as a *number* distribution must be caught by the test above
    n = 100_000
    u = (np.random.default_rng(1).permutation(n) + 0.5) / n
    c = QUARTZ_SAND
    wrong = 0.5e-3 * np.exp(np.interp(100.0 * u, c.passing_percent, np.log(c.aperture_mm)))
    got = sample_passing(wrong, QUARTZ_SAND.aperture_mm)
    tol = 4.0 * iid_sigma(QUARTZ_SAND, n)
    assert np.any(np.abs(got - QUARTZ_SAND.passing_percent)[1:-1] > tol[1:-1])


def test_inverse_number_cdf_closed_form():
    # one interval [1, 2] mm, d = 2: n(D) ∝ D^-3, so D(u)^-2 = 1 - u (1 - 1/4)
    c = SieveCurve("one", [1.0, 2.0], [0.0, 100.0])
    u = np.array([0.0, 0.25, 0.5, 0.999])
    np.testing.assert_allclose(c.diameters_from_quantiles(u), (1.0 - 0.75 * u) ** -0.5, rtol=1e-14)


def test_number_weights_closed_form():
    # two intervals of equal mass, [1, 2] and [2, 4]: weights ∝ (1 - 1/4) and (1/4 - 1/16)
    c = SieveCurve("two", [1.0, 2.0, 4.0], [0.0, 50.0, 100.0])
    np.testing.assert_allclose(c.number_weights(), np.array([0.75, 0.1875]) / 0.9375)


def test_same_seed_same_radii_different_seed_different():
    a = sample_radii(QUARTZ_SAND, 50, np.random.default_rng(3))
    b = sample_radii(QUARTZ_SAND, 50, np.random.default_rng(3))
    c = sample_radii(QUARTZ_SAND, 50, np.random.default_rng(4))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_passing_interpolates_in_log_aperture():
    c = SieveCurve("one", [1.0, 4.0], [0.0, 100.0])
    assert c.passing(2.0) == pytest.approx(50.0)


def test_csv_curve_is_read_in_either_order(tmp_path):
    f = tmp_path / "sand.csv"
    f.write_text("# sieve analysis\naperture_mm,passing_percent\n2.0,100\n0.5, 40\n\n0.1,0\n")
    c = load_sieve_curve(f)
    np.testing.assert_array_equal(c.aperture_mm, [0.1, 0.5, 2.0])
    np.testing.assert_array_equal(c.passing_percent, [0.0, 40.0, 100.0])
    assert c.name == "sand"


@pytest.mark.parametrize(
    "text, line, words",
    [
        ("0.1,0\n0.5,abc\n1,100\n", 2, "non-numeric"),
        ("0.1,0\n0.5,40,3\n1,100\n", 2, "2 columns"),
        ("0.1,0\n-0.5,40\n1,100\n", 2, "> 0"),
        ("0.1,0\n0.5,140\n1,100\n", 2, "0-100"),
        ("0.1,0\n0.5,60\n0.7,50\n1,100\n", 3, "must not fall"),
        ("0.1,0\n0.5,40\n0.5,50\n1,100\n", 3, "strictly"),
        ("0.1,0\n0.5,40\n0.3,50\n1,100\n", 3, "strictly"),
        ("0.1,5\n0.5,40\n1,100\n", 1, "0 % passing"),
        ("0.1,0\n0.5,40\n1,90\n", 3, "100 % passing"),
        ("0.1,0\n0.5,nan\n1,100\n", 2, "NaN"),
    ],
)
def test_bad_csv_curves_are_rejected_naming_the_line(tmp_path, text, line, words):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(InputError, match=rf"bad\.csv:{line}: .*{words}"):
        load_sieve_curve(f)


def test_csv_with_one_point_or_missing_file_is_rejected(tmp_path):
    f = tmp_path / "one.csv"
    f.write_text("0.1,0\n")
    with pytest.raises(InputError, match="at least two"):
        load_sieve_curve(f)
    with pytest.raises(InputError, match="cannot read"):
        load_sieve_curve(tmp_path / "missing.csv")


def test_builtin_curve_is_documented():
    assert "ASTM C778" in QUARTZ_SAND.source
    meta = QUARTZ_SAND.as_metadata()
    assert meta["psd_name"] == QUARTZ_SAND.name
    np.testing.assert_array_equal(meta["psd_aperture_mm"], QUARTZ_SAND.aperture_mm)


def test_a_byte_order_mark_is_no_part_of_a_sieve_curve(tmp_path):
    """Failed before the fix: the first row of a curve without a header, after a BOM, was
    dropped as if it were the header ("the coarsest aperture must have 100 % passing")."""
    text = "2.0,100\n0.5,40\n0.1,0\n"
    plain, marked = tmp_path / "plain.csv", tmp_path / "marked.csv"
    plain.write_text(text, encoding="utf-8")
    marked.write_text(text, encoding="utf-8-sig")
    a, b = load_sieve_curve(plain), load_sieve_curve(marked)
    np.testing.assert_array_equal(a.aperture_mm, b.aperture_mm)
    np.testing.assert_array_equal(a.passing_percent, b.passing_percent)
