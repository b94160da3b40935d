"""A frictional state in LAMMPS (coupler.validation.crosscheck_friction, docs/friction.md
"Cross-checks against LAMMPS"): what LAMMPS's pair/local columns mean for granular, that
the setup pass writes no history and one step without an integrator writes dt v_tr and
moves nothing, that the velocity solve meets its equations, and that injected states of
the native frictional engine (sticking and sliding contacts, a rotated frame) give the
native per-contact forces, P and balance to round-off -- and do not without the history."""

import json

import numpy as np
import pytest

from coupler.lammps.limits import LAMMPS_OVERLAP_ULPS
from coupler.lammps.runtime import open_lammps, render_template, run_command_list, run_commands
from coupler.micro.contact import ContactLaw, keys, tangential
from coupler.validation import crosscheck_friction as X
from workflows.cli import main


def _two_discs(law, xi, xj, ri, rj, dt):
    lmp = open_lammps()
    run_commands(lmp, render_template(
        "pair_path", xlo=-5.0, xhi=5.0, ylo=-5.0, yhi=5.0, xi=float(xi[0]), yi=float(xi[1]),
        xj=float(xj[0]), yj=float(xj[1]), di=2 * ri, dj=2 * rj, skin=0.5, dt=dt,
        **law.lammps_pair("granular"),
    ))  # fmt: skip
    lmp.numpy.extract_atom("radius")[:2] = [ri, rj]
    X._after_setup(lmp)
    run_command_list(lmp, [f"timestep {dt!r}"])
    return lmp


@pytest.mark.lammps
def test_two_discs_setup_writes_no_history_and_one_step_writes_dt_v_tr():
    """p1 p2: the tangential force on I (-kt h); fx fy: the normal part only; the setup pass
    leaves a zero history; one step without an integrator writes h = dt v_tr
    (tangential.lammps_step from zero) and does not move the discs; the torques use the
    lever R - delta/2 (33)."""
    law = ContactLaw(1.0e3, mu=0.3, kt=400.0)
    ri, rj, dt = 1.0, 0.7, 1e-3
    xi, xj = np.array([0.1, -0.2]), np.array([1.7, 0.1])
    lmp = _two_discs(law, xi, xj, ri, rj, dt)
    try:
        vi, vj, om = np.array([0.02, 0.05]), np.array([-0.01, -0.04]), np.array([0.3, -0.1])
        lmp.numpy.extract_atom("v")[:2, :2] = [vi, vj]
        lmp.numpy.extract_atom("omega")[:2, 2] = om
        run_command_list(lmp, ["run 0 post no"])
        I, J, fn0, ft0, dx = X._pairs(lmp)
        assert (I.tolist(), J.tolist()) == ([0], [1]) and np.all(ft0 == 0.0)
        np.testing.assert_allclose(dx[0], xi - xj, rtol=0, atol=1e-15)
        x0 = np.array(lmp.numpy.extract_atom("x")[:2, :2])
        run_command_list(lmp, load_inject())
        _, _, fn1, ft1, _ = X._pairs(lmp)
        x1 = np.array(lmp.numpy.extract_atom("x")[:2, :2])
        f = np.array(lmp.numpy.extract_atom("f")[:2, :2])
        torque = np.array(lmp.numpy.extract_atom("torque")[:2, 2])
    finally:
        lmp.close()
    assert np.array_equal(x0, x1)
    delta = ri + rj - np.linalg.norm(xi - xj)
    n = (xi - xj) / np.linalg.norm(xi - xj)
    h, fs, sliding = tangential.lammps_step(
        np.zeros(2), n, vi - vj, ri * om[0] + rj * om[1], dt, law.kt, law.mu, law.kn * delta
    )
    h, fs = np.asarray(h), np.asarray(fs)
    assert not sliding and np.all(h != 0.0)
    np.testing.assert_allclose(ft1[0], fs, rtol=1e-12)
    np.testing.assert_allclose(fn1[0], law.kn * delta * n, rtol=1e-12)
    np.testing.assert_array_equal(fn1, fn0)
    np.testing.assert_allclose(f[0], fn1[0] + ft1[0], rtol=1e-12)
    t = np.array([-n[1], n[0]])  # native t for n_ij = -n
    ft = -fs @ t
    a_i, a_j = tangential.levers(ri, rj, delta)
    np.testing.assert_allclose(torque, [a_i * ft, a_j * ft], rtol=1e-12)


def load_inject():
    from coupler.lammps.runtime import load_template

    return load_template("rve_friction_inject").render_commands()


def test_injection_velocities_meet_every_row_with_self_images_and_the_sign_of_xi():
    rng = np.random.default_rng(3)
    N = 12
    radii = 0.5 + rng.random(N)
    I = rng.integers(0, N, 20)
    J = rng.integers(0, N, 20)
    I[:3] = J[:3] = [0, 1, 2]  # self-image rows (u_I - u_J = 0, 2 R_I phi_I)
    I[3:] = np.where(I[3:] == J[3:], (J[3:] + 1) % N, I[3:])
    dx = rng.normal(size=(20, 2))
    xi = rng.normal(size=20) * 1e-6
    u, phi, res = X.injection_velocities(I, J, dx, radii, xi, N)
    assert res < 1e-12
    n = dx / np.linalg.norm(dx, axis=1)[:, None]
    s = np.column_stack([-n[:, 1], n[:, 0]])
    lhs = np.einsum("ka,ka->k", u[I] - u[J], s) - (radii[I] * phi[I] + radii[J] * phi[J])
    np.testing.assert_allclose(lhs, xi, rtol=0, atol=1e-12 * np.abs(xi).max())
    # LAMMPS's h = dt v_tr from these velocities is xi R n_L = -xi t on every row
    for k in range(20):
        a, b = I[k], J[k]
        w_sum = radii[a] * phi[a] + radii[b] * phi[b]
        nx = dx[k] / np.linalg.norm(dx[k])
        h, _, _ = tangential.lammps_step(np.zeros(2), nx, u[a] - u[b], w_sum, 1.0, 1.0, 1e9, 1.0)
        np.testing.assert_allclose(h, xi[k] * s[k], rtol=0, atol=1e-12 * abs(xi).max())
    # two self-image contacts of one particle see one rotation: different histories cannot
    # both be written, and the residual says so
    I2, J2 = np.array([0, 0]), np.array([0, 0])
    _, _, res2 = X.injection_velocities(I2, J2, dx[:2], radii, np.array([1e-6, 2e-6]), N)
    assert res2 > 0.1


@pytest.fixture(scope="module")
def sliding_states(rve):
    law = ContactLaw.from_rve(rve, mu=0.1)
    return law, X.frictional_states(rve, law)


@pytest.mark.lammps
def test_injected_states_give_the_native_forces_P_and_balance_to_round_off(rve, sliding_states):
    law, states = sliding_states
    rows = X.crosscheck_friction(rve, law, states)
    assert [r.passed(1e-10) for r in rows] == [True] * len(rows), X.format_table(rows)
    for r in rows:
        assert r.contacts[0] == r.contacts[1] and r.sliding[0] == r.sliding[1]
        assert r.normal <= 2 * r.normal_bound and r.tangential < 1e-12
        assert r.first_piola < 1e-12 and r.net_torque < 1e-12
        assert r.injection_residual < 1e-12 and r.setup_tangential == 0.0
    assert all(r.sliding[0] >= 10 for r in rows[1:])  # contacts slide ...
    assert all(r.sliding[0] < r.contacts[0] - 100 for r in rows)  # ... and most stick
    assert rows[0].tangential == 0.0  # the start: no history


@pytest.mark.lammps
def test_without_the_history_the_tangential_forces_and_balance_differ(rve, sliding_states):
    law, states = sliding_states
    label, F, state = states[2]
    row = X.check_state(rve, law, F, state, label, inject=False)
    assert not row.passed(1e-10)
    assert row.tangential > 1e-2 and row.net_force > 1e-2 and row.first_piola > 1e-3


@pytest.mark.lammps
def test_cli_friction_crosscheck_passes_and_fails_above_a_tiny_tolerance(capsys):
    assert main(["rve", "crosscheck", "example", "--friction", "0.3"]) == 0
    out = capsys.readouterr().out
    assert "every state within" in out and "passed (friction" in out
    argv = ["rve", "crosscheck", "example", "--friction", "0.5", "--kt", "2.8e7", "--json"]
    assert main(argv) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["passed"] and record["friction"]["kt"] == 2.8e7
    assert record["provenance"]["rve"]["name"].endswith("example_rve.h5")
    assert main(["rve", "crosscheck", "example", "--friction", "0.3", "--tolerance", "1e-30"]) == 1


@pytest.mark.parametrize(
    "argv",
    [
        ["--kt", "1e6"],
        ["--friction", "0"],
        ["--friction", "-0.2"],
        ["--friction", "0.3", "--kinematics", "affine"],
        ["--friction", "0.3", "--kt", "1e20"],
    ],
)
def test_cli_friction_refuses_bad_options_in_one_line(capsys, argv):
    assert main(["rve", "crosscheck", "example", *argv]) == 2
    err = capsys.readouterr().err
    assert err.strip().count("\n") == 0


def test_pairs_that_change_over_the_injecting_step_count_only_within_round_off():
    """A contact at eps = 0 that the coordinates' round trip opens or closes carries no
    force beyond round-off either way: it does not stop the check; a pair that changes with
    a force above the bound does, naming it in one line."""
    I, J = np.array([0, 1, 2]), np.array([1, 2, 3])
    fn = np.array([[1.0, 0.0], [0.0, 2.0], [3.0, 0.0]])
    tiny = np.array([[6e-12, 0.0]])
    before = (I, J, fn)
    assert X.pair_changes(before, before, 1e-10) == ""
    turned = (J[::-1], I[::-1], fn[::-1])  # the neighbour list's order and orientation
    assert X.pair_changes(before, turned, 1e-10) == ""
    grazing = (np.r_[I, 5], np.r_[J, 4], np.r_[fn, tiny])
    assert X.pair_changes(before, grazing, 1e-10) == ""
    assert X.pair_changes(grazing, before, 1e-10) == ""
    why = X.pair_changes(before, (I[:2], J[:2], fn[:2]), 1e-10)
    assert why.startswith("1 pair(s) left, normal force up to 3.00e+00 N/m") and "\n" not in why
    assert "appeared" in X.pair_changes(before, (np.r_[I, 5], np.r_[J, 4], np.r_[fn, fn[:1]]), 0.5)


@pytest.mark.lammps
def test_default_rve_state_with_a_grazing_rattler_contact_is_checked():
    """The default RVE (700 discs) after shear 1e-3 at mu 0.3 (the extremes battery, "With
    friction"): a rattler's contact at eps = 0 (2.6e-19 m) touches in LAMMPS only after the
    injecting step's coordinate round trip.  Failed before: "LAMMPS's touching pairs
    changed over the injecting step"."""
    from coupler.micro.relaxed import native as R
    from coupler.micro.relaxed.frictional_engine import evaluate, frictional_state
    from coupler.rve import default_rve_path, load_rve

    rve = load_rve(default_rve_path())
    law = ContactLaw.from_rve(rve, mu=0.3)
    start = frictional_state(rve, R.evaluate(rve, np.eye(2), R.initial_state(rve)).state)
    F = np.array([[1.0, 1e-3], [0.0, 1.0]])
    state = evaluate(rve, law, F, start, tangent=False).state
    row = X.check_state(rve, law, F, state)
    assert row.passed(1e-10), X.format_table([row])
    assert row.sliding[0] > 100 and abs(row.sliding[0] - row.sliding[1]) <= 2
    # where native sliding and LAMMPS's cap disagree, the contact sits on the Coulomb cone
    # to round-off: LAMMPS reads its cap from its own overlap, f_t is on the cone either way
    nat = X.native_at(rve, law, F, state)
    lam = X.lammps_at(rve, law, F, state["fluctuation"], nat.key, nat.xi)
    at = keys.find(nat.key, lam.key)  # per LAMMPS pair, its native contact (-1: none)
    flags = np.asarray(state["sliding"], bool)[keys.find(state["contacts"], nat.key)]
    differ = [c for m, c in enumerate(at) if c >= 0 and flags[c] != lam.at_cap[m]]
    assert len(differ) <= 2
    fn = np.linalg.norm(nat.normal, axis=1)
    ft = np.linalg.norm(nat.tangential, axis=1)
    bound = law.kn * LAMMPS_OVERLAP_ULPS * np.finfo(float).eps * np.abs(rve.cell).max() * 2
    for c in differ:
        on_cone = abs(ft[c] - law.mu * fn[c]) <= 1e-9 * law.mu * fn[c] + law.mu * bound
        assert on_cone, (c, ft[c], law.mu * fn[c])
    assert abs(row.contacts[0] - row.contacts[1]) <= 2 and row.unmatched < 1e-11
