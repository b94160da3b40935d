"""Macro extremes (issue 9) at small size; the full-size runs are in docs/extremes.md.

* every mesh division x4 at full load: converges (no cuts, Newton stays fast);
* the overload (10x the paper's force): tests/test_macro_overload.py;
* issue 27's inputs: steps that add no load, a first step past the footing's capacity,
  elements x steps beyond the bound (the command-line rows of the table: the tests it
  names).
"""

import numpy as np
import pytest

from workflows.scenes.slope.run import run_slope
from workflows.scenes.slope.scene import load_scene

SMALL = """
[mesh]
crest = [{c0}, {c1}, {c2}, {c3}]
embankment_rows = {rows_e}
foundation_rows = {rows_f}
toe_columns = {toe}
[material]
rve = "example"
[loading]
footing_steps = 4
[solver]
engine = "native"
[crosscheck]
sample = 0
"""


def _run(tmp_path, factor):
    d = dict(c0=1, c1=2, c2=1, c3=1, rows_e=2, rows_f=1, toe=2)
    path = tmp_path / f"x{factor}.toml"
    path.write_text(SMALL.format(**{k: v * factor for k, v in d.items()}))
    return run_slope(load_scene(path), progress=lambda line: None)


def test_every_division_x4_reaches_full_load_without_cuts(tmp_path):
    coarse, middle, fine = _run(tmp_path, 1), _run(tmp_path, 2), _run(tmp_path, 4)
    assert len(fine.cells) == 16 * len(coarse.cells) == 272
    assert fine.failure is None and [s.load_factor for s in fine.steps] == [0, 0.25, 0.5, 0.75, 1]
    for step in fine.steps:
        assert step.cuts == 0 and len(step.energy_norm) <= 8 and step.energy_norm[-1] <= 1e-20
    # measured settlements: 1.722 (x1), 1.809 (x2), 1.875 m (x4); within 15 % of x1
    uy_coarse, uy_fine = coarse.steps[-1].bodies["footing"][1], fine.steps[-1].bodies["footing"][1]
    assert uy_fine < 0 and abs(uy_fine - uy_coarse) < 0.15 * abs(uy_coarse)
    uy_middle = middle.steps[-1].bodies["footing"][1]  # and the changes shrink as h halves
    assert abs(uy_fine - uy_middle) < abs(uy_middle - uy_coarse)
    F = fine.steps[-1].F.reshape(-1, 2, 2)
    assert np.all(np.linalg.det(F) > 0)


# -- issue 27: inputs at the edges of the scenes (docs/extremes.md, macro extremes) -----


def _small(tmp_path, **overrides):
    d = dict(c0=1, c1=2, c2=1, c3=1, rows_e=2, rows_f=1, toe=2)
    path = tmp_path / "small.toml"
    path.write_text(SMALL.format(**d))
    return load_scene(path, overrides)


def test_footing_steps_and_a_weight_that_add_no_load_converge(tmp_path):
    """Zero footing force, a tiny one, a weight of 1e-300: every step converges (the
    residual floor); the footing does not move under a zero force."""
    zero = run_slope(_small(tmp_path, **{"footing.force": 0.0}), progress=lambda line: None)
    assert zero.failure is None and [s.energy_norm for s in zero.steps[1:]] == [[0.0]] * 4
    assert all(s.bodies["footing"] == zero.steps[0].bodies["footing"] for s in zero.steps)
    tiny = run_slope(_small(tmp_path, **{"footing.force": -1e-3}), progress=lambda line: None)
    assert tiny.failure is None and all(len(s.energy_norm) <= 2 for s in tiny.steps[1:])
    light = run_slope(_small(tmp_path, **{"material.gravity": 1e-300}), progress=lambda line: None)
    assert light.failure is None and light.steps[0].energy_norm == [0.0]
    assert light.steps[-1].energy_norm[-1] <= 1e-20


def test_footing_past_its_capacity_in_one_step_keeps_the_limit_state_and_bracket():
    """Force control at 3e7 N/m in one step (capacity about 0.72 of it): exit 1 with the
    limit state as step 0 and the bisection bracket [0.71738, 0.71802] of the force."""
    from coupler.errors import ConvergenceError
    from workflows.scenes.footing import load_scene as load_footing

    scene = load_footing(None, {
        "loading.steps": 1, "mesh.rows": 3, "mesh.side_columns": 2,
        "mesh.footing_columns": 2, "footing.control": "force", "footing.force": 3e7,
        "footing.check": False, "solver.limit_load_tolerance": 1e-3,
    })  # fmt: skip
    with pytest.raises(ConvergenceError) as failed:
        scene.run(progress=lambda line: None)
    run = failed.value.run
    bracket = run.failure["limit_search"]
    assert [s.limit_state for s in run.steps] == [True]
    assert round(bracket["converged"]["load"], 5) == 0.71738
    assert round(bracket["failed"]["load"], 5) == 0.71802


@pytest.mark.parametrize(
    "kind, overrides",
    [
        ("biaxial", {"mesh.nx": 300, "mesh.ny": 300, "loading.steps": 100_000}),
        ("footing", {"loading.steps": 100_000}),
        ("slope", {"loading.footing_steps": 100_000}),
    ],
)
def test_elements_times_steps_beyond_the_bound_is_refused_in_every_scene(kind, overrides):
    from coupler.errors import InputError
    from workflows.scenes import registry as scenes

    with pytest.raises(InputError, match="element-steps in memory"):
        scenes.load(scenes.SCENES[kind], None, overrides)
