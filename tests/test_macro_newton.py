"""Newton on the small slope: quadratic convergence, equilibrium, step cutting."""

import numpy as np
import pytest
from macro_small import FORCE, RHO, G, run_small, small_system

from coupler.errors import ConvergenceError
from coupler.macro.newton import NewtonSettings, solve_increment
from coupler.macro.schedule import LoadState


@pytest.fixture(scope="module")
def solved():
    system = small_system()
    return system, run_small(system, footing_steps=4)


def test_energy_norm_converges_quadratically(solved):
    _, results = solved
    for res in results:
        e = res.energy_norm
        assert e[0] == 1.0 and e[-1] <= 1e-20 and len(e) <= 6 and res.cuts == 0
        pairs = [(a, b) for a, b in zip(e[1:], e[2:], strict=False) if a < 1e-2 and b > 1e-22]
        assert pairs, e
        for a, b in pairs:  # e_{k+1} ~ C e_k^2: the exponent roughly doubles
            assert np.log(b) / np.log(a) > 1.8, e


def test_support_reactions_balance_weight_confining_traction_and_footing_force(solved):
    system, results = solved
    state = results[-1].state
    reac, ext = system.reactions(state), system.nodal_external(state)
    weight = RHO * G * 1650.0
    assert ext[:, 1].sum() == pytest.approx(-weight + FORCE, rel=1e-12)  # sum P(I)N = 0
    assert np.abs(reac.sum(axis=0) + ext.sum(axis=0)).max() < 1e-9 * weight
    assert reac[:, 1].sum() == pytest.approx(weight - FORCE, rel=1e-10)
    free = ~system.fixed
    assert np.all(reac[free] == 0.0)


def test_footing_transmits_exactly_its_force_and_moment(solved):
    system, results = solved
    state = results[-1].state
    ft = system.body("footing")
    point = system.body_loads[0].point
    tie = state.r_full[ft.nodes]  # forces the footing puts on the soil
    assert np.abs(tie.sum(axis=0) - [0.0, FORCE]).max() < 1e-9 * abs(FORCE)
    x = ft.reference + state.response.u[ft.nodes]
    arm = x - ft.position(state.z[-3:], point)
    moment = np.sum(arm[:, 0] * tie[:, 1] - arm[:, 1] * tie[:, 0])
    assert abs(moment) < 1e-9 * abs(FORCE) * 23.25
    assert state.z[-1] < -1e-3  # tilts towards the slope (clockwise)


def test_step_cutting_reaches_the_same_equilibrium(solved):
    system, results = solved
    gravity = results[0].state  # from the gravity step to full footing load at once
    res = solve_increment(
        system, gravity, LoadState(gravity=1.0, footing=1.0), NewtonSettings(max_iterations=5)
    )
    assert res.cuts > 0 and len(res.attempts) > 1
    ref = results[-1].state
    assert np.abs(res.state.z - ref.z).max() < 1e-9 * np.abs(ref.z).max()


def test_failure_after_the_last_cut_raises_convergence_error(solved):
    system, results = solved
    with pytest.raises(ConvergenceError, match="after 2 cuts"):
        solve_increment(
            system,
            results[0].state,
            LoadState(gravity=1.0, footing=1.0),
            NewtonSettings(max_iterations=1, max_cuts=2),
        )


class _OpenElement:
    """Wraps an engine; the Gauss points of one element lose every contact (P = A = 0),
    like the tension zone behind the footing."""

    def __init__(self, engine, element):
        self.engine, self.name, self.rve = engine, engine.name, engine.rve
        self.points = slice(4 * element, 4 * element + 4)

    def evaluate(self, F, *, tangent=True):
        from coupler.micro.engine import MicroResponse

        res = self.engine.evaluate(F, tangent=tangent)
        P, A, n = res.first_piola.copy(), res.tangent, res.contacts.copy()
        if F.ndim == 3 and len(F) > 4:
            P[self.points], n[self.points] = 0.0, 0
            if A is not None:
                A = A.copy()
                A[self.points] = 0.0
        return MicroResponse(res.energy, P, A, n)


def test_gauss_points_without_contacts_keep_newton_quadratic():
    from macro_small import native_engine

    # element 9: lowest embankment row, every node shared with other elements
    system = small_system(_OpenElement(native_engine(), element=9))
    results = run_small(system, footing_steps=2)
    assert np.all(results[-1].state.response.contacts[9] == 0)
    for res in results:
        e = res.energy_norm
        assert e[-1] <= 1e-20 and len(e) <= 6 and res.cuts == 0, e


def test_a_node_without_stiffness_is_reported():
    """The crest corner node belongs to element 12 only: with its contacts gone it
    cannot carry its weight, and the error says why."""
    from macro_small import native_engine

    system = small_system(_OpenElement(native_engine(), element=12))
    state = system.evaluate(np.zeros(system.n_unknowns), LoadState())
    with pytest.raises(ConvergenceError, match="lost all contacts"):
        solve_increment(
            system, state, LoadState(gravity=1.0, footing=0.0), NewtonSettings(max_cuts=0)
        )


class _Counting:
    """Counts batched engine calls (all Gauss points at once)."""

    def __init__(self, engine):
        self.engine, self.name, self.rve, self.batches = engine, engine.name, engine.rve, []

    def evaluate(self, F, *, tangent=True):
        if F.ndim == 3 and len(F) > 1:
            self.batches.append((len(F), tangent))
        return self.engine.evaluate(F, tangent=tangent)


def test_one_batched_engine_call_per_newton_iteration():
    from macro_small import native_engine

    engine = _Counting(native_engine())
    system = small_system(engine)
    results = run_small(system, footing_steps=2)
    iterations = sum(len(r.energy_norm) for r in results)
    assert all(r.alphas == [1.0] * (len(r.energy_norm) - 1) for r in results)
    n_gauss = 4 * len(system.gg.cells)
    assert engine.batches == [(n_gauss, True)] * (iterations + 1)  # + the reference state


def test_macro_solver_never_imports_lammps():
    import subprocess
    import sys

    code = (
        "import sys, workflows.scenes.slope.problem, coupler.macro.newton; "
        "sys.exit(any(m == 'lammps' or m.startswith(('lammps.', 'coupler.micro.affine.lammps'))"
        " for m in sys.modules))"
    )
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


@pytest.mark.parametrize(
    "gravity, force, history",
    [(G, 0.0, [[0.0]] * 2), (G, -1e-3, [2] * 2), (1e-300, FORCE, None)],
)
def test_a_step_that_adds_no_load_converges_at_the_residual_floor(gravity, force, history):
    """e_k is relative to the step's first iteration, which is round-off when the step
    adds no load: the residual floor (relative to the problem's force scale) ends such a
    step at once (e_1 = 0) or after one correction, at the state it started from; a
    weight of 1e-300 is a dead-load step that adds no load either."""
    from macro_small import native_engine, small_mesh

    from workflows.scenes.slope.problem import slope_system

    system = slope_system(small_mesh(), native_engine(), rho=RHO, gravity=gravity, force=force)
    results = run_small(system, footing_steps=2)
    if history is None:  # the weight's step: nothing to do; the footing steps as usual
        assert results[0].energy_norm == [0.0]
        assert all(r.energy_norm[-1] <= 1e-20 for r in results[1:])
        return
    start = results[0].state.z
    for res, want in zip(results[1:], history, strict=True):
        assert res.cuts == 0
        assert res.energy_norm == want if isinstance(want, list) else len(res.energy_norm) == want
        assert np.abs(res.state.z - start).max() <= 1e-9 * np.abs(start).max()
        assert np.linalg.norm(res.state.R) <= 1e-12 * system.force_scale(res.state)
