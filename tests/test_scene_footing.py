"""The footing scene (workflows/scenes/footing): ground mesh, and the load-settlement
curve under displacement control reproduced by force control where both converge."""

import numpy as np
import pytest

from coupler.errors import InputError
from coupler.macro.newton import LoadNotReached, NewtonSettings, solve_increment
from coupler.micro import make_engine
from coupler.rve import example_rve_path, load_rve
from workflows.scenes.footing.mesh import graded, ground_mesh
from workflows.scenes.footing.problem import BODY, LOAD, footing_problem, through

SMALL = dict(footing_columns=4, side_columns=3, rows=4, grading=3.0)


def _run(problem):
    system = problem.system(make_engine("native", load_rve(example_rve_path())))
    state = system.evaluate(np.zeros(system.n_unknowns), problem.initial_load())
    out = []
    for _, load in problem.load_steps():
        try:
            state = solve_increment(system, state, load, NewtonSettings(tolerance=1e-20)).state
        except LoadNotReached:
            break
        out.append((state.response.q[BODY].copy(), system.body_load(state, BODY)))
    return out


def test_graded_spacing_and_ground_sets():
    x = graded(3.0, 4, 8.0)
    h = np.diff(x)
    assert x[0] == 0.0 and x[-1] == pytest.approx(3.0, rel=1e-15)
    assert h[-1] / h[0] == pytest.approx(8.0, rel=1e-12) and np.all(np.diff(h) > 0)
    m = ground_mesh(10.0, 5.0, 2.0, **SMALL)
    X = m.nodes
    assert len(m.cells) == (4 + 2 * 3) * 4
    foot = X[m.node_set("footing")]
    assert np.all(foot[:, 1] == 0.0) and foot[:, 0].min() == 4.0 and foot[:, 0].max() == 6.0
    assert len(foot) == 5 and np.all(X[m.node_set("bottom"), 1] == -5.0)
    assert set(X[m.node_set("left"), 0]) == {0.0} and set(X[m.node_set("right"), 0]) == {10.0}
    with pytest.raises(InputError, match="footing width"):
        ground_mesh(2.0, 5.0, 3.0, **SMALL)


def test_force_control_through_the_reactions_settles_as_prescribed():
    mesh = ground_mesh(10.0, 5.0, 2.0, **SMALL)
    disp = _run(footing_problem(mesh, control="displacement", steps=3, settlement=0.3))
    assert len(disp) == 3
    settle = [-q[1] for q, _ in disp]
    force = [-Q[1] for _, Q in disp]
    assert np.allclose(settle, [0.1, 0.2, 0.3], rtol=0, atol=1e-15)
    assert np.all(np.diff([0.0, *force]) > 0)  # the footing needs more force to settle more
    for _, Q in disp:  # the reaction acts through the pole: no horizontal force, no moment
        assert abs(Q[0]) < 1e-9 * abs(Q[1]) and abs(Q[2]) < 1e-9 * abs(Q[1])
    top = max(force)
    problem = footing_problem(
        mesh, control="force", force=top, stages=through(LOAD, np.array(force) / top)
    )
    forced = _run(problem)
    assert len(forced) == 3
    for (q, _), (qf, Qf), f in zip(disp, forced, force, strict=True):
        assert np.abs(qf - q).max() < 1e-9 * abs(q[1])  # u_x, u_y, theta
        assert Qf[1] == pytest.approx(-f, rel=1e-9)  # the footing carries the applied force


def test_footing_scene_runs_at_small_size_and_writes_its_files(tmp_path):
    """The shipped scene at small size (examples as tests): a converged curve that
    the force-controlled check reproduces, and its files."""
    import json

    from workflows.scenes.footing import load_scene

    small = {f"mesh.{k}": v for k, v in SMALL.items()}
    scene = load_scene(None, {**small, "loading.steps": 3, "footing.settlement": 0.3})
    run, curve = scene.run(out_dir=tmp_path / "out", progress=lambda line: None)
    assert run.failure is None and curve.check_failure is None
    assert np.allclose(curve.settlement, [0.0, 0.1, 0.2, 0.3], rtol=0, atol=1e-15)
    assert curve.agreement < 1e-9
    out = tmp_path / "out"
    for name in ("results.h5", "load_settlement.csv", "load_settlement.png", "deformed.png",
                 "run.json", "report.md", "footing.xdmf"):  # fmt: skip
        assert (out / name).is_file(), name
    rows = (out / "load_settlement.csv").read_text().splitlines()
    assert len(rows) == 5 and rows[-1].split(",")[1] == repr(0.3)
    assert json.loads((out / "run.json").read_text())["footing"]["agreement"] < 1e-9


def test_bad_footing_scene_values_are_one_line(tmp_path):
    from workflows.scenes.footing.scene import load_scene

    for overrides, words in (
        ({"footing.control": "both"}, "footing.control"),
        ({"footing.width": 20.0}, "footing.width"),
        ({"mesh.grading": 0.5}, "mesh.grading"),
        ({"mesh.file": str(tmp_path / "none.msh")}, "mesh.file"),
    ):
        with pytest.raises(InputError, match=words) as info:
            load_scene(None, overrides)
        assert "\n" not in str(info.value)


def test_footing_scene_on_a_gmsh_mesh_is_the_same_run(tmp_path):
    """The built-in ground written as a gmsh file and read back as mesh.file gives the
    same load-settlement curve (same nodes, cells and sets)."""
    from coupler.macro.gmsh import write_gmsh
    from workflows.scenes.footing import load_scene

    small = {f"mesh.{k}": v for k, v in SMALL.items()}
    base = {**small, "loading.steps": 2, "footing.settlement": 0.2, "footing.check": False}
    write_gmsh(load_scene(None, base).mesh(), tmp_path / "ground.msh")
    quiet = {"progress": lambda line: None}
    _, a = load_scene(None, base).run(**quiet)
    run, b = load_scene(None, {**base, "mesh.file": str(tmp_path / "ground.msh")}).run(**quiet)
    assert run.failure is None and len(run.steps) == 2
    assert np.array_equal(a.force, b.force) and np.array_equal(a.motion, b.motion)


def test_cli_run_returns_timings_and_a_one_line_failure(tmp_path):
    """The scene's command-line run: a run that stops is (timings, reason), its converged
    steps written; --restart and MPI are refused."""
    from workflows.scenes.footing import cli_run, load_scene

    small = {f"mesh.{k}": v for k, v in SMALL.items()}
    scene = load_scene(None, {**small, "loading.steps": 1, "footing.settlement": 0.1,
                              "solver.max_cuts": 0, "solver.max_iterations": 2})  # fmt: skip
    timings, failure = cli_run(scene, out_dir=tmp_path / "out", progress=lambda line: None)
    assert failure is not None and "\n" not in failure and timings["total"] > 0
    with pytest.raises(InputError, match="checkpoint"):
        cli_run(scene, restart=object())


def test_twoscale_run_footing_that_stops_is_exit_1_with_its_steps_written(tmp_path, capsys):
    from workflows.cli import main

    small = [f"--set=mesh.{k}={v}" for k, v in SMALL.items()]
    out = tmp_path / "out"
    args = ["run", "footing", "--out", str(out), *small, "--set=loading.steps=4",
            "--set=footing.settlement=2.0", "--set=solver.max_cuts=2",
            "--set=footing.check=false"]  # fmt: skip
    # 0.5 m = B/4 per step on 40 elements: 0.5 m and 1.0 m converge, 1.5 m does not
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "twoscale: failed:" in err
    assert (out / "load_settlement.csv").is_file() and "FAILED" in (out / "report.md").read_text()


FIRST_STEP_FAILS = {
    "loading.steps": 1, "mesh.rows": 3, "mesh.side_columns": 2, "mesh.footing_columns": 2,
    "footing.control": "force", "footing.force": 3e7, "footing.check": False,
}  # fmt: skip
"""Past the bearing capacity (about 0.72 of 3e7 N/m) in one step: the first step fails."""


@pytest.mark.parametrize(
    "extra, start",
    [
        ([], False),  # a cut sub-increment converged: that is the limit state
        (["--limit-load", "1e-3"], False),  # the search's converged end
        (["--set=solver.max_cuts=0"], True),  # nothing converged: the reference state
        (["--gmsh"], False),  # the same ground from a gmsh file
    ],
)
def test_a_failed_first_step_is_written_with_its_limit_state(tmp_path, capsys, extra, start):
    """The first load step fails: every file is written, with the limit state as step 0
    and, with --limit-load, the bracket (it was an IndexError in the footing's writer and
    nothing written)."""
    import json

    from coupler.macro.gmsh import write_gmsh
    from workflows.cli import main
    from workflows.output.results import read_results
    from workflows.scenes.footing import load_scene

    sets = [f"--set={k}={json.dumps(v)}" for k, v in FIRST_STEP_FAILS.items()]
    if extra == ["--gmsh"]:
        write_gmsh(load_scene(None, FIRST_STEP_FAILS).mesh(), tmp_path / "ground.msh")
        extra = [f"--set=mesh.file={json.dumps(str(tmp_path / 'ground.msh'))}"]
    out = tmp_path / "out"
    assert main(["run", "footing", "--out", str(out), *sets, *extra]) == 1
    assert "twoscale: failed:" in capsys.readouterr().err
    names = {"results.h5", "run.json", "report.md", "footing.xdmf", "deformed.png",
             "load_settlement.csv", "load_settlement.png"}  # fmt: skip
    assert names <= {p.name for p in out.iterdir()}
    run = read_results(out / "results.h5")
    failure = json.loads((out / "run.json").read_text())["failure"]
    assert [s.limit_state for s in run.steps] == [True] and failure["limit_state_step"] == 0
    assert failure.get("limit_state_start", False) is start
    load = run.steps[0].load[LOAD]
    assert load == failure["last_converged"][LOAD] and (load == 0.0) is start
    if "--limit-load" in extra:
        bracket = failure["limit_search"]
        assert bracket["converged"][LOAD] == load < bracket["failed"][LOAD] < 0.72
    assert "limit state" in (out / "report.md").read_text()
