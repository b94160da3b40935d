"""The slope's numbers survive the scenes-as-data refactor (issue 11 item 2): final
displacements to 1e-12 relative and identical Newton iteration counts, against
``tests/slope_baseline.json``, recorded on main (23c5073) before the refactor."""

import json
from pathlib import Path

import numpy as np
import pytest
from macro_small import SMALL_MESH_TOML

from coupler.errors import ConvergenceError
from workflows.output.results import read_results
from workflows.scenes.slope.run import run_slope
from workflows.scenes.slope.scene import load_scene

BASELINE = json.loads((Path(__file__).parent / "slope_baseline.json").read_text())
SMALL = SMALL_MESH_TOML + '[material]\nrve = "example"\n[solver]\nengine = "native"\n'
SCENES = {
    "small_4": SMALL + "[loading]\nfooting_steps = 4\n[crosscheck]\nsample = 0\n",
    "overload": SMALL
    + "[footing]\nforce = -4.0e8\n[loading]\nfooting_steps = 2\n[crosscheck]\nsample = 0\n",
}


def _run(tmp_path, text, overrides=None):
    scene = tmp_path / "scene.toml"
    scene.write_text(text)
    out = tmp_path / "out"
    try:
        run_slope(load_scene(scene, overrides), out_dir=out, progress=lambda line: None)
    except ConvergenceError:
        pass
    return read_results(out / "results.h5")


def _old_names(failure):
    """A failure record in the names recorded before the refactor: the generic record
    calls ``footing_steps`` ``last_step`` and adds ``stage`` and ``moving``."""
    if failure is None:
        return None
    old = {k: v for k, v in failure.items() if k not in ("stage", "moving", "last_step")}
    return {**old, "footing_steps": failure["last_step"]}


def _relative(a, b) -> float:
    a, b = np.asarray(a), np.asarray(b)
    return float(np.abs(a - b).max() / np.abs(b).max())


@pytest.mark.parametrize("name", sorted(SCENES))
def test_small_slope_steps_are_those_recorded_before_the_refactor(tmp_path, name):
    ref = BASELINE[name]
    run = _run(tmp_path, SCENES[name])
    assert _old_names(run.failure) == ref["failure"]
    if run.failure is not None:
        assert run.failure["stage"] == "footing" and run.failure["moving"] == ["footing"]
    assert len(run.steps) == len(ref["steps"])
    for got, want in zip(run.steps, ref["steps"], strict=True):
        assert (got.index, got.load_factor, got.cuts, got.limit_state) == (
            want["index"],
            want["load_factor"],
            want["cuts"],
            want["limit_state"],
        )
        assert len(got.energy_norm) == len(want["energy_norm"])
        assert _relative(got.displacement, want["displacement"]) <= 1e-12
        assert _relative(got.bodies["footing"], want["footing"]) <= 1e-12


@pytest.mark.slow
def test_paper_slope_with_the_native_engine_is_unchanged(tmp_path):
    """The full 380-element, 20-step slope (about 10 s with the cross-check off)."""
    ref = BASELINE["paper_native"]
    text = Path(load_scene().source.removeprefix("scene ")).read_text()
    run = _run(tmp_path, text, {"solver.engine": "native", "crosscheck.sample": 0})
    assert run.failure is None and run.failure == ref["failure"]
    assert [len(s.energy_norm) for s in run.steps] == [s["iterations"] for s in ref["steps"]]
    assert [s.cuts for s in run.steps] == [s["cuts"] for s in ref["steps"]]
    assert _relative(run.steps[-1].displacement, ref["final_displacement"]) <= 1e-12
    for got, want in zip(run.steps, ref["steps"], strict=True):
        assert _relative(got.bodies["footing"], want["footing"]) <= 1e-12
