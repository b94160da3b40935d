"""Limit-load search by bisection of the load factor (issue 12 item 6;
coupler/macro/limit_load.py, docs/relaxed.md "On the slope", docs/scenes.md).

Most runs are the affine footing overload of tests/test_macro_overload.py (17 elements,
70-disc example RVE, 10x the paper's footing force in 2 steps: step 1 at half of it
converges, step 2 fails), which is fast and deterministic.
"""

from __future__ import annotations

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest
from macro_small import SMALL_MESH_TOML
from results_compare import differences, numeric_datasets
from test_macro_overload import OVERLOAD_SCENE

from coupler.errors import ConvergenceError
from coupler.macro import limit_load
from coupler.macro.limit_load import LimitLoadBracketed, bisect_limit, trials_needed
from coupler.macro.newton import IncrementResult, LoadNotReached, NewtonSettings
from coupler.macro.schedule import LoadState
from workflows.cli import main
from workflows.output.results import read_results
from workflows.scenes.slope.run import run_slope
from workflows.scenes.slope.scene import load_scene

TOL = 1e-4


def _cli(tmp_path, capsys, *extra, text=OVERLOAD_SCENE, name="out"):
    scene = tmp_path / f"{name}.toml"
    scene.write_text(text)
    out = tmp_path / name
    code = main(["slope", "--scene", str(scene), "--out", str(out), *extra])
    return code, out, capsys.readouterr()


@pytest.fixture(scope="module")
def overload(tmp_path_factory):
    """The overload with ``--limit-load 1e-4`` and without it (same folder layout)."""
    tmp = tmp_path_factory.mktemp("limit")
    runs = {}
    for name, extra in (("searched", ["--limit-load", str(TOL)]), ("plain", [])):
        scene = tmp / f"{name}.toml"
        scene.write_text(OVERLOAD_SCENE)
        out = tmp / name
        code = main(["slope", "--scene", str(scene), "--out", str(out), *extra])
        runs[name] = (code, out)
    return runs


# -- the algorithm, on a law with a known limit ---------------------------------------------


class _Engine:
    def __init__(self):
        self.calls = []

    def commit(self):
        self.calls.append("commit")

    def discard(self):
        self.calls.append("discard")


def test_bisection_narrows_to_the_tolerance_and_starts_each_trial_from_the_last_converged(
    monkeypatch,
):
    """A stand-in solve that converges up to footing 0.3141592: the bracket holds it, is no
    wider than the tolerance, takes ceil(log2(w / tol)) trials, and every trial starts from
    the state of the largest converged load so far."""
    true_limit, starts = 0.3141592, []

    def solve(system, state, goal, settings):
        assert settings.max_cuts == 0  # one Newton attempt per trial
        starts.append(state)
        if goal["footing"] > true_limit:
            system.engine.discard()
            raise LoadNotReached(goal, state.load, 0, "no equilibrium", None, ["footing"], goal)
        system.engine.commit()
        return IncrementResult(_State(goal), [1.0, 1e-22])

    monkeypatch.setattr(limit_load, "solve_increment", solve)
    system = type("S", (), {"engine": _Engine()})()
    start = _State(LoadState(gravity=1.0, footing=0.25))
    exc = LoadNotReached(
        LoadState(gravity=1.0, footing=0.5), start.load, 3, "cut", None, ["footing"],
        LoadState(gravity=1.0, footing=0.375),
    )  # fmt: skip
    lines = []
    out = bisect_limit(system, start, exc, NewtonSettings(), 1e-5, lines.append)
    a, b = out.reached["footing"], out.failed["footing"]
    assert a <= true_limit < b and b - a <= 1e-5
    assert out.reached["gravity"] == 1.0 and out.failed["gravity"] == 1.0
    trials = out.search["trials"]
    assert len(trials) == trials_needed(0.125, 1e-5) == 14 and len(lines) == 14
    last_ok = start
    for trial, begun in zip(trials, starts, strict=True):
        assert begun.load == last_ok.load  # from the committed state at the lower end
        if trial["converged"]:
            last_ok = _State(LoadState(trial["load"]))
    assert out.limit.state.load == out.reached and out.cuts == 3
    verdicts = ["commit" if t["converged"] else "discard" for t in trials]
    assert system.engine.calls == verdicts
    assert out.search["converged"] == out.reached.as_dict()
    assert out.search["width"] == pytest.approx(b - a, abs=0.0)
    assert "0.3141" in str(out) and "limit-load search by bisection (14 trials)" in str(out)


class _State:
    def __init__(self, load):
        self.load = load


def test_a_bracket_already_within_the_tolerance_makes_no_trial():
    exc = LoadNotReached(
        LoadState(footing=1.0), LoadState(footing=0.5), 8, "cut", None, ["footing"],
        LoadState(footing=0.5 + 2**-9),
    )  # fmt: skip
    out = bisect_limit(None, _State(exc.reached), exc, NewtonSettings(), 1e-2)
    assert isinstance(out, LimitLoadBracketed) and out.search["trials"] == []
    assert out.reached == exc.reached and out.failed == exc.failed and out.limit is None


# -- the slope: the affine footing overload -------------------------------------------------


def test_the_overload_search_reports_the_bracket_everywhere(overload):
    code, out = overload["searched"]
    assert code == 1
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "FAILED"
    f = info["failure"]
    s = f["limit_search"]
    a, b = s["converged"]["footing"], s["failed"]["footing"]
    assert 0.5 < a < b <= 0.5 + 0.5 / 2**8 and b - a <= TOL and s["tolerance"] == TOL
    assert s["moving"] == ["footing"] and s["width"] == b - a
    assert f["last_converged"] == s["converged"] and f["step"] == 2 and f["cuts"] == 8
    report = (out / "report.md").read_text()
    assert "**Status: FAILED** at load step 2 of 2" in report
    assert f"footing load factor in [{a:.8g}, {b:.8g}]" in report
    assert f"a footing force of {a * -4e8:.6g} to {b * -4e8:.6g} N/m" in report
    assert report.count("| converged (") == sum(t["converged"] for t in s["trials"])
    run = read_results(out / "results.h5")
    assert run.failure == f
    assert [st.limit_state for st in run.steps] == [False, False, True]
    assert run.steps[-1].load_factor == a and run.steps[-1].energy_norm[-1] <= 1e-10


def test_the_converged_steps_are_those_of_the_run_without_search(overload):
    (code_s, searched), (code_p, plain) = overload["searched"], overload["plain"]
    assert code_s == code_p == 1
    rs, rp = read_results(searched / "results.h5"), read_results(plain / "results.h5")
    assert "limit_search" not in rp.failure and len(rp.steps) == 2
    for a, b in zip(rs.steps[:2], rp.steps, strict=True):
        assert np.array_equal(a.displacement, b.displacement) and np.array_equal(a.P, b.P)
        assert a.energy_norm == b.energy_norm
    same = ("step", "last_step", "stage", "target", "moving", "cuts")
    assert {k: rs.failure[k] for k in same} == {k: rp.failure[k] for k in same}
    assert rp.failure["last_converged"]["footing"] == 0.5  # the search went beyond it
    assert rs.failure["last_converged"]["footing"] > 0.5


def test_restart_of_a_failed_run_with_the_search_equals_a_searched_run_bitwise(
    overload, tmp_path, capsys
):
    """``--restart --limit-load`` on the folder of a run that failed without the search
    resumes after its last converged step (the tolerance may differ from the checkpoint's:
    it acts on the failed step alone) and writes what a searched run writes."""
    import shutil

    (_, searched), (_, plain) = overload["searched"], overload["plain"]
    out = tmp_path / "plain"
    shutil.copytree(plain, out)
    scene = searched.with_suffix(".toml")  # the searched run's scene source
    code = main(
        ["slope", "--scene", str(scene), "--out", str(out), "--restart", "--limit-load", str(TOL)]
    )
    std = capsys.readouterr()
    assert code == 1 and "resuming at step 2" in std.out and "limit-load search" in std.err
    assert differences(searched / "results.h5", out / "results.h5") == []
    other = ["slope", "--scene", str(scene), "--out", str(out), "--restart", "--steps", "3"]
    assert main(other) == 2  # any other scene change is still refused
    assert "was written by a different run" in capsys.readouterr().err


def _force_scene(factor: float, max_cuts: int = 12) -> str:
    text = OVERLOAD_SCENE.replace("force = -4.0e8", f"force = {-4.0e8 * factor!r}")
    return text.replace('engine = "native"', f'engine = "native"\nmax_cuts = {max_cuts}')


@pytest.mark.slow
def test_the_bracket_contains_the_limit_load(overload, tmp_path):
    """Full load at the bracket's lower end (force a F in 2 steps: another path) converges;
    full load at its upper end fails even with 12 cuts, its last converged load at or
    below a F.  (The affine law is path-independent: the limit is that of the load.)"""
    _, out = overload["searched"]
    s = json.loads((out / "run.json").read_text())["failure"]["limit_search"]
    a, b = s["converged"]["footing"], s["failed"]["footing"]
    scene = tmp_path / "a.toml"
    scene.write_text(_force_scene(a))
    assert run_slope(load_scene(scene), progress=lambda line: None).failure is None
    scene.write_text(_force_scene(b))
    with pytest.raises(ConvergenceError) as exc:
        run_slope(load_scene(scene), progress=lambda line: None)
    assert exc.value.reached["footing"] * b <= a * (1 + 1e-9)


@pytest.mark.slow
def test_without_cuts_the_search_finds_the_same_limit(overload, tmp_path, capsys):
    """max_cuts = 0: the failed step's whole increment [0.5, 1] is bisected; the bracket
    overlaps the one found after 8 cuts (the same limit)."""
    _, out = overload["searched"]
    s1 = json.loads((out / "run.json").read_text())["failure"]["limit_search"]
    text = OVERLOAD_SCENE.replace('engine = "native"', 'engine = "native"\nmax_cuts = 0')
    code, out2, std = _cli(tmp_path, capsys, "--limit-load", str(TOL), text=text)
    assert code == 1 and std.err.count("\n") == 1 and "limit-load search" in std.err
    s2 = json.loads((out2 / "run.json").read_text())["failure"]["limit_search"]
    assert len(s2["trials"]) == trials_needed(0.5, TOL) == 13 and s2["width"] <= TOL
    lo, hi = (
        max(s1["converged"]["footing"], s2["converged"]["footing"]),
        min(s1["failed"]["footing"], s2["failed"]["footing"]),
    )
    assert lo < hi


def test_cli_prints_the_bracket_and_exits_1(overload, tmp_path, capsys):
    text = OVERLOAD_SCENE.replace(
        'engine = "native"', 'engine = "native"\nlimit_load_tolerance = 1e-3'
    )
    code, out, std = _cli(tmp_path, capsys, text=text)
    assert code == 1 and std.err.startswith("twoscale: failed: ") and std.err.count("\n") == 1
    assert "limit-load search by bisection" in std.err and "(converged) and footing" in std.err
    assert sum(line.startswith("limit search: footing") for line in std.out.splitlines()) >= 1
    s = json.loads((out / "run.json").read_text())["failure"]["limit_search"]
    assert s["tolerance"] == 1e-3 and s["width"] <= 1e-3


# -- options ------------------------------------------------------------------------------


@pytest.mark.parametrize("value", ["0", "-1e-3", "1", "2", "1e-13", "abc", "nan", "inf"])
def test_bad_limit_load_option_is_one_line_exit_2(tmp_path, capsys, value):
    scene = tmp_path / "s.toml"
    scene.write_text(OVERLOAD_SCENE)
    for cmd in (["slope", "--scene", str(scene)], ["run", str(scene)]):
        with pytest.raises(SystemExit) as exc:
            main([*cmd, f"--limit-load={value}"])
        err = capsys.readouterr().err
        assert exc.value.code == 2 and err.count("\n") == 1 and "--limit-load" in err


@pytest.mark.parametrize("value", ["-1e-3", "1.0", "1e-20", '"a"', "true"])
def test_bad_limit_load_scene_key_is_one_line_exit_2(tmp_path, capsys, value):
    text = OVERLOAD_SCENE.replace(
        'engine = "native"', f'engine = "native"\nlimit_load_tolerance = {value}'
    )
    code, out, std = _cli(tmp_path, capsys, text=text)
    assert code == 2 and std.err.count("\n") == 1
    assert "solver.limit_load_tolerance" in std.err and not out.exists()


def test_the_key_is_off_unless_given_and_zero_is_off(tmp_path):
    scene = tmp_path / "s.toml"
    scene.write_text(OVERLOAD_SCENE)
    plain = load_scene(scene)
    assert "limit_load_tolerance" not in plain.data["solver"]  # runs without it: unchanged
    assert plain.settings.limit_load_tolerance is None
    off = load_scene(scene, {"solver.limit_load_tolerance": 0})
    assert off.settings.limit_load_tolerance is None
    on = load_scene(scene, {"solver.limit_load_tolerance": 1e-3})
    assert on.settings.limit_load_tolerance == 1e-3


def test_twoscale_run_sets_the_scene_key_and_refuses_scene_types_without_it():
    from coupler.errors import InputError
    from workflows.cli import build_parser
    from workflows.cli.cmd_run import scene_overrides
    from workflows.scenes import registry as scenes

    for name in ("slope", "footing", "biaxial"):
        args = build_parser().parse_args(["run", name, "--limit-load", "1e-3"])
        kind, path = scenes.resolve(name)
        scene = scenes.load(kind, path, scene_overrides(args, kind))
        assert scene.settings.limit_load_tolerance == 1e-3
        assert scenes.load(kind, path).settings.limit_load_tolerance is None
    bare = scenes.SceneType("bare", "x", "x:y", "x:y", "x:y")  # a type without the key
    with pytest.raises(InputError, match="bare scene has no limit-load search"):
        scene_overrides(args, bare)


FOOTING = ["--set", "footing.control=force", "--set", "footing.force=3e7"]
FOOTING += ["--set", "loading.steps=2", "--set", "mesh.rows=3"]
FOOTING += ["--set", "mesh.side_columns=2", "--set", "mesh.footing_columns=2"]


def test_footing_bearing_capacity_bracket_holds_the_limit(tmp_path, capsys):
    """``twoscale run footing`` under force control past its bearing capacity with
    ``--limit-load 1e-3``: exit 1 with the bracket; the same scene with the force at the
    bracket's lower end converges, at its upper end it fails even with 12 cuts."""
    out = tmp_path / "out"
    code = main(["run", "footing", *FOOTING, "--limit-load", "1e-3", "--out", str(out)])
    std = capsys.readouterr()
    assert code == 1 and "limit-load search by bisection" in std.err
    f = json.loads((out / "run.json").read_text())["failure"]
    s = f["limit_search"]
    a, b = s["converged"]["load"], s["failed"]["load"]
    assert 0.0 < a < b < 1.0 and b - a <= 1e-3 and f["last_converged"]["load"] == a
    report = (out / "report.md").read_text()
    assert "**Status: FAILED**" in report and f"load factor load in [{a:.8g}, {b:.8g}]" in report
    for factor, converges in ((a, True), (b, False)):
        force = ["--set", f"footing.force={3e7 * factor!r}", "--set", "solver.max_cuts=12"]
        assert main(["run", "footing", *FOOTING, *force]) == (0 if converges else 1)
    capsys.readouterr()


# -- MPI -------------------------------------------------------------------------------------


@pytest.mark.mpi
def test_the_search_on_two_ranks_equals_serial_bitwise(overload, tmp_path):
    from workflows.benchsuite.mpi import mpiexec

    _, serial = overload["searched"]
    launcher = mpiexec()
    if launcher is None:
        pytest.fail("no mpiexec: the mpich wheel (a dependency) installs one beside python")
    scene = serial.with_suffix(".toml")  # the same scene source as the serial run's
    out = tmp_path / "out"
    cmd = [launcher, "-n", "2", sys.executable, "-m", "workflows.cli", "slope"]
    cmd += ["--scene", str(scene), "--out", str(out), "--limit-load", str(TOL)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert res.returncode == 1, res.stderr
    assert res.stderr.count("twoscale: failed:") == 1 and "limit-load search" in res.stderr
    assert differences(serial / "results.h5", out / "results.h5") == []
    assert numeric_datasets(out / "results.h5") > 30


# -- relaxed RVEs: trials from the committed state, failed trials leave no trace -----------


def _relaxed_dead_load():
    """The small slope on relaxed 70-disc RVEs under 10 % of its weight, with three Newton
    iterations per attempt at a tolerance of 1e-12 (as the dead-load failure of
    tests/test_relaxed_slope.py): the dead load fails after 3 cuts in seconds."""
    from macro_small import RHO, G, small_mesh

    from coupler.micro import make_engine
    from coupler.rve import example_rve_path, load_rve
    from workflows.scenes.slope.problem import slope_system

    eng = make_engine("native", load_rve(example_rve_path(), kn=2.8e7), kinematics="relaxed")
    system = slope_system(small_mesh(), eng, rho=RHO, gravity=0.1 * G, force=-4.0e5)
    start = system.evaluate(np.zeros(system.n_unknowns), LoadState(gravity=0.0, footing=0.0))
    return system, eng, start


@pytest.mark.slow
def test_relaxed_search_equals_a_replay_of_its_converged_trials_bitwise():
    """The limit state of a relaxed search is the converged trials' path replayed on a fresh
    engine without the failed trials: each trial started from the committed state, and a
    failed one was discarded (no trace in the states)."""
    from coupler.macro.newton import solve_increment

    settings = NewtonSettings(tolerance=1e-12, max_iterations=3, max_cuts=3)
    target = LoadState(gravity=1.0, footing=0.0)
    system, eng, start = _relaxed_dead_load()
    with pytest.raises(LoadNotReached) as caught:
        solve_increment(system, start, target, settings)
    exc = caught.value
    width = exc.failed["gravity"] - exc.reached["gravity"]
    out = bisect_limit(system, start, exc, settings, width / 16)
    trials = out.search["trials"]
    assert len(trials) == 4 and out.failed["gravity"] - out.reached["gravity"] <= width / 16
    assert exc.reached["gravity"] <= out.reached["gravity"] < out.failed["gravity"]
    assert any(t["converged"] for t in trials) and not all(t["converged"] for t in trials)

    system2, eng2, start2 = _relaxed_dead_load()  # the replay: the same cuts, then the trials
    with pytest.raises(LoadNotReached) as again:
        solve_increment(system2, start2, target, settings)
    state = again.value.limit.state if again.value.limit is not None else start2
    one_try = NewtonSettings(tolerance=1e-12, max_iterations=3, max_cuts=0)
    for t in trials:
        if t["converged"]:
            state = solve_increment(system2, state, LoadState(t["load"]), one_try).state
    assert state.load == out.reached
    assert state.z.tobytes() == out.limit.state.z.tobytes()
    assert state.response.P.tobytes() == out.limit.state.response.P.tobytes()
    M = state.response.F.shape[0] * 4
    for m in (0, M // 2, M - 1):
        a, b = eng.store.committed(m), eng2.store.committed(m)
        assert a["fluctuation"].tobytes() == b["fluctuation"].tobytes()


@pytest.mark.parametrize("scene", ["footing", "biaxial"])
@pytest.mark.parametrize("value", ["-1e-3", "1.5", '"a"'])
def test_bad_limit_load_key_of_other_scenes_is_one_line_exit_2(capsys, scene, value):
    assert main(["run", scene, "--set", f"solver.limit_load_tolerance={value}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "solver.limit_load_tolerance" in err


RELAXED_DEAD_LOAD = (
    SMALL_MESH_TOML
    + """
[material]
rve = "example"
gravity = 0.981
[loading]
footing_steps = 1
[solver]
engine = "native"
max_cuts = 3
max_iterations = 3
tolerance = 1e-12
limit_load_tolerance = 5e-3
[engine]
kinematics = "relaxed"
[crosscheck]
sample = 0
"""
)


@pytest.fixture(scope="module")
def relaxed_searched(tmp_path_factory):
    """The relaxed dead load of the replay test as a scene, failing in step 0, searched
    serially by the native engine into a folder: (scene file, folder, the error)."""
    tmp = tmp_path_factory.mktemp("relaxed")
    scene = tmp / "relaxed.toml"
    scene.write_text(RELAXED_DEAD_LOAD)
    with pytest.raises(LimitLoadBracketed) as exc:
        run_slope(load_scene(scene), out_dir=tmp / "serial", progress=lambda line: None)
    return scene, tmp / "serial", exc.value


@pytest.mark.mpi
@pytest.mark.slow
def test_relaxed_search_on_two_ranks_equals_serial_bitwise(relaxed_searched, tmp_path):
    """The relaxed search on 2 ranks (each rank keeps the states of its Gauss points:
    commit and discard per rank) writes the serial run's results.h5 bitwise."""
    from workflows.benchsuite.mpi import mpiexec

    scene, serial, exc = relaxed_searched
    s = exc.search
    assert s["trials"] and s["width"] <= 5e-3 and exc.target["gravity"] == 1.0
    launcher = mpiexec()
    if launcher is None:
        pytest.fail("no mpiexec: the mpich wheel (a dependency) installs one beside python")
    out = tmp_path / "out"
    cmd = [launcher, "-n", "2", sys.executable, "-m", "workflows.cli", "slope"]
    cmd += ["--scene", str(scene), "--out", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert res.returncode == 1, res.stderr
    assert "2 MPI ranks" in res.stdout and "limit-load search" in res.stderr
    assert differences(serial / "results.h5", out / "results.h5") == []
    with h5py.File(out / "results.h5", "r") as f:
        assert f["steps/000"].attrs["limit_state"] and "micro_state" in f["steps/000"]


@pytest.mark.lammps
@pytest.mark.slow
def test_lammps_relaxed_search_brackets_the_same_loads_as_native(relaxed_searched):
    """``--engine lammps --kinematics relaxed``: the same minima as native (to round-off), so
    every trial has the same verdict and the bracket is the same loads, exactly."""
    scene, _, native = relaxed_searched
    with pytest.raises(LimitLoadBracketed) as exc:
        run_slope(load_scene(scene, {"solver.engine": "lammps"}), progress=lambda line: None)
    a, b = exc.value.search, native.search
    assert any(t["converged"] for t in a["trials"]) and a["width"] <= 5e-3
    assert (a["converged"], a["failed"], a["trials"]) == (b["converged"], b["failed"], b["trials"])
