"""The RVE study workflow, the job-array task runner and the merge (small sets, fast)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest

from coupler.errors import InputError
from coupler.micro import make_engine
from coupler.rve import load_rve, save_rve
from coupler.units import datasets_without_units
from rve_gen.jammed import jammed_packing
from workflows.cli import main
from workflows.studies import study, tasks
from workflows.studies.tasks import Task, TaskResult

SIZES = (24, 32)
PER_SET = 2
INCREMENTS = 6


@pytest.fixture(scope="module")
def sets_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("sets")
    for n in SIZES:
        for k in range(PER_SET):
            save_rve(jammed_packing(n, seed=k, kn=2.8e7), d / f"n{n}_{k}.h5")
    return d


def _prepared(tmp_path, sets_dir, engine="native") -> tuple[Path, list[Task]]:
    out = tmp_path / "study"
    return out, study.prepare(out, sets_dir, engine=engine, increments=INCREMENTS)


def _count_calls(task: Task, calls: list) -> TaskResult:
    calls.append(task.key)
    return TaskResult({"x": np.arange(3.0)}, {"note": "test"}, {"x": "1"})


# ------------------------------------------------------------ load paths


def test_load_paths_span_the_documented_range():
    for name, end in (("compression_11", 0.8), ("compression_22", 0.8)):
        x, F = study.LOAD_CASES[name].path(10)
        i = study.LOAD_CASES[name].component[0]
        assert x[0] == 1.0 and x[-1] == pytest.approx(end) and len(x) == 11
        expected = np.eye(2)
        expected[i, i] = end
        np.testing.assert_allclose(F[-1], expected)
    for name, (i, J) in (("shear_12", (0, 1)), ("shear_21", (1, 0))):
        x, F = study.LOAD_CASES[name].path(10)
        expected = np.eye(2)
        expected[i, J] = 0.2
        np.testing.assert_allclose(F[-1], expected)
        np.testing.assert_allclose(np.linalg.det(F), 1.0)  # simple shear is isochoric


def test_stress_curves_reproduce_engine_values_at_the_same_F(tmp_path, sets_dir):
    out, task_list = _prepared(tmp_path, sets_dir)
    assert len(task_list) == len(SIZES) * PER_SET * len(study.LOAD_CASES)
    picks = [k for k, t in enumerate(task_list) if t.params["index"] == 1]
    study.run_tasks(out, picks)
    for k in picks:
        t = task_list[k]
        a = tasks.read_result_h5(tasks.result_path(out, t)).arrays
        rve = load_rve(t.params["rve"])
        with make_engine("native", rve) as eng:
            for F, P, sig in zip(a["F"], a["first_piola"], a["cauchy"], strict=True):
                P_ref = eng.evaluate(F, tangent=False).first_piola[0]  # one F at a time
                np.testing.assert_allclose(P, P_ref, rtol=1e-12, atol=1e-9)
                sig_ref = P_ref @ F.T / np.linalg.det(F)  # docs/theory.md (11)
                np.testing.assert_allclose(sig, sig_ref, rtol=1e-12, atol=1e-9)
        assert np.all(a["cauchy"][-1][[0, 1], [0, 1]] < 0.0)  # compressed or sheared: sigma < 0


@pytest.mark.lammps
def test_stress_curves_with_lammps_match_native(tmp_path, sets_dir):
    pytest.importorskip("coupler.micro.affine.lammps", exc_type=ImportError)
    out, task_list = _prepared(tmp_path, sets_dir, engine="lammps")
    picks = [0, 3]
    study.run_tasks(out, picks)
    for k in picks:
        t = task_list[k]
        a = tasks.read_result_h5(tasks.result_path(out, t)).arrays
        with make_engine("native", load_rve(t.params["rve"])) as eng:
            P_ref = eng.evaluate(a["F"], tangent=False).first_piola
        np.testing.assert_allclose(a["first_piola"], P_ref, rtol=1e-9, atol=1e-6)


# ------------------------------------------------------------ the runner


def test_rerun_of_finished_task_does_nothing_and_leaves_file_untouched(tmp_path):
    task = Task("t0", {"a": 1})
    calls: list = []
    first = tasks.run_task(tmp_path, task, lambda t: _count_calls(t, calls))
    path = tasks.result_path(tmp_path, task)
    before = (path.read_bytes(), path.stat().st_mtime_ns)
    second = tasks.run_task(tmp_path, task, lambda t: _count_calls(t, calls))
    assert (first.status, second.status) == ("done", "skipped")
    assert calls == ["t0"]
    assert (path.read_bytes(), path.stat().st_mtime_ns) == before
    info = json.loads(path.with_suffix(".run.json").read_text())
    assert {"git_commit", "argv", "date", "host", "versions"} <= set(info["provenance"])


def test_failed_write_leaves_no_file(tmp_path, monkeypatch):
    task = Task("t1")

    def half_write(tmp, result):
        with h5py.File(tmp, "w") as f:
            f.create_dataset("x", data=np.arange(3.0))
        raise KeyboardInterrupt  # interrupted half-way

    monkeypatch.setattr(tasks, "write_result_h5", half_write)
    with pytest.raises(KeyboardInterrupt):
        tasks.run_task(tmp_path, task, lambda t: _count_calls(t, []))
    folder = tasks.result_path(tmp_path, task).parent
    assert list(folder.iterdir()) == []  # no result, no temporary left


def test_killed_process_leaves_no_result_and_the_task_reruns(tmp_path):
    """SIGKILL in the middle of writing the result file: no result appears."""
    script = textwrap.dedent(f"""
        import os, signal, h5py, numpy as np
        from workflows.studies import tasks
        def dying_write(tmp, result):
            with h5py.File(tmp, "w") as f:
                f.create_dataset("x", data=np.arange(3.0))
                f.flush()
                os.kill(os.getpid(), signal.SIGKILL)
        tasks.write_result_h5 = dying_write
        tasks.run_task({str(tmp_path)!r}, tasks.Task("t2"),
                       lambda t: tasks.TaskResult({{"x": np.arange(3.0)}}, units={{"x": "1"}}))
    """)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True)
    assert r.returncode == -9
    task = Task("t2")
    assert not tasks.result_path(tmp_path, task).exists()
    assert tasks.split_finished(tmp_path, [task]) == ([], [task])
    assert tasks.run_task(tmp_path, task, lambda t: _count_calls(t, [])).status == "done"


def test_task_index_from_option_or_slurm_environment():
    assert tasks.task_index(3, 10, env={}) == 3
    assert tasks.task_index(None, 10, env={"SLURM_ARRAY_TASK_ID": "7"}) == 7
    assert tasks.task_index(2, 10, env={"SLURM_ARRAY_TASK_ID": "7"}) == 2  # --task wins
    assert tasks.task_index(None, 10, env={}) is None
    with pytest.raises(InputError, match="out of range"):
        tasks.task_index(None, 10, env={"SLURM_ARRAY_TASK_ID": "10"})
    with pytest.raises(InputError, match="not an integer"):
        tasks.task_index(None, 10, env={"SLURM_ARRAY_TASK_ID": "x"})


def test_prepared_study_refuses_other_parameters(tmp_path, sets_dir):
    out, _ = _prepared(tmp_path, sets_dir)
    with pytest.raises(InputError, match="increments"):
        study.prepare(out, sets_dir, increments=INCREMENTS + 1)


# ------------------------------------------------------------ the merge


def test_merge_names_missing_task_and_plots_the_rest(tmp_path, sets_dir, capsys):
    out, task_list = _prepared(tmp_path, sets_dir)
    gone = next(
        k
        for k, t in enumerate(task_list)
        if t.params["size"] == SIZES[0] and t.params["case"] == "shear_12"
    )
    study.run_tasks(out, [k for k in range(len(task_list)) if k != gone])
    report = study.merge(out)
    assert [t.key for t in report.missing] == [task_list[gone].key]
    assert task_list[gone].key in capsys.readouterr().err
    assert (out / "missing_tasks.txt").read_text().split() == [str(gone), task_list[gone].key]
    for name in ("fig4_compression.png", "fig5_shear.png", "study.h5", "study.csv", "run.json"):
        assert (out / name).stat().st_size > 0
    curves = {(c.case, c.size): c for c in report.curves}
    assert len(curves) == len(SIZES) * len(study.LOAD_CASES)
    assert len(curves["shear_12", SIZES[0]].members) == PER_SET - 1
    c = curves["compression_11", SIZES[1]]
    sig = [
        tasks.read_result_h5(tasks.result_path(out, Task(k))).arrays["cauchy"] for k in c.members
    ]
    np.testing.assert_allclose(c.mean, np.mean(sig, axis=0))
    np.testing.assert_allclose(c.std, np.std(sig, axis=0, ddof=1))
    with h5py.File(out / "study.h5") as f:
        np.testing.assert_allclose(f[f"compression_11/n{SIZES[1]}/mean"][()], c.mean)
        assert task_list[gone].key in list(f.attrs["missing_tasks"].astype(str))
    written = sorted(out.rglob("*.h5")) + sorted(sets_dir.glob("*.h5"))  # + the RVEs read
    assert len(written) > len(task_list)  # the finished tasks, study.h5 and the RVEs
    assert {p.name: datasets_without_units(p) for p in written} == {p.name: [] for p in written}


# ------------------------------------------------------------ the CLI


def test_cli_serial_run_then_task_rerun_and_listing(tmp_path, sets_dir, capsys):
    out = tmp_path / "cli"
    args = ["rve", "study", "--out", str(out), "--sets", str(sets_dir), "--increments", "3"]
    assert main(args) == 0
    n = len(SIZES) * PER_SET * len(study.LOAD_CASES)
    assert len(list((out / "tasks").glob("*.h5"))) == n
    assert not (out / "missing_tasks.txt").exists()
    capsys.readouterr()
    assert main(["rve", "study", "--out", str(out), "--list-tasks"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == n and lines[0] == f"0 n{SIZES[0]}_0__compression_11"
    assert main(["rve", "study", "--out", str(out), "--task", "1"]) == 0
    assert "finished already" in capsys.readouterr().err
    assert main(["rve", "study", "--out", str(out), "--task", str(n)]) == 2
    assert "out of range" in capsys.readouterr().err


def test_cli_array_task_without_prepared_study_is_a_one_line_error(tmp_path, capsys):
    env = {**os.environ, "SLURM_ARRAY_TASK_ID": "0"}
    r = subprocess.run(
        [sys.executable, "-m", "workflows.cli", "rve", "study", "--out", str(tmp_path / "none")],
        capture_output=True,
        text=True,
        env=env,
    )
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "--prepare" in r.stderr


# ------------------------------------------------------------ the trade


def test_tradeoff_spreads_timings_and_fd_tangent(tmp_path, sets_dir, monkeypatch):
    from workflows.studies import tradeoff
    from workflows.studies.tradeoff_report import spread

    monkeypatch.setattr(tradeoff, "TIME_BUDGET_S", 0.0)  # minimum repeats: fast
    monkeypatch.setattr(  # the fixture's RVEs instead of generating afresh
        tradeoff,
        "generate",
        lambda n, seed, g: (load_rve(sets_dir / f"n{n}_{seed % 1000}.h5"), 0.5),
    )
    monkeypatch.setattr(tradeoff, "lammps_available", lambda: False)
    rows = tradeoff.run_tradeoff(tmp_path, sizes=(24, 32), seeds=2, generator="jammed")
    assert [r["size"] for r in rows] == [24, 32]
    results = [tasks.read_result_h5(p) for p in sorted((tmp_path / "tasks").glob("*_n24_*.h5"))]
    s11 = [r.attrs["s11"] for r in results]
    assert rows[0]["spread_s11"] == pytest.approx(np.std(s11, ddof=1) / abs(np.mean(s11)))
    assert spread([1.0]) != spread([1.0])  # NaN for a single value
    for r in results:  # the stored values are the engine's at the fixed strain
        rve = load_rve(r.attrs["rve"])
        with make_engine("native", rve) as eng:
            res = eng.evaluate(tradeoff.F_COMPRESSION)
            assert r.attrs["A1212"] == pytest.approx(res.tangent[0, 0, 1, 0, 1], rel=1e-12)
        h = list(r.arrays["fd_steps"]).index(1e-6)
        assert r.arrays["fd_rel_error"][h] < 1e-6  # analytic tangent = FD of P
        assert r.attrs["native_tangent_s"] > 0 and r.attrs["generation_s"] > 0
    table = (tmp_path / "tradeoff.md").read_text()
    # the spread, bias (vs N = 32) and cost tables
    assert sum(line.startswith("| 24 | 2 |") for line in table.splitlines()) == 3
    for name in ("tradeoff.csv", "tradeoff.h5", "tradeoff.png", "run.json"):
        assert (tmp_path / name).stat().st_size > 0
    written = sorted(tmp_path.rglob("*.h5"))
    assert {p.name: datasets_without_units(p) for p in written} == {p.name: [] for p in written}
    with h5py.File(tmp_path / "tradeoff.h5") as f:
        group = f[next(iter(f))]
        assert group["tangent"].attrs["units"] == "Pa" and group["fd_steps"].attrs["units"] == "1"


def test_task_result_without_a_unit_is_refused(tmp_path):
    with pytest.raises(ValueError, match="without a unit: y"):
        tasks.write_result_h5(
            tmp_path / "r.h5", TaskResult({"x": [1.0], "y": [2.0]}, {}, {"x": "m"})
        )


def test_fd_tangent_is_exact_for_a_linear_response():
    from workflows.studies.tradeoff import fd_tangent

    class Linear:  # P = C : F with a fixed random C
        C = np.random.default_rng(1).standard_normal((2, 2, 2, 2))

        def evaluate(self, F, tangent=False):
            P = np.einsum("iJkL,mkL->miJ", self.C, F)
            return type("R", (), {"first_piola": P})

    A = fd_tangent(Linear(), np.eye(2), 1e-3)
    np.testing.assert_allclose(A, Linear.C, rtol=1e-9, atol=1e-12)


def test_sbatch_script_runs_the_array_element_it_is_given(tmp_path, sets_dir):
    out, task_list = _prepared(tmp_path, sets_dir)
    script = Path(__file__).parents[1] / "workflows" / "study.sbatch"
    bindir = str(Path(sys.executable).parent)
    env = {
        **os.environ,
        "OUT": str(out),
        "SLURM_ARRAY_TASK_ID": "5",
        "PATH": bindir + os.pathsep + os.environ.get("PATH", ""),
    }
    r = subprocess.run(["bash", str(script)], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    finished, _ = tasks.split_finished(out, task_list)
    assert finished == [task_list[5]]
    assert f"task 5/{len(task_list)}" in r.stderr


def test_cli_tradeoff_rejects_bad_sizes_and_seeds(tmp_path, capsys):
    base = ["rve", "study", "--out", str(tmp_path), "--tradeoff"]
    assert main([*base, "--sizes", "70,x"]) == 2
    assert main([*base, "--sizes", "0,70"]) == 2
    assert main([*base, "--seeds", "1"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 3 and all(line.startswith("twoscale: error:") for line in err)


@pytest.mark.parametrize(
    "flag, value", [("--sizes", "70,350"), ("--seeds", "3"), ("--generator", "jammed")]
)
def test_cli_tradeoff_options_without_tradeoff_are_an_error(
    tmp_path, sets_dir, capsys, flag, value
):
    argv = ["rve", "study", "--out", str(tmp_path / "s"), "--sets", str(sets_dir)]
    assert main([*argv, "--list-tasks", flag, value]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and flag in err and "--tradeoff" in err
    assert not (tmp_path / "s").exists()


@pytest.fixture
def sets_builds(monkeypatch) -> list:
    """Replace the paper's sets generator by a quick one; record where it builds."""
    import rve_gen.sets

    calls = []

    def build(d, progress=None):
        calls.append(Path(d))
        Path(d).mkdir(parents=True, exist_ok=True)
        save_rve(jammed_packing(SIZES[0], seed=0, kn=2.8e7), Path(d) / f"n{SIZES[0]}_0.h5")

    monkeypatch.setattr(rve_gen.sets, "build_paper_sets", build)
    return calls


def test_cli_explicit_sets_must_exist_and_is_never_built(tmp_path, capsys, sets_builds):
    out = tmp_path / "s"
    typo = tmp_path / "stes"
    assert main(["rve", "study", "--out", str(out), "--sets", str(typo), "--prepare"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--sets {typo}: no such folder" in err
    assert "omit --sets" in err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["rve", "study", "--out", str(out), "--sets", str(empty), "--prepare"]) == 2
    assert "no RVE files" in capsys.readouterr().err
    assert sets_builds == [] and not typo.exists() and not any(empty.iterdir())


def test_cli_prepare_builds_the_default_sets(tmp_path, capsys, sets_builds):
    out = tmp_path / "s"
    assert main(["rve", "study", "--out", str(out), "--prepare"]) == 0
    assert sets_builds == [out / "sets"]
    assert capsys.readouterr().out.strip() == str(len(study.LOAD_CASES))


def test_cli_print_sbatch_is_the_packaged_script(capsys):
    from importlib.resources import files

    assert main(["rve", "study", "--print-sbatch"]) == 0
    printed = capsys.readouterr().out
    assert printed == (Path(__file__).parents[1] / "workflows" / "study.sbatch").read_text()
    assert printed == files("workflows").joinpath("study.sbatch").read_text()
    assert printed.startswith("#!/bin/bash") and "exec twoscale rve study" in printed


def test_cli_print_sbatch_works_outside_the_source_tree(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "workflows.cli", "rve", "study", "--print-sbatch"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout == (Path(__file__).parents[1] / "workflows" / "study.sbatch").read_text()


def test_cli_list_tasks_on_a_fresh_out_builds_and_writes_nothing(tmp_path, capsys, sets_builds):
    out = tmp_path / "fresh"
    assert main(["rve", "study", "--out", str(out), "--list-tasks"]) == 0
    assert sets_builds == [] and not out.exists()
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert len(lines) == 3 * 5 * len(study.LOAD_CASES)  # the paper's sets x the cases
    assert lines[0] == "0 n70_0__compression_11" and "not prepared yet" in captured.err
    # the same list as --prepare then freezes, given the same RVE files
    assert main(["rve", "study", "--out", str(out), "--prepare"]) == 0
    capsys.readouterr()
    assert main(["rve", "study", "--out", str(out), "--list-tasks"]) == 0
    assert capsys.readouterr().out.splitlines()[0] == f"0 n{SIZES[0]}_0__compression_11"


def test_cli_list_tasks_of_existing_sets_writes_nothing(tmp_path, sets_dir, capsys):
    out = tmp_path / "fresh"
    assert main(["rve", "study", "--out", str(out), "--sets", str(sets_dir), "--list-tasks"]) == 0
    listed = capsys.readouterr().out.splitlines()
    assert not out.exists()
    frozen = study.prepare(out, sets_dir, increments=INCREMENTS)
    assert listed == [f"{k} {t.key}" for k, t in enumerate(frozen)]


@pytest.mark.parametrize("mode", [["--task", "0"], ["--merge"], ["--list-tasks"], ["--prepare"]])
def test_cli_refuses_an_engine_that_conflicts_with_the_prepared_study(
    tmp_path, sets_dir, capsys, mode
):
    out, task_list = _prepared(tmp_path, sets_dir)  # engine native
    assert main(["rve", "study", "--out", str(out), *mode, "--engine", "lammps"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--engine lammps conflicts" in err and "native" in err
    assert not list((out / "tasks").glob("*.h5"))  # nothing ran
    assert main(["rve", "study", "--out", str(out), *mode, "--increments", "7"]) == 2
    assert "--increments 7 conflicts" in capsys.readouterr().err


def test_cli_merge_with_missing_tasks_exits_1_and_names_them(tmp_path, sets_dir, capsys):
    out, task_list = _prepared(tmp_path, sets_dir)
    study.run_tasks(out, [0, 1])
    capsys.readouterr()
    assert main(["rve", "study", "--out", str(out), "--merge"]) == 1
    err = capsys.readouterr().err
    missing = [t.key for t in task_list[2:]]
    assert f"{len(missing)} task(s) missing" in err and all(k in err for k in missing)
    study.run_tasks(out)
    assert main(["rve", "study", "--out", str(out), "--merge"]) == 0


def test_tradeoff_panel_c_labels_are_neither_hidden_nor_cut():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from workflows.studies.tradeoff_plots import _trade_panel

    # about the values of docs/img/tradeoff.png, where "N=70" hid under the legend
    sizes = (70, 350, 700, 1400, 2800)
    native = (2.0e-6, 3.5e-6, 6.0e-6, 1.05e-5, 2.0e-5)
    lammps = (1.2e-4, 2.0e-4, 4.5e-4, 1.0e-3, 2.3e-3)
    rms = (0.090, 0.031, 0.021, 0.0155, 0.0108)
    shear = (0.120, 0.044, 0.035, 0.017, 0.0145)
    rows = [
        {"size": n, "native_batch_tangent_s": a, "lammps_batch_tangent_s": b,
         "spread_rms": c, "spread_s12_shear": d}
        for n, a, b, c, d in zip(sizes, native, lammps, rms, shear, strict=True)
    ]  # fmt: skip
    fig, axes = plt.subplots(2, 2, figsize=(11, 8.5), constrained_layout=True)  # as the figure
    ax = axes[1, 0]
    _trade_panel(ax, rows)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    legend = ax.get_legend().get_window_extent(renderer)
    figure = fig.bbox
    labels = [t for t in ax.texts if t.get_text().startswith("N=")]
    assert len(labels) == 2 * len(sizes)
    for t in labels:
        box = t.get_window_extent(renderer)
        assert not box.overlaps(legend), t.get_text()
        assert figure.x0 <= box.x0 and box.x1 <= figure.x1 and box.y1 <= figure.y1, t.get_text()
    plt.close(fig)


def test_bias_of_the_mean_carries_its_standard_error_and_says_when_it_is_noise():
    from workflows.studies.tradeoff_cases import QUANTITIES
    from workflows.studies.tradeoff_report import (
        bias_rows,
        bias_table,
        relative_bias,
        standard_error,
    )

    assert standard_error([1.0, 2.0, 3.0, 4.0]) == pytest.approx(np.std([1, 2, 3, 4], ddof=1) / 2)
    b, se = relative_bias(0.9, 0.01, 1.0, 0.02)
    assert b == pytest.approx(-0.1) and se == pytest.approx(np.hypot(0.01, 0.9 * 0.02))

    def row(n, mean, se):
        return {"size": n, "rves": 5, **{f"mean_{q}": mean for q in QUANTITIES},
                **{f"se_{q}": se for q in QUANTITIES}}  # fmt: skip

    rows = [row(70, 0.97, 0.04), row(350, 0.90, 0.005), row(2800, 1.0, 0.01)]
    b70, b350 = bias_rows(rows)
    q = QUANTITIES[0]
    assert not b70[q]["resolved"]  # 3 % off with a 4 % standard error: noise
    assert b350[q]["resolved"] and b350[q]["bias"] == pytest.approx(-0.1)
    table = bias_table(rows)
    assert "-3.0 ± 4.1 (0)" in table and "-10.0 ± 1.0 |" in table
    assert "| 70 | 5 |" in table and f"0 of {len(QUANTITIES)}" in table
