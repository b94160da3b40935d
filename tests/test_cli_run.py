"""``twoscale run SCENE`` (issue 11 item 3): a shipped scene by name or a scene file
whose ``scene = "..."`` key names its type; ``--set`` overrides; ``[engine]`` options
reach the engine through the registry; ``twoscale slope`` is the same run."""

from pathlib import Path

import h5py
import numpy as np
import pytest
from macro_small import SMALL_MESH_TOML

from workflows.cli import main
from workflows.cli.cmd_run import parse_set

GMSH = Path(__file__).parent / "data" / "specimen_v22.msh"
SMALL = (
    'scene = "slope"\n'
    + SMALL_MESH_TOML
    + """[material]
rve = "example"
[loading]
footing_steps = 2
[solver]
engine = "native"
[crosscheck]
sample = 0
"""
)


def _displacements(path):
    with h5py.File(path, "r") as f:
        return [f["steps"][k]["displacement"][()] for k in f["steps"]]


def test_run_of_a_slope_file_is_the_slope_command(tmp_path, capsys):
    scene = tmp_path / "small.toml"
    scene.write_text(SMALL)
    assert main(["run", str(scene), "--out", str(tmp_path / "a")]) == 0
    assert main(["slope", "--scene", str(scene), "--out", str(tmp_path / "b")]) == 0
    a, b = (_displacements(tmp_path / x / "results.h5") for x in "ab")
    assert len(a) == 3 and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert (tmp_path / "a" / "table2.md").is_file() and (tmp_path / "a" / "slope.xdmf").is_file()


def test_engine_table_options_reach_the_engine(tmp_path, capsys):
    """kernel = "generic" (the native engine's any-dimension path) gives the 2D fast
    path's answer; the option is in the run's scene record."""
    scene = tmp_path / "small.toml"
    scene.write_text(SMALL + '[engine]\nkernel = "generic"\n')
    assert main(["run", str(scene), "--out", str(tmp_path / "g")]) == 0
    scene.write_text(SMALL)
    assert main(["run", str(scene), "--out", str(tmp_path / "a")]) == 0
    g, a = (_displacements(tmp_path / x / "results.h5") for x in "ga")
    assert all(np.allclose(x, y, rtol=1e-12, atol=1e-14) for x, y in zip(g, a, strict=True))
    assert '"kernel": "generic"' in (tmp_path / "g" / "run.json").read_text()


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["run", "moon"],
            "neither a shipped scene (slope, biaxial, footing, triaxial, footing3d) nor a file",
        ),
        (["run", "slope", "--set", "loading.footing_steps"], "give SECTION.KEY=VALUE"),
        (["run", "slope", "--set", "engine.kernl=1", "--engine", "native"], "no option 'kernl'"),
        (["run", "slope", "--set", "engine.kinematics='plastic'"], "no 'plastic' kinematics"),
        (["run", "slope", "--set", "solver.kinematics='plastic'"], "no 'plastic' kinematics"),
        (["run", "biaxial", "--set", "solver.kinematics='plastic'"], "solver.kinematics"),
        (["run", "slope", "--set", "loading.footing_steps='a'"], "loading.footing_steps"),
        (["run", "biaxial", "--restart", "--out", "x"], "keeps no checkpoint"),
        # an override is checked as the file's key is (one merge, workflows/run/scene_file.py)
        (["run", "slope", "--set", "loading.footing_step=5"], "unknown key loading.footing_step"),
        (["run", "footing", "--set", "loading.step=5"], "unknown key loading.step"),
        (["run", "biaxial", "--set", "mesh.n=5"], "unknown key mesh.n"),
        (["run", "slope", "--set", "nosection.key=1"], "unknown section [nosection]"),
        (["run", "footing", "--set", "nosection.key=1"], "unknown section [nosection]"),
        (["run", "biaxial", "--set", "nosection.key=1"], "unknown section [nosection]"),
        # one size guard for every scene type, before any work (workflows/run/scene_file.py)
        (
            [
                "run",
                "biaxial",
                "--set",
                "mesh.nx=300",
                "--set",
                "mesh.ny=300",
                "--set",
                "loading.steps=100000",
            ],
            "100000 steps on 90000 elements",
        ),
        (["run", "footing", "--set", "loading.steps=100000"], "100000 steps on 160 elements"),
        (["run", "footing", "--set", "mesh.rows=30000"], "more than the 100000 allowed"),
        (
            ["run", "biaxial", "--set", f"mesh.file='{GMSH}'", "--set", "loading.steps=400000"],
            "400000 steps on 6 elements",
        ),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_a_file_without_its_scene_type_is_refused(tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text(SMALL_MESH_TOML)
    assert main(["run", str(scene)]) == 2
    assert 'no scene = "..." key' in capsys.readouterr().err
    scene.write_text('scene = "dam"\n')
    assert main(["run", str(scene)]) == 2
    assert "unknown scene type 'dam'" in capsys.readouterr().err


def test_set_reads_values_as_toml():
    assert parse_set(["a.b=1", "a.c=2.5", "a.d='x'", "a.e=[1, 2]", "a.f=native"]) == {
        "a.b": 1, "a.c": 2.5, "a.d": "x", "a.e": [1, 2], "a.f": "native",
    }  # fmt: skip


@pytest.mark.parametrize("name", ["biaxial", "footing"])
def test_the_other_shipped_scenes_run_by_name(name, tmp_path, capsys):
    out = tmp_path / name
    assert main(["run", name, "--out", str(out)]) == 0
    assert (out / "results.h5").is_file() and (out / "report.md").is_file()


@pytest.mark.parametrize("name", ["slope", "footing"])
def test_an_out_folder_with_other_files_is_refused_before_any_work(name, tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("keep me")
    assert main(["run", name, "--out", str(out)]) == 2
    assert "thesis.tex" in capsys.readouterr().err and (out / "thesis.tex").is_file()


@pytest.mark.parametrize("name", ["slope", "biaxial", "footing"])
def test_kinematics_option_sets_each_scene_types_own_key(name):
    """``twoscale run NAME --kinematics relaxed`` reaches the scene's solver.kinematics (the
    key of every scene type); without the option the scene's affine default stands."""
    from workflows.cli import build_parser
    from workflows.cli.cmd_run import scene_overrides
    from workflows.scenes import registry as scenes

    kind, path = scenes.resolve(name)
    for argv, want in (
        (["run", name, "--kinematics", "relaxed"], "relaxed"),
        (["run", name], "affine"),
    ):
        args = build_parser().parse_args(argv)
        scene = scenes.load(kind, path, scene_overrides(args, kind))
        assert kind.kinematics_key == "solver.kinematics"
        assert scene["solver.kinematics"] == want


@pytest.mark.parametrize("value", ["0.0", "-1e-3"])
def test_footing_steps_that_add_no_load_converge(value, tmp_path, capsys):
    """A zero (or tiny) footing force: the footing steps add no load and converge at the
    residual floor (coupler/macro/newton.py) instead of failing with a limit load of 0."""
    scene = tmp_path / "small.toml"
    scene.write_text(SMALL)
    assert main(["run", str(scene), "--set", f"footing.force={value}"]) == 0
    out = capsys.readouterr().out
    assert "step  2/2  load 1.000" in out
    assert ("residual at round-off" in out) == (value != "0.0")


@pytest.mark.parametrize("name", ["slope", "biaxial", "footing"])
def test_an_override_is_refused_as_the_same_key_in_a_file(name, tmp_path):
    """The same typo, in a scene file and as an override: the same one-line refusal."""
    from coupler.errors import InputError
    from workflows.scenes import registry as scenes

    kind = scenes.SCENES[name]
    key = "loading.footing_step" if name == "slope" else "loading.step"
    path = tmp_path / "typo.toml"
    path.write_text(f'scene = "{name}"\n[loading]\n{key.split(".")[1]} = 5\n')
    with pytest.raises(InputError, match=f"unknown key {key} ") as in_file:
        scenes.load(kind, path)
    with pytest.raises(InputError, match=f"override: unknown key {key} ") as in_override:
        scenes.load(kind, None, {key: 5})
    assert str(in_file.value).split(": ")[-1] == str(in_override.value).split(": ")[-1]


@pytest.mark.parametrize("cuts, start", [(8, False), (0, True)])
def test_a_slope_whose_gravity_step_fails_is_written_with_its_limit_state(
    cuts, start, tmp_path, capsys
):
    """10^4 times the weight: the first (gravity) step fails; the run is written with its
    limit state (a cut sub-increment's, or without cuts the reference state), and the
    checkpoint of the earlier run in --out is not carried into this run's folder."""
    import json

    scene = tmp_path / "small.toml"
    scene.write_text(SMALL)
    out = tmp_path / "out"
    assert main(["run", str(scene), "--out", str(out)]) == 0
    assert (out / "checkpoint.h5").is_file()
    sets = ["--set", "material.gravity=1e5", "--set", f"solver.max_cuts={cuts}"]
    assert main(["run", str(scene), "--out", str(out), *sets]) == 1
    failure = json.loads((out / "run.json").read_text())["failure"]
    assert failure["step"] == 0 and failure["limit_state_step"] == 0
    assert failure.get("limit_state_start", False) is start
    assert (failure["last_converged"]["gravity"] == 0.0) is start
    assert (out / "von_mises.png").is_file() and not (out / "checkpoint.h5").exists()
