"""``[output] states``: the load steps whose committed micro states go into results.h5
(issue 12 item 4; workflows/run/state_steps.py).  The relaxed runs that write them, also on
2 ranks and after a restart, are in tests/test_relaxed_slope.py."""

from __future__ import annotations

import subprocess
import sys

import pytest
from macro_small import SMALL_MESH_TOML, small_mesh

import workflows.run.runner
from coupler.errors import InputError
from coupler.macro.schedule import Stage
from coupler.rve import example_rve_path
from workflows.run.runner import run_problem
from workflows.run.settings import RunSettings
from workflows.run.state_steps import state_steps, unwritten_note
from workflows.scenes.slope.problem import slope_problem, slope_stages
from workflows.scenes.slope.scene import load_scene

STAGES = slope_stages(20)  # step 0: gravity; steps 1..20: footing


@pytest.mark.parametrize(
    ("names", "steps"),
    [
        (["last"], set()),  # the last converged step: written whatever the names
        ([], set()),
        ([0, 7], {0, 7}),
        (["gravity"], {0}),  # a stage: its last step
        (["footing"], {20}),
        (["footing:1", "footing:10"], {1, 10}),  # STAGE:J, J = 1 .. the stage's steps
        (["gravity:1", 3, "footing:3", "last"], {0, 3}),
        (["all"], set(range(21))),
    ],
)
def test_names_pick_the_load_steps_of_the_schedule(names, steps):
    assert state_steps(names, STAGES, "w") == steps


def test_names_in_a_schedule_of_several_stages():
    stages = [Stage("confine", 1), Stage("compress", 4), Stage("unload", 2)]
    assert state_steps(["confine", "compress:2", "compress", "unload:1"], stages, "w") == {
        0, 2, 4, 5
    }  # fmt: skip


@pytest.mark.parametrize(
    ("names", "words"),
    [
        ([21], "step 21 is not in the schedule"),
        ([-1], "step -1 is not in the schedule"),
        (["foting"], "'foting' names no load step"),
        (["footing:0"], "stage 'footing' has steps 1..20"),
        (["footing:21"], "stage 'footing' has steps 1..20"),
        (["slab:1"], "'slab:1' names no load step"),
        ("last", "must be a list of load steps"),
        ([True], "must be a list of load steps"),
        ([1.5], "must be a list of load steps"),
    ],
)
def test_a_name_that_fits_no_step_is_one_line_naming_what_fits(names, words):
    with pytest.raises(InputError) as exc:
        state_steps(names, STAGES, "scene s.toml: output.states")
    msg = str(exc.value)
    assert msg.startswith("scene s.toml: output.states: ") and words in msg
    assert "\n" not in msg
    if "names no" in words or "not in the schedule" in words:
        assert "'gravity', 'footing'" in msg and "footing:1..20" in msg


RELAXED = SMALL_MESH_TOML + '[material]\nrve = "example"\n[solver]\nengine = "native"\n'


def _slope(tmp_path, text):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return load_scene(path)


def test_the_slope_scene_reads_the_key_and_defaults_to_the_last_step(tmp_path):
    assert load_scene().settings.states == ("last",)
    text = RELAXED + '[engine]\nkinematics = "relaxed"\n[output]\nstates = ["gravity", 3]\n'
    assert _slope(tmp_path, text).settings.states == ("gravity", 3)
    with pytest.raises(InputError, match="step 21 is not in the schedule"):
        _slope(tmp_path, text.replace("3]", "21]"))  # the default 20 footing steps


def test_affine_kinematics_check_the_names_and_note_that_none_is_written(tmp_path):
    # one scene file for --kinematics affine and relaxed: the names are still checked ...
    assert _slope(tmp_path, RELAXED + "[output]\nstates = [2]\n").settings.states == (2,)
    with pytest.raises(InputError, match="step 21 is not in the schedule"):
        _slope(tmp_path, RELAXED + "[output]\nstates = [21]\n")
    # ... and the run says that affine kinematics have no state to write
    note = unwritten_note((2, "last", "gravity"), stateful=False)
    assert note == (
        "output.states names 2, 'gravity', but affine kinematics keep no micro state: "
        "none is written"
    )
    assert unwritten_note((2,), stateful=True) is None
    assert unwritten_note(("last",), stateful=False) is None


def test_footing_and_biaxial_scenes_check_the_key_against_their_schedules():
    from workflows.scenes.biaxial.scene import load_scene as biaxial
    from workflows.scenes.footing.scene import load_scene as footing

    relaxed = {"solver.kinematics": "relaxed"}
    assert biaxial(None, {**relaxed, "output.states": ["compress:3"]}).settings.states == (
        "compress:3",
    )
    with pytest.raises(InputError, match=r"a stage \('compress'\), STAGE:J \(compress:1..10\)"):
        biaxial(None, {**relaxed, "output.states": ["settlement"]})
    assert footing(None, {**relaxed, "output.states": ["settlement:12"]}).settings.states == (
        "settlement:12",
    )
    with pytest.raises(InputError, match="stage 'settlement' has steps 1..12"):
        footing(None, {**relaxed, "output.states": ["settlement:13"]})


def test_the_run_loop_checks_the_names_before_any_engine(monkeypatch):
    def no_engine(*args, **kwargs):
        raise AssertionError("an engine was made before the names were checked")

    monkeypatch.setattr(workflows.run.runner, "make_engine", no_engine)
    problem = slope_problem(small_mesh(), rho=2.5e3, gravity=9.81, force=-4e5, footing_steps=2)
    base = dict(kind="slope", rve_path=example_rve_path(), kn=2.8e7, source="python")
    with pytest.raises(InputError, match="python: output.states: 'footing:3'"):
        run_problem(problem, RunSettings(**base, kinematics="relaxed", states=("footing:3",)))
    with pytest.raises(InputError, match="python: output.states: step 3 is not in"):
        run_problem(problem, RunSettings(**base, states=(3,)))  # affine: checked too


def test_cli_refuses_a_bad_name_with_exit_2_and_creates_nothing(tmp_path):
    scene = tmp_path / "s.toml"
    scene.write_text(
        RELAXED + '[engine]\nkinematics = "relaxed"\n[output]\nstates = ["footing:99"]\n'
    )
    out = tmp_path / "out"
    res = subprocess.run(
        [sys.executable, "-m", "workflows.cli", "slope", "--scene", str(scene), "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "output.states: 'footing:99': stage 'footing' has steps 1..20" in res.stderr
    assert not out.exists() and not res.stdout


def test_an_affine_run_with_named_steps_writes_none_and_says_so(tmp_path):
    """The light affine slope (17 elements, 70 discs, 1 footing step: a few seconds)."""
    from workflows.scenes.slope.run import run_slope

    lines = []
    text = RELAXED + "[loading]\nfooting_steps = 1\n[crosscheck]\nsample = 0\n"
    scene = _slope(tmp_path, text + '[output]\nstates = ["all"]\n')
    run = run_slope(scene, out_dir=tmp_path / "out", progress=lines.append)
    assert all(st.micro_state is None for st in run.steps)
    note = "output.states names 'all', but affine kinematics keep no micro state"
    assert any(note in line for line in lines)
    assert f"Note: {note}" in (tmp_path / "out" / "report.md").read_text()
    import h5py

    with h5py.File(tmp_path / "out" / "results.h5", "r") as f:
        assert not any("micro_state" in g for g in f["steps"].values())


def test_every_field_of_a_state_is_written_whatever_its_name(tmp_path):
    """A later micro law's fields (here a per-particle ``slip`` and a per-contact
    ``history``) go into results.h5 as the relaxed RVE's do: the writers know no names."""
    import h5py
    import numpy as np

    from coupler.micro.state.store import MicroState, StateStore
    from workflows.output.results import _read_step, _write_step
    from workflows.run.data import StepData
    from workflows.run.runner import micro_states

    class _Stateful:  # what the run loop sees of a path-dependent engine
        def commit(self): ...

    rng = np.random.default_rng(3)
    engine = _Stateful()
    engine.store = StateStore(MicroState(slip=np.zeros(5), history=np.zeros((0, 2))))
    engine.store.restore(
        [MicroState(slip=rng.random(5), history=rng.random((k, 2))) for k in (2, 0, 3, 1)]
    )
    ms = micro_states(engine, (1, 4))
    assert ms["slip"].shape == (1, 4, 5) and ms["history@counts"].tolist() == [[2, 0, 3, 1]]
    z = np.zeros((1, 4, 2, 2))
    step = StepData(0, 0.0, np.zeros((4, 2)), np.zeros((4, 2)), np.zeros((4, 2)), [1.0], {},
                    z + np.eye(2), z, np.zeros((1, 4), int), micro_state=ms)  # fmt: skip
    with h5py.File(tmp_path / "r.h5", "w") as f:
        _write_step(f.create_group("s"), step)
    with h5py.File(tmp_path / "r.h5", "r") as f:
        back = _read_step(f["s"], ()).micro_state
    assert set(back) == {"slip", "history", "history@counts"}
    for k, v in ms.items():
        assert back[k].tobytes() == np.asarray(v).tobytes() and back[k].dtype == v.dtype
