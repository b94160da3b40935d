"""The slope driver and ``twoscale slope`` on a small scene (17 elements, example RVE)."""

import importlib
import importlib.util
import json

import numpy as np
import pytest
from macro_small import SMALL_MESH_TOML

from workflows.cli import main
from workflows.scenes.slope.run import run_slope
from workflows.scenes.slope.scene import load_scene

SMALL_SCENE = (
    SMALL_MESH_TOML
    + """[material]
rve = "example"
[loading]
footing_steps = 2
[solver]
engine = "native"
[crosscheck]
sample = {sample}
"""
)


def _scene(tmp_path, sample=0):
    p = tmp_path / "small.toml"
    p.write_text(SMALL_SCENE.format(sample=sample))
    return p


def test_run_fills_the_data_contract(tmp_path):
    lines = []
    run = run_slope(load_scene(_scene(tmp_path)), progress=lines.append)
    n, ne = len(run.nodes), len(run.cells)
    assert ne == 17 and run.gauss_points.shape == (ne, 4, 2)
    assert set(run.boundary) == {"bottom", "left", "right", "footing", "surface"}
    assert [s.index for s in run.steps] == [0, 1, 2]
    assert [s.load_factor for s in run.steps] == [0.0, 0.5, 1.0]
    for s in run.steps:
        assert s.displacement.shape == s.reactions.shape == s.external.shape == (n, 2)
        assert s.F.shape == s.P.shape == (ne, 4, 2, 2) and s.contacts.shape == (ne, 4)
        assert s.energy_norm[0] == 1.0 and s.energy_norm[-1] <= 1e-20
        assert len(s.bodies["footing"]) == 3 and s.crosscheck_deviation is None
        # free nodes carry no reaction; reactions balance all external loads
        assert np.all(s.reactions[run.boundary["surface"][1:-1], 1] == 0.0)
        assert np.abs((s.reactions + s.external).sum(axis=0)).max() < 1e-9 * 4e7
    assert run.steps[-1].external[:, 1].sum() == pytest.approx(
        -run.rho * run.gravity * 1650.0 + run.footing["force"], rel=1e-12
    )
    assert {"micro", "assembly", "solve", "total"} <= set(run.timings)
    assert len(lines) == 4 and "step  2/2" in lines[-1]


def test_cli_writes_the_outputs(tmp_path, capsys):
    out = tmp_path / "out"
    assert (
        main(
            [
                "slope",
                "--engine",
                "native",
                "--scene",
                str(_scene(tmp_path)),
                "--out",
                str(out),
                "--steps",
                "1",
            ]
        )
        == 0
    )
    assert "step  1/1" in capsys.readouterr().out
    if importlib.util.find_spec("workflows.output.writer") is not None:
        assert (out / "results.h5").is_file() and (out / "report.md").is_file()
        report = (out / "report.md").read_text().splitlines()
        assert report[2] == (
            "**Status: completed** (full load reached: the gravity step and 1 footing step)."
        )
        info = json.loads((out / "run.json").read_text())
        assert info["status"] == "completed" and info["failure"] is None


def test_cli_bad_scene_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[footing]\nforce = 'heavy'\n")
    assert main(["slope", "--scene", str(bad)]) == 2
    assert "footing.force" in capsys.readouterr().err


def _lammps_available():
    try:
        importlib.import_module("coupler.micro.affine.lammps")
    except ImportError:
        return False
    return True


@pytest.mark.lammps
def test_both_engines_give_the_same_slope(tmp_path):
    if not _lammps_available():
        pytest.skip("coupler.micro.affine.lammps not importable")
    scene = load_scene(_scene(tmp_path, sample=4))
    native = run_slope(scene, engine="native", progress=lambda s: None)
    lammps = run_slope(scene, engine="lammps", progress=lambda s: None)
    for a, b in zip(native.steps, lammps.steps, strict=True):
        scale = np.abs(a.displacement).max()
        assert np.abs(a.displacement - b.displacement).max() < 1e-9 * scale
        assert np.allclose(a.bodies["footing"], b.bodies["footing"], rtol=1e-9, atol=1e-12)
        assert len(a.energy_norm) == len(b.energy_norm)
        assert a.crosscheck_deviation < 1e-10 and b.crosscheck_deviation < 1e-10


def test_crosscheck_deviation_measures_the_relative_difference_of_P():
    from macro_small import native_engine

    from coupler.micro.engine import MicroResponse
    from workflows.run.runner import crosscheck_deviation

    engine = native_engine()

    class Off:  # the same law, P scaled by 1 + 1e-3
        def evaluate(self, F, *, tangent=True):
            r = engine.evaluate(F, tangent=False)
            return MicroResponse(r.energy, r.first_piola * (1 + 1e-3), None, r.contacts)

    rng = np.random.default_rng(5)
    F = np.eye(2) + 0.01 * rng.standard_normal((10, 4, 2, 2))
    P = engine.evaluate(F.reshape(-1, 2, 2), tangent=False).first_piola.reshape(F.shape)
    assert crosscheck_deviation(engine, F, P, sample=6, seed=1) < 1e-14
    dev = crosscheck_deviation(Off(), F, P, sample=6, seed=1)
    assert 0.5e-3 < dev <= 1.0001e-3
