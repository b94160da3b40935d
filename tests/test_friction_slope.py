"""Frictional RVEs on the slope (issue 23 items 3-5, 8): macro Newton within a stick/slip
branch, the convergence table's branch column, per-contact output in results.h5, restart
and two ranks bitwise with history, and the scene's [contact] table.

The run is the light relaxed slope of tests/test_relaxed_slope.py (17 elements, the 70-disc
example RVE, 1 % of the loads, 2 footing steps) with mu = 0.5: about 15 s.
"""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from results_compare import differences, numeric_datasets
from test_relaxed_slope import LIGHT, _Killed, _mpi_slope

from coupler.errors import InputError
from coupler.micro.contact import ContactLaw
from coupler.micro.relaxed.frictional_engine import evaluate as frictional_evaluate
from coupler.micro.state.store import RAGGED
from workflows.output.writer import _state_at
from workflows.run.checkpoint import read_checkpoint, restart_checkpoint_path
from workflows.scenes.slope.run import run_slope
from workflows.scenes.slope.scene import load_scene
from workflows.scenes.slope.tables import branch_changes, convergence_order

FRICTIONAL = LIGHT + "\n[contact]\nmu = 0.5\n"

#: e_k of these runs reaches 6e-28 at most: values above 1e-26 still measure the order
#: (the table's ROUND_OFF of 1e-20 is the paper's tolerance, too coarse for 3-iteration steps)
FLOOR = 1e-26


def _scene(tmp_path, text=FRICTIONAL, **overrides):
    path = tmp_path / "scene.toml"
    path.write_text(text)
    return load_scene(path, overrides)


@pytest.fixture(scope="module")
def frictional_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("frictional_slope")
    scene = _scene(tmp)
    out = tmp / "out"
    run = run_slope(scene, out_dir=out, progress=lambda line: None)
    return scene, run, out


def test_contact_table_is_validated_in_one_line(tmp_path):
    for text, match in [
        (FRICTIONAL.replace("mu = 0.5", "mu = -0.1"), "mu"),
        (FRICTIONAL.replace("mu = 0.5", "mu = 0.5\nkt = -1.0"), "kt"),
        (FRICTIONAL.replace("mu = 0.5", "mu = 0.5\nmue = 1.0"), "mue"),
        (FRICTIONAL.replace('kinematics = "relaxed"', 'kinematics = "affine"'), "relaxed"),
    ]:
        with pytest.raises(InputError, match=match) as exc:
            _scene(tmp_path, text)
        assert "\n" not in str(exc.value)


def _check_newton_steps_within_a_branch(step) -> int:
    """Every Newton step whose end iterate kept the branch of its start converges
    quadratically, e_k+1 <= e_k^1.8 (where e_k^1.8 is above the floor: below it,
    reaching the floor is all it can do); returns how many steps were checked."""
    e, changes = np.asarray(step.energy_norm), branch_changes(step)
    checked = 0
    for k in range(1, len(e) - 1):
        if changes[k + 1] == 0 and e[k] ** 1.8 > FLOOR and e[k] < 1e-3:
            assert e[k + 1] <= e[k] ** 1.8, (step.index, k, e)
            checked += 1
    return checked


def test_frictional_slope_converges_quadratically_within_a_branch(frictional_run):
    _, run, out = frictional_run
    assert run.status == "completed"
    clean = 0
    for step in run.steps:
        changes = branch_changes(step)
        e = np.asarray(step.energy_norm)
        assert changes is not None and len(changes) == len(e) and changes[0] == 0
        if not any(changes):  # no Gauss point changed its contact or stick/slip set
            order = convergence_order(e, FLOOR)
            assert order is not None and order >= 1.8, (step.index, e)
            clean += 1
        _check_newton_steps_within_a_branch(step)
    assert clean >= 2
    md = (out / "newton.md").read_text()
    assert "branch changes per iteration" in md
    csv = (out / "newton.csv").read_text().splitlines()
    assert "branch_changes" in csv[0]


def test_branch_changes_are_marked_in_the_convergence_table(tmp_path):
    """A load step large enough to make contacts slide: the order read over the change says
    so, and its later iterates still converge fast (the Newton steps within the branch)."""
    text = FRICTIONAL.replace("gravity = 0.0981", "gravity = 0.981").replace(
        "footing_steps = 2", "footing_steps = 1"
    ).replace("force = -4.0e5", "force = -4.0e6")  # fmt: skip
    out = tmp_path / "out"
    run = run_slope(_scene(tmp_path, text), out_dir=out, progress=lambda line: None)
    assert run.status == "completed"
    changed = [st for st in run.steps if any(branch_changes(st))]
    assert changed
    assert sum(_check_newton_steps_within_a_branch(st) for st in changed) >= 1
    assert "(branch changed)" in (out / "newton.md").read_text()


def test_results_h5_holds_the_drawn_points_contacts_with_non_negative_dissipation(
    frictional_run,
):
    _, run, out = frictional_run
    law = ContactLaw(run.kn, mu=0.5)
    with h5py.File(out / "results.h5", "r") as f:
        named = [k for k in f["steps"] if "micro_state" in f["steps"][k]]
        assert named == ["000", "002"]  # [output] states = ["gravity"] and the last
        for key in f["steps"]:
            g = f["steps"][key]
            assert ("networks" in g) == (key in named)
        sliding = 0
        for key in named:
            nets = f["steps"][key]["networks"]
            assert len(nets) == 4  # Fig. 7's four points
            step = next(s for s in run.steps if f"{s.index:03d}" == key)
            for name, point in nets.items():
                e, gp = int(point.attrs["element"]), int(point.attrs["gauss"])
                assert name == f"e{e}_g{gp}"
                units = {k: point[k].attrs["units"] for k in point}
                assert units["normal_force"] == "N/m" and units["dissipation"] == "J/m"
                assert units["rotation"] == "rad"
                fn = point["normal_force"][()]
                ft = point["tangential_force"][()]
                slide = point["sliding"][()]
                diss = point["dissipation"][()]
                assert np.all(fn >= 0.0) and np.all(diss >= 0.0)
                assert np.all(np.abs(ft) <= law.mu * fn * (1 + 1e-12))
                np.testing.assert_array_equal(diss[~slide], 0.0)  # sticking: no work
                # the sliding ones are on the cone
                np.testing.assert_allclose(np.abs(ft[slide]), law.mu * fn[slide], rtol=1e-12)
                f_on_i = point["force"][()]
                np.testing.assert_allclose(
                    np.hypot(*f_on_i.T), np.hypot(fn, ft), rtol=1e-12, atol=1e-9 * fn.max()
                )
                sliding += int(slide.sum())
                # the record is the committed state's: P of the state at its F
                state = _state_at(step.micro_state, e, gp)
                assert len(fn) == len(state["contacts"])
                assert point["rotation"].shape == (len(run.rve.radii),)
                np.testing.assert_array_equal(point["rotation"][()], state["rotation"])
    assert sliding > 0  # the run slides somewhere: the check above is not vacuous
    assert (out / "von_mises.png").stat().st_size > 0  # its panels: rotations, sliding


def test_committed_states_reproduce_the_run_stress(frictional_run):
    """The stored states are the committed ones: evaluated at their own F from themselves (a
    zero increment, purity in (F, committed state)), they give the run's P (the history
    is on or inside the cone, so nothing slides further)."""
    _, run, _ = frictional_run
    last = run.steps[-1]
    law = ContactLaw(run.kn, mu=0.5)
    ms = last.micro_state
    assert {"history", "rotation", "contacts", "sliding"} <= set(ms)
    assert "contacts" + RAGGED in ms
    for e, gp in ((0, 0), (8, 2), (16, 3)):
        state = _state_at(ms, e, gp)
        F = last.F[e, gp]
        r = frictional_evaluate(run.rve, law, F, state, tangent=False)
        P = last.P[e, gp]
        assert np.abs(r.first_piola - P).max() <= 1e-9 * np.abs(P).max()


@pytest.mark.slow
def test_frictional_restart_equals_uninterrupted_bitwise(frictional_run, tmp_path):
    scene, _, full = frictional_run
    out = tmp_path / "out"

    def die_at_step_2(line):
        if line.startswith("step  2/"):
            raise _Killed

    with pytest.raises(_Killed):
        run_slope(scene, out_dir=out, progress=die_at_step_2)
    ckpt = read_checkpoint(restart_checkpoint_path(out))
    assert ckpt.step == 1 and "history" in ckpt.micro_state
    run_slope(scene, out_dir=out, progress=lambda line: None, restart=ckpt)
    assert differences(full / "results.h5", out / "results.h5") == []
    assert numeric_datasets(out / "results.h5") > 50


@pytest.mark.mpi
@pytest.mark.slow
def test_frictional_slope_on_two_ranks_equals_serial_bitwise(frictional_run, tmp_path):
    scene, _, serial = frictional_run
    out = tmp_path / "out"
    res = _mpi_slope(scene.source.removeprefix("scene "), out)
    assert res.returncode == 0, res.stderr
    assert "2 MPI ranks" in res.stdout
    assert differences(serial / "results.h5", out / "results.h5") == []
    with h5py.File(out / "results.h5", "r") as f:
        assert "networks" in f["steps/002"] and "history" in f["steps/002/micro_state"]
    run_json = json.loads((out / "run.json").read_text())
    assert run_json["scene"]["contact"]["mu"] == 0.5
