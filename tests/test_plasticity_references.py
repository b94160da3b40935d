"""The classical references of issue 24 item 3 (coupler/validation/limit_analysis).

User docs: docs/validation.md, "Classical references".

Prandtl's bearing capacity against tabulated factors; Bishop's simplified method against
a published factor of safety (ACADS 1(a)), Taylor's phi = 0 stability numbers, closed
forms (a phi = 0 circle integrated exactly, the infinite slope); the limit gravity
factor's definition; bad input refused.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from coupler.errors import InputError
from coupler.validation.limit_analysis.bearing import (
    bearing_factor_nc,
    bearing_factor_nq,
    friction_angle_from_net_pressure,
    net_pressure,
    ultimate_pressure,
)
from coupler.validation.limit_analysis.bishop import Soil, bishop, fellenius, gravity_factor
from coupler.validation.limit_analysis.ground import LineLoad, StripLoad, ground, slices
from coupler.validation.limit_analysis.search import (
    circle_factor,
    critical_circle,
    limit_gravity_factor,
)

# --- bearing capacity -------------------------------------------------------------------

#: (phi [deg], N_c, N_q) as printed, two decimals: the Foundation Engineering Handbook
#: table (geotechnicalinfo.com, "bearing_capacity_factors"), phi = 10 deg from the GEO5
#: help table "Bearing capacity factors N" (the handbook prints 8.35, GEO5 8.34; the
#: formula gives 8.3449)
TABLE = [
    (0.0, 5.14, 1.00),
    (10.0, 8.34, 2.47),
    (20.0, 14.83, 6.40),
    (25.0, 20.72, 10.66),
    (30.0, 30.14, 18.40),
    (35.0, 46.12, 33.30),
    (40.0, 75.31, 64.20),
]


@pytest.mark.parametrize(("phi", "nc", "nq"), TABLE)
def test_bearing_factors_match_the_tables_to_their_last_digit(phi, nc, nq):
    assert abs(bearing_factor_nc(phi) - nc) <= 0.005
    assert abs(bearing_factor_nq(phi) - nq) <= 0.005


def test_nc_tends_to_prandtls_punch_as_phi_goes_to_zero():
    assert bearing_factor_nc(0.0) == 2.0 + math.pi
    assert bearing_factor_nq(0.0) == pytest.approx(1.0, abs=1e-15)  # tan^2(45 deg)
    d = [bearing_factor_nc(p) - (2.0 + math.pi) for p in (1e-2, 1e-3, 1e-4)]
    # linear approach: each tenth of phi a tenth of the gap (no cancellation blow-up)
    assert d[0] > 0 and abs(d[1] / d[0] - 0.1) < 1e-3 and abs(d[2] / d[1] - 0.1) < 1e-3


def test_ultimate_and_net_pressure():
    phi, p0, c = 30.0, 28e3, 5e3
    assert ultimate_pressure(phi, p0, c) == pytest.approx(
        c * bearing_factor_nc(phi) + p0 * bearing_factor_nq(phi), rel=1e-15
    )
    assert net_pressure(phi, p0) == pytest.approx(p0 * (bearing_factor_nq(phi) - 1), rel=1e-15)
    assert net_pressure(0.0, p0, c) == pytest.approx((2 + math.pi) * c, rel=1e-15)


@pytest.mark.parametrize("phi", [0.5, 12.0, 30.0, 47.0])
def test_friction_angle_from_net_pressure_inverts_nq(phi):
    p0 = 28e3
    assert friction_angle_from_net_pressure(net_pressure(phi, p0), p0) == pytest.approx(
        phi, abs=1e-9
    )


@pytest.mark.parametrize(
    "call",
    [
        lambda: bearing_factor_nq(-1.0),
        lambda: bearing_factor_nq(90.0),
        lambda: bearing_factor_nc(float("nan")),
        lambda: bearing_factor_nq("thirty"),
        lambda: ultimate_pressure(30.0, 1e3, c=-1.0),
        lambda: ultimate_pressure(30.0, -1e3),
        lambda: friction_angle_from_net_pressure(1e3, 0.0),
        lambda: Soil(-1.0, 30.0, 20e3),
        lambda: Soil(1.0, 95.0, 20e3),
    ],
)
def test_bad_strength_input_is_one_line(call):
    with pytest.raises(InputError) as e:
        call()
    assert "\n" not in str(e.value)


# --- ground polylines -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("points", "base"),
    [
        ([(0, 0)], None),  # one point
        ([(0, 0), (10, 0)], None),  # flat: no slope
        ([(0, 0), (10, 5), (20, 0)], None),  # a hill, not monotone
        ([(0, 0), (10, 5), (8, 10)], None),  # an overhang
        ([(0, 0), (0, 0), (10, 5)], None),  # a repeated vertex
        ([(0, 0), (10, float("inf"))], None),
        ([(0, 0), (10, 5)], 1.0),  # base above the toe
    ],
)
def test_a_polyline_that_is_not_a_slope_is_refused(points, base):
    with pytest.raises(InputError) as e:
        ground(points, base=base)
    assert "\n" not in str(e.value)


# --- Bishop against published and closed-form factors -----------------------------------

#: ACADS slope-stability survey, problem 1(a) (Giam & Donald 1989; Donald & Giam 1989):
#: homogeneous dry slope 10 m high at 2H:1V, c' = 3 kPa, phi' = 19.6 deg,
#: gamma = 20 kN/m^3.  Referee factor 1.00; mean of the 18 Bishop answers of the survey
#: 0.993 (as quoted by Rocscience's Slide verification problem #1 and DeepEX's "Simple
#: slope example").  Geometry as drawn there: toe (30, 25), crest edge (50, 35), ground
#: from x = 20 to 70, base y = 20 (the critical circle stays above both).
ACADS = [(20.0, 25.0), (30.0, 25.0), (50.0, 35.0), (70.0, 35.0)]
ACADS_SOIL = Soil(3e3, 19.6, 20e3)


@pytest.fixture(scope="module")
def acads():
    g = ground(ACADS, base=20.0)
    return g, critical_circle(g, ACADS_SOIL)


def test_acads_1a_factor_of_safety_matches_the_survey(acads):
    """Within 0.015 of the survey's mean Bishop answer 0.993 (a band that holds the referee
    1.00): the survey's programs differ in slices and search; 0.985 found here."""
    _, c = acads
    assert abs(c.value - 0.993) <= 0.015
    # the critical circle passes at the toe: its lowest point at the toe level
    assert c.yc - c.radius == pytest.approx(25.0, abs=0.05)
    # Fellenius is the conservative one (phi > 0), a few per cent lower
    assert 0.9 * c.value < c.fellenius < c.value


def test_acads_does_not_depend_on_the_slice_count_or_the_orientation(acads):
    g, c = acads
    fine = bishop(slices(g, c.xc, c.yc, c.radius, 240), ACADS_SOIL)[0]
    assert abs(fine - c.value) < 1e-3
    mirrored = ground([(-x, y) for x, y in reversed(ACADS)], base=20.0)
    m = critical_circle(mirrored, ACADS_SOIL)
    assert m.value == pytest.approx(c.value, rel=1e-9)
    assert m.xc == pytest.approx(-c.xc, abs=1e-6)


#: Taylor (1937, "Stability of earth slopes", J. Boston Soc. Civil Eng. 24) phi = 0 chart:
#: stability number m = c / (F gamma H) = 0.181 for beta < 53 deg on deep ground
#: (midpoint circles), 0.191 at beta = 60 deg (toe circles), three digits
@pytest.mark.parametrize(("beta", "m"), [(30.0, 0.181), (45.0, 0.181), (60.0, 0.191)])
def test_taylor_stability_numbers_for_phi_zero(beta, m):
    h, soil = 10.0, Soil(10e3, 0.0, 20e3)
    run = h / math.tan(math.radians(beta))
    g = ground([(-120.0, 0.0), (0.0, 0.0), (run, h), (run + 120.0, h)])
    c = critical_circle(g, soil)
    assert abs(soil.cohesion / (soil.unit_weight * h * c.value) - m) <= 0.0015
    assert c.fellenius == pytest.approx(c.value, rel=1e-12)  # phi = 0: the methods agree


def _vertical_cut_exact(yc: float, h: float, soil: Soil) -> float:
    """F of the circle centred (0, yc), radius yc, through the toe of a vertical cut of
    height h (phi = 0): c r^2 theta over gamma times the first moment of the slip mass,
    both integrated in closed form."""
    xe = math.sqrt(2 * yc * h - h * h)  # exit on the crest
    theta = math.asin(xe / yc)
    moment = (h - yc) * xe**2 / 2 + (yc**3 - (yc**2 - xe**2) ** 1.5) / 3
    return soil.cohesion * yc**2 * theta / (soil.unit_weight * moment)


def test_phi_zero_circle_matches_its_closed_form_to_second_order():
    h, yc, soil = 10.0, 11.8, Soil(10e3, 0.0, 20e3)
    g = ground([(-40.0, 0.0), (0.0, 0.0), (0.0, h), (40.0, h)])
    exact = _vertical_cut_exact(yc, h, soil)
    err = [
        abs(bishop(slices(g, 0.0, yc, yc * (1 - 1e-12), n), soil)[0] / exact - 1)
        for n in (240, 960)
    ]
    assert err[1] < 2e-5
    assert err[0] / err[1] > 12  # midpoint rule: 16 for a quarter of the width


def test_infinite_slope_limit_for_a_cohesionless_soil():
    """c = 0: F = tan phi / tan beta on a plane; a shallow circle on the face tends to it,
    and the critical circle is the flattest the face allows."""
    soil, beta = Soil(0.0, 30.0, 20e3), math.atan(0.5)
    exact = math.tan(math.radians(30.0)) / math.tan(beta)
    g = ground([(0.0, 0.0), (10.0, 0.0), (110.0, 50.0), (120.0, 50.0)])
    half = math.hypot(20.0, 10.0) / 2
    normal = np.array([-10.0, 20.0]) / math.hypot(20.0, 10.0)
    errors = []
    for sag in (1.0, 0.5, 0.25):  # circles on the chord (40, 15)-(60, 25)
        r = (half**2 + sag**2) / (2 * sag)
        xc, yc = np.array([50.0, 20.0]) + normal * (r - sag)
        errors.append(bishop(slices(g, xc, yc, r, 400), soil)[0] - exact)
    assert 0 < errors[2] < errors[1] < errors[0] and errors[2] < 2e-3
    assert critical_circle(g, soil).value == pytest.approx(exact, rel=1e-6)


# --- limit gravity factor ---------------------------------------------------------------


@pytest.fixture(scope="module")
def acads_limit():
    g = ground(ACADS, base=20.0)
    return g, limit_gravity_factor(g, ACADS_SOIL)


def test_limit_gravity_factor_is_where_the_critical_f_is_one(acads_limit):
    g, lam = acads_limit
    assert 0.5 < lam.value < 1.0  # F(1) = 0.985 < 1: the slope fails below its own weight
    on_circle = bishop(slices(g, lam.xc, lam.yc, lam.radius), ACADS_SOIL, lam.value)[0]
    assert on_circle == pytest.approx(1.0, abs=1e-9)
    assert critical_circle(g, ACADS_SOIL, gravity=lam.value).value == pytest.approx(1.0, abs=1e-4)
    assert critical_circle(g, ACADS_SOIL, gravity=0.9 * lam.value).value > 1.0
    assert critical_circle(g, ACADS_SOIL, gravity=1.1 * lam.value).value < 1.0


def test_f_decreases_with_the_gravity_factor_and_the_factor_scales_with_c(acads_limit):
    g, lam = acads_limit
    s = slices(g, lam.xc, lam.yc, lam.radius)
    f = [bishop(s, ACADS_SOIL, k)[0] for k in (0.5, 0.8, 1.0, 1.5, 3.0)]
    assert all(a > b for a, b in zip(f, f[1:], strict=False))
    # no loads: F depends on c / (lambda gamma) only, so the circle's factor is linear in c
    doubled = Soil(2 * ACADS_SOIL.cohesion, ACADS_SOIL.phi_deg, ACADS_SOIL.unit_weight)
    assert gravity_factor(s, doubled)[0] == pytest.approx(2 * lam.value, rel=1e-12)


def test_a_narrow_strip_load_tends_to_the_line_load_at_its_resultant(acads_limit):
    g0, lam = acads_limit
    x, q, n = 47.0, 30e3, 3000  # on the face, inside the critical circle; fine slices

    def f(g):
        return bishop(slices(g, lam.xc, lam.yc, lam.radius, n), ACADS_SOIL)[0]

    f_line = f(ground(ACADS, base=20.0, line_loads=[LineLoad(x, q)]))
    assert f_line < f(g0)
    for shape in ("uniform", "triangle"):
        gaps = []
        for w in (0.4, 0.1):
            if shape == "uniform":
                load = StripLoad(x - w / 2, x + w / 2, q / w)
            else:  # 2q/w falling to 0: the resultant a third of the way along
                load = StripLoad(x - w / 3, x + 2 * w / 3, 2 * q / w, 0.0)
            g = ground(ACADS, base=20.0, strip_loads=[load])
            assert slices(g, lam.xc, lam.yc, lam.radius, n).load.sum() == pytest.approx(q)
            gaps.append(abs(f(g) / f_line - 1))
        assert gaps[1] < gaps[0] < 2e-6, shape


def test_fellenius_equals_bishop_for_phi_zero_on_any_circle(acads):
    g, c = acads
    s = slices(g, c.xc, c.yc, c.radius)
    soil = Soil(3e3, 0.0, 20e3)
    assert fellenius(s, soil)[0] == pytest.approx(bishop(s, soil)[0], rel=1e-13)


# --- the slope scene's reference (workflows/scenes/slope/limit_equilibrium.py) -----------


@pytest.fixture(scope="module")
def slope_reference():
    from workflows.scenes.slope.limit_equilibrium import scene_limit_gravity_factor

    return scene_limit_gravity_factor(25.0)


def test_the_slope_scenes_reference_is_bishops_on_its_geometry(slope_reference):
    from workflows.scenes.slope.limit_equilibrium import scene_ground

    r = slope_reference
    assert r.p0 == 28e3  # the default RVE's packing pressure (its metadata)
    assert r.soil.cohesion == pytest.approx(28e3 * math.tan(math.radians(25.0)), rel=1e-15)
    assert r.soil.unit_weight == pytest.approx(2.5e3 * 9.81, rel=1e-15)
    assert r.footing_force == 0.0
    g = scene_ground()
    assert circle_factor(g, r.soil, r.circle, gravity=r.gravity_factor) == pytest.approx(1.0)
    assert r.circle.yc - r.circle.radius >= 0.0  # above the fixed base
    assert 0.0 < r.gravity_factor < 1.0  # c = 13 kPa does not hold the 20 m face at 45 deg


def test_the_slope_scenes_factor_scales_with_p0_and_falls_with_the_footing(slope_reference):
    from workflows.scenes.slope.limit_equilibrium import scene_limit_gravity_factor

    lam = slope_reference.gravity_factor
    assert scene_limit_gravity_factor(25.0, p0=56e3).gravity_factor == pytest.approx(2 * lam)
    loaded = scene_limit_gravity_factor(25.0, footing_level=0.03)  # 1.2 MN/m on the crest
    assert loaded.footing_force == pytest.approx(1.2e6)
    assert loaded.gravity_factor < lam


@pytest.mark.parametrize(
    "kwargs",
    [{"phi_deg": 90.0}, {"phi_deg": 25.0, "footing": "point"}, {"phi_deg": 25.0, "p0": -1.0}],
)
def test_the_slope_scenes_reference_refuses_bad_input(kwargs):
    from workflows.scenes.slope.limit_equilibrium import scene_limit_gravity_factor

    with pytest.raises(InputError) as e:
        scene_limit_gravity_factor(**kwargs)
    assert "\n" not in str(e.value)


def test_the_docs_examples_print_what_the_page_says():
    """docs/validation.md, "Classical references": each example and its printed output."""
    import contextlib
    import io
    import re
    from pathlib import Path

    page = (Path(__file__).resolve().parents[1] / "docs" / "validation.md").read_text()
    section = page.split("## Classical references")[1].split("\n## ")[0]
    blocks = re.findall(r"```python\n(.*?)```\nprints\n```\n(.*?)```", section, re.S)
    assert len(blocks) == 3
    for code, expected in blocks:
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            exec(code, {})
        assert out.getvalue() == expected


def test_a_circle_bishop_does_not_converge_on_is_skipped_and_counted():
    """The paper's slope with the example RVE's c = p0 tan phi (sin phi 0.44) under 1.5
    times its footing: Bishop's iteration cycles on two grid circles (F 1.36 -> 1.11 ->
    3172 -> 1.36, m_alpha <= 0 on a slice in between); the whole search used to abort
    with a ConvergenceError (also at sin phi 0.503 above footing factor 1.009)."""
    from coupler.errors import ConvergenceError
    from coupler.validation.limit_analysis import search
    from coupler.validation.limit_analysis.ground import N_SLICES
    from workflows.scenes.slope.limit_equilibrium import scene_ground

    phi = math.degrees(math.asin(0.44))
    soil = Soil(298187.0 * math.tan(math.radians(phi)), phi, 2.5e3 * 9.81)
    g = scene_ground(None, 1.5)
    xc, yc, yb = search._grid(g, search.GRID)
    s = slices(g, xc, yc, yc - yb, N_SLICES)
    with pytest.raises(ConvergenceError):
        bishop(s, soil)
    f = bishop(s, soil, unconverged="nan")
    assert np.isnan(f).sum() == 2 and np.isfinite(f).sum() > 1000
    c = critical_circle(g, soil)
    assert c.skipped >= 2  # the grid's two, and any refinement trial that met one
    assert np.isfinite(c.value) and c.value < 1.0  # 1.5 x the footing fails the slope
    assert circle_factor(g, soil, c) == pytest.approx(c.value, rel=1e-12)
    assert c.value <= np.nanmin(f[np.isfinite(f)]) * (1 + 1e-12)  # refined below the grid
    assert critical_circle(scene_ground(None, 0.75), soil).skipped == 0
