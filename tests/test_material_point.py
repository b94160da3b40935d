"""The material-point driver (coupler/macro/material_point.py): mixed control by Newton."""

import numpy as np
import pytest
from scipy.optimize import root

from coupler.errors import InputError
from coupler.macro.material_point import (
    PointSettings,
    biaxial_measures,
    biaxial_path,
    mixed_path,
)
from coupler.micro import make_engine
from coupler.tensors import cauchy_from_first_piola, cauchy_tangent

STRAINS = np.linspace(0.0, 0.04, 5)


@pytest.fixture(scope="module")
def affine(rve):
    return make_engine("native", rve)


def _p0(engine):
    return -0.5 * float(np.trace(engine.evaluate(np.eye(2)).first_piola[0]))


def test_cauchy_tangent_matches_central_differences(affine):
    F = np.array([[0.99, 0.012], [-0.004, 0.975]])
    r = affine.evaluate(F)
    D = cauchy_tangent(F, r.first_piola[0], r.tangent[0])
    h = 1e-7
    fd = np.zeros((2, 2, 2, 2))
    for k in range(2):
        for L in range(2):
            E = np.zeros((2, 2))
            E[k, L] = h
            sp, sm = (
                cauchy_from_first_piola(G, affine.evaluate(G, tangent=False).first_piola[0])
                for G in (F + E, F - E)
            )
            fd[:, :, k, L] = (sp - sm) / (2 * h)
    assert np.abs(D - fd).max() < 1e-6 * np.abs(D).max()


@pytest.mark.parametrize("measure", ["cauchy", "first_piola"])
def test_biaxial_path_holds_the_lateral_stress_and_prescribes_the_axial_stretch(affine, measure):
    p0 = _p0(affine)
    path = biaxial_path(affine, STRAINS, p0, measure=measure)
    assert path.completed and len(path.F) == len(STRAINS)
    S = path.cauchy if measure == "cauchy" else path.first_piola
    scale = np.abs(S).max()
    assert np.abs(S[:, 0, 0] + p0).max() < 1e-12 * scale
    assert np.abs(S[:, 0, 1]).max() < 1e-12 * scale
    assert np.array_equal(path.F[:, 1, 1], 1.0 - STRAINS) and np.all(path.F[:, 1, 0] == 0.0)
    if measure == "cauchy":  # frictionless platen: sigma is diagonal, so sigma_21 = 0 too
        assert np.abs(path.cauchy[:, 1, 0]).max() < 1e-12 * scale


def test_newton_converges_quadratically(affine):
    path = biaxial_path(affine, STRAINS, _p0(affine))
    for hist in path.residuals[1:]:
        e = np.array(hist)
        assert len(e) <= 6
        tail = e[1:][e[:-1] > 1e-7]  # e_{k+1} <= C e_k^2 while above round-off
        head = e[:-1][e[:-1] > 1e-7]
        assert np.all(tail <= 50.0 * head**2), hist


def test_biaxial_path_matches_a_root_finder_without_the_tangent(affine):
    p0 = _p0(affine)
    path = biaxial_path(affine, STRAINS, p0)
    for n, e in enumerate(STRAINS):

        def held(x, e=e):
            F = np.array([[x[0], x[1]], [0.0, 1.0 - e]])
            s = cauchy_from_first_piola(F, affine.evaluate(F, tangent=False).first_piola[0])
            return [(s[0, 0] + p0) / p0, s[0, 1] / p0]

        sol = root(held, [1.0, 0.0], tol=1e-12)
        assert np.abs(sol.fun).max() < 1e-11
        assert np.abs(path.F[n, 0, :] - sol.x).max() < 1e-9


def test_measures_of_a_biaxial_path(affine):
    p0 = _p0(affine)
    path = biaxial_path(affine, STRAINS, p0)
    m = biaxial_measures(path.F, path.cauchy)
    s = path.cauchy
    assert np.allclose(m.axial_strain, STRAINS, rtol=0, atol=1e-15)
    assert np.allclose(m.volumetric_strain, path.F[:, 0, 0] * (1 - STRAINS) - 1, atol=1e-15)
    assert np.allclose(m.mean_stress, -(s[:, 0, 0] + s[:, 1, 1]) / 2, rtol=1e-14)
    assert np.allclose(m.deviatoric_stress, np.abs(s[:, 0, 0] - s[:, 1, 1]) / 2, rtol=1e-9)
    # affine compression: q grows and the sample contracts (no dilatancy without relaxation)
    assert np.all(np.diff(m.deviatoric_stress) > 0) and np.all(np.diff(m.volumetric_strain) < 0)


def test_relaxed_path_commits_each_step_and_is_softer_than_affine(rve, affine):
    relaxed = make_engine("native", rve, kinematics="relaxed")
    p0 = _p0(affine)
    path = biaxial_path(relaxed, STRAINS[:3], p0)
    assert path.completed
    scale = np.abs(path.cauchy).max()
    assert np.abs(path.cauchy[:, 0, 0] + p0).max() < 1e-11 * scale
    # the last step was committed: relaxing again at its F from the committed state
    # finds the same minimum
    again = relaxed.evaluate(path.F[-1], tangent=False).first_piola[0]
    assert np.abs(again - path.first_piola[-1]).max() < 1e-10 * scale
    ref = biaxial_path(affine, STRAINS[:3], p0)
    q_rel = biaxial_measures(path.F, path.cauchy).deviatoric_stress[-1]
    q_aff = biaxial_measures(ref.F, ref.cauchy).deviatoric_stress[-1]
    assert q_rel < q_aff


def test_an_unreachable_stress_ends_the_path_keeping_the_converged_steps(affine):
    p0 = _p0(affine)
    # lateral stress from compression towards tension: a contact law that only
    # pushes cannot carry tension, so Newton fails once the target passes zero
    lateral = np.array([-p0, -0.5 * p0, 0.5 * p0, p0])
    target = np.zeros((4, 2, 2))
    target[:, 0, 0] = lateral
    F = np.tile(np.eye(2), (4, 1, 1))
    path = mixed_path(affine, F, [(0, 0), (0, 1)], target, settings=PointSettings(max_cuts=3))
    assert not path.completed and "step 2" in path.failure
    assert len(path.F) == 2
    assert abs(path.cauchy[1, 0, 0] + 0.5 * p0) < 1e-12 * p0


@pytest.mark.parametrize(
    "held, measure, words",
    [
        ([(0, 0), (0, 0)], "cauchy", "distinct"),
        ([(0, 2)], "cauchy", "pairs in 0..1"),
        ([(0, 0)], "kirchhoff", "stress measure"),
    ],
)
def test_bad_control_is_an_input_error(affine, held, measure, words):
    with pytest.raises(InputError, match=words):
        mixed_path(affine, np.eye(2)[None], held, np.zeros((2, 2)), measure=measure)


@pytest.mark.lammps
@pytest.mark.parametrize("kinematics", ["affine", "relaxed"])
def test_native_and_lammps_follow_the_same_biaxial_path(rve, kinematics):
    pytest.importorskip("lammps")
    paths = []
    for name in ("native", "lammps"):
        with make_engine(name, rve, kinematics=kinematics) as engine:
            paths.append(biaxial_path(engine, [0.0, 0.005, 0.01], 3.0e5))
    a, b = paths
    assert a.completed and b.completed
    assert np.abs(a.F - b.F).max() < 1e-9
    assert np.abs(a.cauchy - b.cauchy).max() < 1e-8 * np.abs(a.cauchy).max()


class _Slip:
    """A path-dependent law with a jump: linear elastic, and beyond F_00 = 1.01 (from the
    committed branch 0) the trial falls into branch 1, whose P_00 is higher by ``drop``."""

    def __init__(self, k=1.0e6, drop=2.0e4):
        self.k, self.drop = k, drop
        self.committed = self.trial = 0

    def evaluate(self, F, *, tangent=True):
        from coupler.micro.engine import MicroResponse

        F = np.asarray(F, dtype=float).reshape(-1, 2, 2)
        E = F - np.eye(2)
        branch = 1 if self.committed == 1 or F[0, 0, 0] > 1.01 else 0
        self.trial = branch
        P = self.k * E
        P[:, 0, 0] += self.drop * branch
        A = np.broadcast_to(self.k * np.einsum("ik,JL->iJkL", np.eye(2), np.eye(2)),
                            (len(F), 2, 2, 2, 2)).copy()  # fmt: skip
        return MicroResponse(np.zeros(len(F)), P, A if tangent else None, np.ones(len(F), int))

    def commit(self):
        self.committed = self.trial

    def discard(self):
        self.trial = self.committed


def test_a_stress_that_falls_in_a_jump_is_reached_on_the_branch_past_it():
    target = np.zeros((2, 2, 2))
    target[1, 0, 0] = 1.5e4  # branch 0 ends at 1e4 (F_00 = 1.01), branch 1 starts at 3e4
    F = np.tile(np.eye(2), (2, 1, 1))
    stuck = mixed_path(_Slip(), F, [(0, 0)], target, measure="first_piola",
                       settings=PointSettings(max_cuts=2, max_jumps=0))  # fmt: skip
    assert not stuck.completed and "step 1" in stuck.failure
    law = _Slip()
    path = mixed_path(law, F, [(0, 0)], target, measure="first_piola",
                      settings=PointSettings(max_cuts=2))  # fmt: skip
    assert path.completed and path.jumps.tolist() == [0, 1] and law.committed == 1
    assert path.first_piola[1, 0, 0] == pytest.approx(1.5e4, rel=1e-12)
    assert path.F[1, 0, 0] == pytest.approx(1.0 + (1.5e4 - 2.0e4) / 1.0e6, rel=1e-12)


@pytest.mark.slow
def test_relaxed_biaxial_path_slips_past_the_fold_at_four_percent(rve):
    """The 70-disc example RVE, relaxed, 0.25 % steps (``twoscale rve biaxial example
    --strain 0.05 --steps 20``): at 4 % axial strain the committed branch folds (the held
    tangent of sigma_xx, sigma_xy in F_xx, F_xy has a negative determinant and no root
    near the committed state, however small the sub-step), and the path stopped at the
    step to 4.25 % (the jump-commit committed the last backtracking trial, on the same
    branch, and retried the same sub-step).  Now it follows the slip (F_xy from -0.001 to
    about +0.04, q/p from 0.16 to 0.02) to an equilibrium at the held stresses."""
    with make_engine("native", rve, kinematics="relaxed") as engine:
        P0 = engine.evaluate(np.eye(2), tangent=False).first_piola[0]
        confining = -0.5 * float(np.trace(P0))
        strains = np.linspace(0.0, 0.05, 21)[:18]
        path = biaxial_path(engine, strains, confining)
    assert path.completed, path.failure
    assert path.jumps[:17].sum() == 0 and path.jumps[17] >= 1
    assert path.F[17, 0, 1] - path.F[16, 0, 1] > 0.03  # the slip
    sig = path.cauchy[17]
    assert abs(sig[0, 0] + confining) <= 1e-12 * confining
    assert abs(sig[0, 1]) <= 1e-12 * confining
    q = biaxial_measures(path.F, path.cauchy).stress_ratio
    assert q[16] > 0.15 and q[17] < 0.05
