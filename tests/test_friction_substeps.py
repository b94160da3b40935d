"""Sub-steps of a macro increment of the frictional relaxed RVE (docs/friction.md,
"Sub-steps of a macro increment"; docs/theory.md (41)): S = 1 is the one-step map bit for
bit, S sub-steps are S return mappings each from the one before, the evaluation stays a
pure function of (F, committed state), the response converges as the sub-step shrinks,
and the tangent is the exact derivative of the sub-stepped map."""

import json

import numpy as np
import pytest

from coupler.errors import InputError
from coupler.micro import make_engine
from coupler.micro.contact import ContactLaw
from coupler.micro.relaxed import frictional as RF
from coupler.micro.relaxed.frictional_engine import (
    RelaxedFrictionalEngine,
    committed_of,
    evaluate,
    frictional_state,
)
from coupler.micro.relaxed.native import NeighbourCache
from coupler.micro.relaxed.substeps import MAX_SUBSTEPS, substep_deformations
from coupler.rve import example_rve_path, load_rve
from workflows.cli import main

SHEAR = np.array([[0.0, 1.0], [0.0, 0.0]])
MIXED = np.array([[-0.6, 0.3], [0.2, 0.1]]) / np.linalg.norm([-0.6, 0.3, 0.2, 0.1])


@pytest.fixture(scope="module")
def start():
    """The example RVE (70 discs) relaxed at F = I (frictionless), as a frictional state,
    and a neighbour cache for it."""
    rve = load_rve(example_rve_path())
    e = make_engine("native", rve, kinematics="relaxed")
    return rve, frictional_state(rve, e.store.committed(0)), NeighbourCache(rve)


def _walk(rve, law, F, state, S, cache):
    """The sub-steps one by one: S one-step evaluations, each from the last one's trial
    (the last with its one-step tangent); returns the last result and the work of all."""
    work = 0.0
    for k, Fk in enumerate(substep_deformations(state["deformation"], F, S), start=1):
        r = evaluate(rve, law, Fk, state, tangent=k == S, neighbours=cache)
        work += r.dissipation
        state = r.state
    return r, work


def test_one_substep_is_the_one_step_return_mapping_bit_for_bit(start):
    rve, state, cache = start
    law = ContactLaw(rve.kn, mu=0.3)
    F = np.eye(2) + 1e-2 * SHEAR
    r = evaluate(rve, law, F, state, substeps=1, neighbours=cache)
    problem = RF.Problem(rve, law, F, committed_of(rve, state), cache)
    rel = RF.relax(problem)
    A, P = RF.condensed_tangent(problem, rel)
    assert r.sliding > 0
    assert r.first_piola.tobytes() == P.tobytes() and r.tangent.tobytes() == A.tobytes()
    assert r.state["history"].tobytes() == rel.iterate.xi.tobytes()
    d = evaluate(rve, law, F, state, neighbours=cache)  # the default is one step
    assert d.first_piola.tobytes() == P.tobytes() and d.state.identical(r.state)


@pytest.mark.parametrize("S", [2, 5])
def test_substeps_are_return_mappings_each_from_the_substep_before(start, S):
    rve, state, cache = start
    law = ContactLaw(rve.kn, mu=0.3)
    F = np.eye(2) + 1e-2 * SHEAR
    r = evaluate(rve, law, F, state, substeps=S, neighbours=cache)
    last, work = _walk(rve, law, F, state, S, cache)
    assert r.first_piola.tobytes() == last.first_piola.tobytes()
    for name in ("fluctuation", "rotation", "deformation", "contacts", "history", "sliding"):
        assert np.asarray(r.state[name]).tobytes() == np.asarray(last.state[name]).tobytes()
    assert r.state["deformation"].tobytes() == F.tobytes()  # the last sub-step is at F
    assert r.dissipation == pytest.approx(work, rel=1e-13) and r.dissipation > 0.0
    assert np.all(r.state["dissipation"] >= last.state["dissipation"])  # summed
    assert r.tangent.tobytes() != last.tangent.tobytes()  # the chain, not the last step's


def test_a_substepped_evaluation_is_a_pure_function_of_F_and_the_committed_state(start):
    rve, state, _ = start
    law = ContactLaw(rve.kn, mu=0.3)
    F = np.eye(2) + 1e-2 * SHEAR
    a = evaluate(rve, law, F, state, substeps=4)
    cache = NeighbourCache(rve)
    evaluate(rve, law, np.eye(2) - 3e-3 * MIXED, state, neighbours=cache, substeps=3)
    b = evaluate(rve, law, F, state, neighbours=cache, substeps=4)
    assert a.first_piola.tobytes() == b.first_piola.tobytes()
    assert a.tangent.tobytes() == b.tangent.tobytes()
    assert a.state.identical(b.state) and a.dissipation == b.dissipation


def _responses(rve, law, F, state, cache, substeps):
    return {
        S: evaluate(rve, law, F, state, substeps=S, neighbours=cache, tangent=False)
        for S in substeps
    }


def test_the_response_converges_at_first_order_as_the_substep_shrinks(start):
    """mu = 0.5, an increment 1e-2 of compression and shear (17 contacts slide): |P_S -
    P_2S| halves with every halving of the sub-step (measured: 6.0e-5, 3.0e-5, 1.5e-5,
    7.5e-6 of |P|, docs/friction.md)."""
    rve, state, cache = start
    law = ContactLaw(rve.kn, mu=0.5)
    F = np.eye(2) + 1e-2 * MIXED
    out = _responses(rve, law, F, state, cache, (1, 2, 4, 8, 16))
    scale = np.linalg.norm(out[16].first_piola)
    diff = [np.linalg.norm(out[S].first_piola - out[2 * S].first_piola) / scale
            for S in (1, 2, 4, 8)]  # fmt: skip
    assert out[16].sliding > 0
    assert 1e-6 < diff[-1] < 1e-4  # a real difference, small
    for a, b in zip(diff, diff[1:], strict=False):
        assert 1.6 < a / b < 2.5  # first order


def test_a_sliding_shear_increment_converges_as_the_substep_shrinks(start):
    """mu = 0.3, shear 1e-2 (23-26 contacts slide): the deviation from 64 sub-steps falls
    by more than half from S = 1 to 4 and from 4 to 16 (measured 1.4e-4, 5.4e-5, 5.6e-6 of
    |P|); the stick/slip events make the differences uneven, not the trend."""
    rve, state, cache = start
    law = ContactLaw(rve.kn, mu=0.3)
    F = np.eye(2) + 1e-2 * SHEAR
    out = _responses(rve, law, F, state, cache, (1, 4, 16, 64))
    ref = out[64].first_piola
    err = [np.linalg.norm(out[S].first_piola - ref) / np.linalg.norm(ref) for S in (1, 4, 16)]
    assert out[1].sliding > 0 and out[64].sliding > 0
    assert err[0] > 1e-5
    assert err[1] < 0.5 * err[0] and err[2] < 0.5 * err[1]


def _central_tangent(rve, law, F, state, cache, S, h=1e-8):
    A = np.zeros((4, 4))
    branches = set()
    for k in range(4):
        dF = np.zeros(4)
        dF[k] = h
        dF = dF.reshape(2, 2)
        P = []
        for sign in (1, -1):
            r = evaluate(rve, law, F + sign * dF, state, substeps=S, neighbours=cache,
                         tangent=False)  # fmt: skip
            P.append(r.first_piola)
            branches.add(r.state["contacts"].tobytes() + r.state["sliding"].tobytes())
        A[:, k] = ((P[0] - P[1]) / (2 * h)).ravel()
    return A, len(branches) == 1


@pytest.mark.parametrize("mu, D, S", [(0.3, SHEAR, 4), (0.5, MIXED, 3)])
def test_the_substepped_tangent_equals_central_differences(start, mu, D, S):
    """The chain through the sub-steps (41) is the derivative of the sub-stepped map (to
    the differences' own error, ~1e-8); the last sub-step's one-step tangent (40) is not
    (measured 6e-3 and 2e-4 of |A| off)."""
    rve, state, cache = start
    law = ContactLaw(rve.kn, mu=mu)
    F = np.eye(2) + 1e-2 * D
    r = evaluate(rve, law, F, state, substeps=S, neighbours=cache)
    assert r.sliding > 0
    A = r.tangent.reshape(4, 4)
    Afd, one_branch = _central_tangent(rve, law, F, state, cache, S)
    assert one_branch  # the perturbations keep the last sub-step's contacts and sliding
    scale = np.abs(A).max()
    assert np.abs(A - Afd).max() <= 1e-6 * scale
    last, _ = _walk(rve, law, F, state, S, cache)
    assert np.abs(last.tangent.reshape(4, 4) - Afd).max() > 1e-4 * scale


def test_engine_evaluates_every_gauss_point_in_substeps(start):
    rve, state, _ = start
    law = ContactLaw(rve.kn, mu=0.3)
    F = np.stack([np.eye(2) + 1e-2 * SHEAR, np.eye(2) - 5e-3 * MIXED])
    e = RelaxedFrictionalEngine(rve, law, threads=1, substeps=3)
    out = e.evaluate(F)
    for m in range(2):
        one = evaluate(rve, law, F[m], e.store.committed(m), substeps=3)
        assert out.first_piola[m].tobytes() == one.first_piola.tobytes()
        assert out.tangent[m].tobytes() == one.tangent.tobytes()
    assert e.last_dissipation[0] > 0.0


@pytest.mark.parametrize("bad", [0, -1, MAX_SUBSTEPS + 1, 2.0, True, "4", None])
def test_bad_substeps_are_refused_in_one_line(start, bad):
    rve, state, _ = start
    law = ContactLaw(rve.kn, mu=0.3)
    with pytest.raises(InputError, match="substeps: must be an integer from 1 to") as exc:
        evaluate(rve, law, np.eye(2), state, substeps=bad)
    assert "\n" not in str(exc.value)
    with pytest.raises(InputError):
        RelaxedFrictionalEngine(rve, law, substeps=bad)


# ------------------------------------------------------------------ wiring


def test_rve_eval_substeps_answers_as_the_library(start, capsys):
    rve, state, _ = start
    argv = ["rve", "eval", "example", "--kinematics", "relaxed", "--friction", "0.3",
            "--F", "1,0.01,0,1", "--substeps", "4"]  # fmt: skip
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    r = evaluate(rve, ContactLaw(rve.kn, mu=0.3), np.eye(2) + 1e-2 * SHEAR, state, substeps=4)
    assert out["substeps"] == 4 and out["sliding"] == r.sliding
    assert out["P"] == r.first_piola.tolist() and out["A"] == r.tangent.reshape(2, 2, 2, 2).tolist()


def _exit_code(argv) -> int:
    """``twoscale ARGV``'s exit code (an argparse error exits at once)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--substeps", "4"], "--substeps: sub-steps of a macro increment need --friction MU"),
        (["--friction", "0.3", "--substeps", "0"], "--substeps: must be an integer from 1 to"),
        (["--friction", "0.3", "--substeps", "1001"], "from 1 to 1000, got 1001"),
        (["--friction", "0.3", "--substeps", "2.5"], "'2.5' is not an integer"),
    ],
)
def test_rve_eval_refuses_bad_substeps_in_one_line(capsys, argv, message):
    base = ["rve", "eval", "example", "--kinematics", "relaxed", "--F", "1,0,0,1"]
    assert _exit_code([*base, *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.strip().count("\n") == 0


@pytest.mark.parametrize(
    "command, argv, message",
    [
        ("run", ["biaxial", "--substeps", "2"], "contact.substeps: sub-steps of a macro "
         "increment need contact.mu > 0"),
        ("run", ["biaxial", "--friction", "0.3", "--kinematics", "relaxed", "--substeps", "0"],
         "contact.substeps: must be an integer from 1 to 1000, got 0"),
        ("run", ["biaxial", "--friction", "0.3", "--kinematics", "relaxed",
                 "--set", "contact.substeps=2.0"], "contact.substeps: must be an integer"),
        ("slope", ["--friction", "0.3", "--kinematics", "relaxed", "--substeps", "1001"],
         "contact.substeps: must be an integer from 1 to 1000, got 1001"),
        ("slope", ["--substeps", "3"], "contact.substeps: sub-steps of a macro increment"),
    ],
)  # fmt: skip
def test_scene_commands_refuse_bad_substeps_in_one_line(capsys, command, argv, message):
    assert _exit_code([command, *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.strip().count("\n") == 0


def test_a_scene_file_substeps_reach_the_frictional_engine(tmp_path):
    from workflows.run.runner import engine_kwargs, settings_rve
    from workflows.scenes import registry as scenes

    path = tmp_path / "b.toml"
    path.write_text('scene = "biaxial"\n[solver]\nkinematics = "relaxed"\n'
                    "[contact]\nmu = 0.3\nsubsteps = 3\n")  # fmt: skip
    kind, where = scenes.resolve(str(path))
    settings = scenes.load(kind, where, {}).settings
    assert settings.substeps == 3 and settings.friction["mu"] == 0.3
    rve = settings_rve(settings)
    with make_engine(settings.engine, rve, **engine_kwargs(settings, rve)) as engine:
        assert isinstance(engine, RelaxedFrictionalEngine) and engine.substeps == 3
    plain = scenes.load(kind, where, {"contact.substeps": 1}).settings
    assert plain.substeps == 1 and "substeps" not in engine_kwargs(plain, rve)


def test_make_engine_refuses_substeps_without_friction(start):
    rve, _, _ = start
    with pytest.raises(InputError, match="need a frictional contact law"):
        make_engine("native", rve, kinematics="relaxed", substeps=2)


def test_the_predictor_rate_equals_central_differences_of_the_predictor(start):
    """The unknowns held at the predictor (the pinned translation, particles off the
    network) move with the state before, turned by the rotation of F_k F_{k-1}^-1."""
    from coupler.micro.relaxed.frictional_substeps import Rate, _predictor_rate

    rve, state, cache = start
    law = ContactLaw(rve.kn, mu=0.3)
    rng = np.random.default_rng(5)
    N, rref = rve.n_particles, float(np.mean(rve.radii))
    Fn = np.array([[1.01, 0.02], [-0.03, 0.98]])
    F0 = Fn + np.array([[0.2, 0.5], [-0.4, 0.1]])  # a large increment: a real rotation
    w0, th0 = 1e-3 * rng.standard_normal((N, 2)), rng.standard_normal(N)
    q = rng.standard_normal((3 * N, 4))
    before = Rate(q, np.zeros((0, 4)), np.zeros((0, 4), dtype=np.int64), 2 / 5)
    c = committed_of(rve, state)

    def predicted(F):
        d = (F - F0).ravel()
        qd = (q @ d).reshape(N, 3)
        Fb = Fn + before.weight * (F - Fn)
        prev = RF.Committed(Fb, w0 + qd[:, :2], th0 + qd[:, 2] / rref, c.key, c.xi)
        w, th = RF.predictor(Fn + (3 / 5) * (F - Fn), prev)
        return np.column_stack([w, rref * th]).ravel()

    Fb0 = Fn + before.weight * (F0 - Fn)
    problem = RF.Problem(rve, law, Fn + (3 / 5) * (F0 - Fn),
                         RF.Committed(Fb0, w0, th0, c.key, c.xi), cache)  # fmt: skip
    rate = _predictor_rate(problem, before, 3 / 5)
    h = 1e-6
    fd = np.column_stack([
        (predicted(F0 + h * E) - predicted(F0 - h * E)) / (2 * h)
        for E in np.eye(4).reshape(4, 2, 2)
    ])  # fmt: skip
    assert np.abs(rate - fd).max() <= 1e-7 * np.abs(fd).max()
