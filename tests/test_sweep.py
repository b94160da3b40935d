"""``twoscale sweep`` (workflows/sweep): the sweep file, grid expansion, task ranges,
skip-done, the merge's statistics against hand-computed values, the SLURM scripts, and
one tiny real sweep of the slope."""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pytest
from macro_small import SMALL_MESH_TOML

from coupler.errors import InputError
from coupler.rve import RVE, example_rve_path, load_rve, save_rve
from workflows.cli import main
from workflows.studies.tasks import result_path
from workflows.sweep import runner, sbatch, scenes
from workflows.sweep.spec import from_frozen, load_sweep, task_keys
from workflows.sweep.stats import bias, one_run_error, summarise


def write(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text))
    return path


GRID = """
[sweep]
scene = "slope"
[set]
solver.engine = "native"
[grid]
"loading.footing_steps" = [5, 10]
mesh.refine = [1, 2, 3]
"""


# ------------------------------------------------------------ sweep file and grid


def test_grid_expands_in_file_order_last_axis_fastest(tmp_path):
    sweep = load_sweep(write(tmp_path / "s.toml", GRID))
    tasks = sweep.tasks()
    assert [t.params["axes"] for t in tasks] == [
        {"loading.footing_steps": s, "mesh.refine": r} for s in (5, 10) for r in (1, 2, 3)
    ]
    assert tasks[0].key == "footing_steps5__refine1"
    assert tasks[4].params["values"] == {
        "solver.engine": "native",
        "loading.footing_steps": 10,
        "mesh.refine": 2,
    }
    assert sweep.reference == {"loading.footing_steps": 10, "mesh.refine": 3}
    assert sweep.replicate is None
    # the scene's own file is frozen as "": the same sweep wherever the package lives
    assert sweep.frozen()["base"] == ""
    assert from_frozen(sweep.frozen()).base == scenes.SlopeAdapter().default_file()


def test_quoted_and_nested_dotted_keys_are_the_same_sweep(tmp_path):
    a = load_sweep(write(tmp_path / "a.toml", GRID))
    unquoted = GRID.replace('"loading.footing_steps"', "loading.footing_steps")
    nested = GRID.replace('"loading.footing_steps" = [5, 10]\n', "")
    nested += "[grid.loading]\nfooting_steps = [5, 10]\n"
    b = load_sweep(write(tmp_path / "b.toml", unquoted))
    c = load_sweep(write(tmp_path / "c.toml", nested))
    assert a.frozen() == b.frozen()
    points = [sorted(t.params["axes"].items()) for t in a.tasks()]
    assert sorted(points) == sorted(sorted(t.params["axes"].items()) for t in c.tasks())


def test_rve_axes_name_the_set_files_and_replicate_over_seeds(tmp_path):
    (tmp_path / "sets").mkdir()
    sweep = load_sweep(
        write(
            tmp_path / "s.toml",
            """
            [sweep]
            scene = "slope"
            sets = "sets"
            [grid]
            rve.size = [70, 350]
            rve.seed = [0, 1, 2]
            """,
        )
    )
    assert sweep.replicate == "rve.seed"
    assert sweep.config_axes == ["rve.size"]
    assert sweep.reference == {"rve.size": 350}
    keys = [t.key for t in sweep.tasks()]
    assert keys == ["n70_0", "n70_1", "n70_2", "n350_0", "n350_1", "n350_2"]
    values = runner.scene_values(
        sweep.tasks()[4].params["values"], tmp_path / "sets", "material.rve"
    )
    assert values == {"material.rve": str(tmp_path / "sets" / "n350_1.h5")}


def test_task_names_are_file_safe_and_two_the_same_are_refused():
    keys = task_keys([{"mesh.crest": [2, 4, 2, 2], "material.rve": "sets/a b.h5"}])
    assert keys == ["crest2x4x2x2__rvesets_a_b.h5"]
    with pytest.raises(InputError, match="the same name"):
        task_keys([{"material.rve": "a/b"}, {"material.rve": "a_b"}])


def test_mesh_refine_multiplies_every_division(tmp_path):
    base = write(tmp_path / "scene.toml", SMALL_MESH_TOML)
    over = scenes.SlopeAdapter().overrides(base, {"mesh.refine": 2, "solver.engine": "native"})
    assert over == {
        "solver.engine": "native",
        "mesh.crest": [2, 4, 2, 2],
        "mesh.embankment_rows": 4,
        "mesh.foundation_rows": 2,
        "mesh.toe_columns": 4,
    }


H = "[sweep]\nscene='slope'\n"
G = "[grid]\nmesh.refine=[1]\n"
R = "[grid]\nrve.size=[70]\n"
BAD = {
    "unknown section": (H + "[grids]\na=[1]\n", "unknown section [grids]"),
    "unknown sweep key": (H + "scen='x'\n" + G, "unknown key sweep.scen"),
    "no scene": (G, "sweep.scene is missing"),
    "unknown scene": ("[sweep]\nscene='dam'\n" + G, "unknown scene 'dam'"),
    "unknown key": (
        H + "[grid]\nloading.steps=[1]\n",
        "unknown key loading.steps (the slope's loading.* keys: loading.footing_steps)",
    ),
    "unknown section key": (
        H + "[grid]\nmeshes.refine=[1]\n",
        "unknown key meshes.refine (known sections:",
    ),
    "no grid": (H, "[grid] is missing or empty"),
    "not a list": (H + "[grid]\nmesh.refine=2\n", "[grid] mesh.refine: must be a non-empty list"),
    "empty list": (H + "[grid]\nmesh.refine=[]\n", "[grid] mesh.refine: must be a non-empty list"),
    "twice": (H + "[grid]\nmesh.refine=[1, 1]\n", "value 1 is listed twice"),
    "set and grid": (
        H + "[set]\nmesh.refine=1\n" + G,
        "mesh.refine is both in [set] and in [grid]",
    ),
    "size alone": (H + R, "rve.size needs rve.seed too"),
    "rve twice": (
        H + "[set]\nmaterial.rve='example'\n" + R + "rve.seed=[0]\n",
        "material.rve and rve.size / rve.seed both name the RVE",
    ),
    "bad seed": (H + R + "rve.seed=[-1]\n", "rve.seed: must be an integer >= 0, got -1"),
    "bad outputs": (H + "outputs='some'\n" + G, "sweep.outputs: must be one of all, results"),
    "no order": (
        H + "[grid]\nsolver.engine=['native', 'lammps']\n",
        "solver.engine has values without an order",
    ),
    "bad reference": (
        H + "[grid]\nmesh.refine=[1, 2]\n[reference]\nmesh.refine=3\n",
        "[reference] mesh.refine = 3 is not one of its [grid] values",
    ),
    "bad recommend": (
        H + G + "[recommend]\nsettlement=0\n",
        "[recommend] settlement: must be a relative error > 0",
    ),
    "unknown output": (H + G + "[recommend]\nsettle=0.01\n", "[recommend] unknown output 'settle'"),
    "not toml": ("[sweep\n", "not valid TOML"),
    "sets without rve": (H + "sets='paper'\n" + G, "sweep.sets is given but no rve.size"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_sweep_files_are_one_line_exit_2(tmp_path, capsys, case):
    text, message = BAD[case]
    path = write(tmp_path / "bad.toml", text)
    with pytest.raises(InputError, match=None) as err:
        load_sweep(path)
    assert message in str(err.value)
    assert main(["sweep", str(path), "--out", str(tmp_path / "o"), "--list-tasks"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0]
    assert not (tmp_path / "o").exists()


def test_bad_values_are_refused_at_prepare_before_anything_is_written(tmp_path, capsys):
    path = write(tmp_path / "s.toml", GRID.replace("[5, 10]", "[5, 0]"))
    out = tmp_path / "o"
    assert main(["sweep", str(path), "--out", str(out), "--prepare"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "task footing_steps0__refine1" in err[0] and "loading.footing_steps" in err[0]
    assert not (out / "tasks.json").exists()


def test_a_prepared_folder_refuses_another_sweep(tmp_path, capsys):
    out = tmp_path / "o"
    assert (
        main(["sweep", str(write(tmp_path / "a.toml", GRID)), "--out", str(out), "--prepare"]) == 0
    )
    assert capsys.readouterr().out.strip() == "6"
    other = write(tmp_path / "b.toml", GRID.replace("[1, 2, 3]", "[1, 2]"))
    assert main(["sweep", str(other), "--out", str(out), "--list-tasks"]) == 2
    assert "prepared with another sweep (grid differs" in capsys.readouterr().err
    # what only steers the merge may change
    steer = write(tmp_path / "c.toml", GRID + "[recommend]\nsettlement = [0.05]\n")
    assert main(["sweep", str(steer), "--out", str(out), "--list-tasks"]) == 0


# ------------------------------------------------------------------ task ranges


def test_task_ranges():
    assert runner.parse_tasks("3", 10) == [3]
    assert runner.parse_tasks("0-4", 10) == [0, 1, 2, 3, 4]
    assert runner.parse_tasks("9-9", 10) == [9]
    for text, message in (
        ("5-3", "ends before it starts"),
        ("0-10", "out of range: this sweep has tasks 0..9"),
        ("10", "out of range"),
        ("a", "give an index K or a range A-B"),
        ("-1", "give an index K or a range A-B"),
        ("1-2-3", "give an index K or a range A-B"),
    ):
        with pytest.raises(InputError, match=None) as err:
            runner.parse_tasks(text, 10)
        assert message in str(err.value)


# ------------------------------------------- a fake scene: skip-done and the merge

#: settlement [m] of each (size, seed); horizontal motion = settlement / 10
SETTLEMENT = {70: [1.0, 1.2, 1.1], 350: [1.04, 1.06, 1.02], 700: [1.01, 1.03, 1.02]}


class FakeAdapter(scenes.SlopeAdapter):
    """Outputs from a table; a FAILED run for size 70 seed 2 with refine 2."""

    name = "fake"
    calls: list = []

    def check(self, base, values):
        pass

    def run(self, base, values, run_dir, *, outputs="all"):
        size = int(Path(values["material.rve"]).name.split("_")[0][1:])
        seed = int(Path(values["material.rve"]).stem.split("_")[1])
        self.calls.append((size, seed, values.get("mesh.refine")))
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "done").write_text("yes")
        failed = (size, seed, values.get("mesh.refine")) == (70, 2, 2)
        s = SETTLEMENT[size][seed] * (1.0 if values.get("mesh.refine") == 2 else 1.1)
        return scenes.SceneOutcome(
            status="FAILED" if failed else "completed",
            values={
                "settlement": s,
                "tilt": -1.0,
                "horizontal": s / 10,
                "peak_von_mises": 2.0e6,
                "limit_load": 3.0e7 if failed else math.nan,
            },
            solve_s=float(size) / 100,
            gauss_points=4,
        )


@pytest.fixture
def fake_sweep(tmp_path, monkeypatch):
    monkeypatch.setitem(scenes.ADAPTERS, "fake", FakeAdapter())
    FakeAdapter.calls = []
    sets = tmp_path / "sets"
    sets.mkdir()
    path = write(
        tmp_path / "fake.toml",
        """
        [sweep]
        scene = "fake"
        sets = "sets"
        [grid]
        rve.size = [70, 350, 700]
        rve.seed = [0, 1, 2]
        mesh.refine = [1, 2]
        [recommend]
        settlement = [0.02, 0.2]
        horizontal = 0.001
        """,
    )
    return path, tmp_path / "out"


def test_finished_tasks_are_skipped_and_left_untouched(fake_sweep, capsys):
    path, out = fake_sweep
    assert main(["sweep", str(path), "--out", str(out), "--prepare"]) == 0
    assert main(["sweep", "--out", str(out), "--task", "0-2"]) == 0
    assert FakeAdapter.calls == [(70, 0, 1), (70, 0, 2), (70, 1, 1)]
    first = result_path(out, runner.frozen_sweep(out)[0][0])
    stamp = first.stat().st_mtime_ns
    assert main(["sweep", str(path), "--out", str(out), "--task", "1-3"]) == 0
    assert FakeAdapter.calls[3:] == [(70, 1, 2)]  # tasks 1 and 2 were done
    assert "finished already" in capsys.readouterr().err
    assert main(["sweep", "--out", str(out), "--task", "0"]) == 0
    assert first.stat().st_mtime_ns == stamp and len(FakeAdapter.calls) == 4
    assert (out / "runs" / "n70_0__refine1" / "done").is_file()
    # the merge of an incomplete sweep names what is missing and exits 1
    assert main(["sweep", "--out", str(out), "--merge"]) == 1
    missing = (out / "missing_tasks.txt").read_text().splitlines()
    assert missing[0] == "4 n70_2__refine1" and len(missing) == 14


def test_merge_statistics_match_hand_computed_values(fake_sweep):
    path, out = fake_sweep
    assert main(["sweep", str(path), "--out", str(out)]) == 0
    rows = {
        (int(r["rve.size"]), int(r["mesh.refine"])): r
        for r in csv.DictReader(open(out / "sweep.csv"))
    }
    ref = [1.01, 1.03, 1.02]  # size 700, refine 2: the reference
    r_mean = sum(ref) / 3
    r_se = math.sqrt(sum((x - r_mean) ** 2 for x in ref) / 2) / math.sqrt(3)
    # size 350, refine 1: the settlements x 1.1
    x = [1.1 * v for v in (1.04, 1.06, 1.02)]
    m = sum(x) / 3
    std = math.sqrt(sum((v - m) ** 2 for v in x) / 2)
    row = rows[(350, 1)]
    assert float(row["settlement_mean_m"]) == pytest.approx(m, rel=1e-12)
    assert float(row["settlement_se_m"]) == pytest.approx(std / math.sqrt(3), rel=1e-12)
    assert float(row["settlement_spread"]) == pytest.approx(std / m, rel=1e-12)
    assert float(row["settlement_bias"]) == pytest.approx((m - r_mean) / r_mean, rel=1e-12)
    se = math.hypot(std / math.sqrt(3), r_se) / r_mean
    assert float(row["settlement_bias_se"]) == pytest.approx(se, rel=1e-12)
    rms = math.sqrt(sum((v - r_mean) ** 2 for v in x) / 3) / r_mean
    assert float(row["settlement_one_run_error"]) == pytest.approx(rms, rel=1e-12)
    assert float(row["cost_median_s"]) == pytest.approx(3.5)
    # the reference: bias 0, its one-run error its own scatter (ddof 0)
    ref_row = rows[(700, 2)]
    assert ref_row["reference"] == "1" and float(ref_row["settlement_bias"]) == 0.0
    assert float(ref_row["settlement_one_run_error"]) == pytest.approx(
        math.sqrt(sum((v - r_mean) ** 2 for v in ref) / 3) / r_mean, rel=1e-12
    )
    # size 70, refine 2: seed 2 FAILED; its settlement is left out, its limit load kept
    row = rows[(70, 2)]
    assert row["failed"] == "1"
    assert float(row["settlement_mean_m"]) == pytest.approx(1.1, rel=1e-12)
    assert float(row["limit_load_mean_N_per_m"]) == 3.0e7
    assert math.isnan(float(rows[(70, 1)]["limit_load_mean_N_per_m"]))
    # recommendation: the cheapest configuration with one-run error <= 2 %
    good = [k for k, r in rows.items() if float(r["settlement_one_run_error"]) <= 0.02]
    cheapest = min(good, key=lambda k: (k[0], k[1]))
    report = json.loads((out / "run.json").read_text())
    assert report["recommendations"][0].startswith(
        f"for 2 % settlement error use rve.size = {cheapest[0]}, mesh.refine = {cheapest[1]}, "
        f"at {cheapest[0] / 100:.3g} s per run"
    )
    # 20 %: size 70 with refine 2 (seeds 0, 1: 1.0 and 1.2 against 1.02, RMS 12.6 %)
    assert report["recommendations"][1].startswith(
        "for 20 % settlement error use rve.size = 70, mesh.refine = 2, at 0.7 s per run "
        "(one-run error 13 %"
    )
    assert report["recommendations"][2].startswith(
        "for 0.1 % horizontal motion error: no configuration reaches it in one run"
    )
    md = (out / "sweep.md").read_text()
    assert report["recommendations"][0] in md and "| 700 | 2 (ref) |" in md
    assert (out / "sweep.png").stat().st_size > 10_000
    assert not (out / "missing_tasks.txt").exists()


def test_summary_statistics_by_hand():
    s = summarise([1.0, 2.0, 4.0, float("nan")])
    assert (s.n, s.mean) == (3, 7 / 3)
    assert s.std == pytest.approx(
        math.sqrt(((1 - 7 / 3) ** 2 + (2 - 7 / 3) ** 2 + (4 - 7 / 3) ** 2) / 2)
    )
    assert s.se == pytest.approx(s.std / math.sqrt(3))
    one = summarise([5.0])
    assert one.n == 1 and math.isnan(one.std) and math.isnan(one.spread)
    ref = summarise([2.0, 2.0])
    assert bias(s, ref) == (pytest.approx((7 / 3 - 2) / 2), pytest.approx(s.se / 2))
    assert one_run_error([1.0, 3.0], ref) == pytest.approx(0.5)
    assert math.isnan(one_run_error([], ref))


# -------------------------------------------------------------------- SLURM


def _fake_venv(tmp_path) -> Path:
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    stub = venv / "bin" / "twoscale"
    stub.write_text('#!/bin/sh\necho "twoscale $*"\n')
    stub.chmod(0o755)
    # like a real activate: reads variables that may be unset
    (venv / "bin" / "activate").write_text(
        'if [ -n "$PS1" ]; then :; fi\nexport VIRTUAL_ENV="' + str(venv) + '"\n'
        'export PATH="$VIRTUAL_ENV/bin:$PATH"\n'
    )
    return venv


@pytest.mark.parametrize("element, expected", [(0, "0-9"), (1, "10-19"), (2, "20-24")])
def test_array_script_runs_its_range_of_tasks_with_no_environment(tmp_path, element, expected):
    out = tmp_path / "out"
    out.mkdir()
    text = sbatch.array_script(out, 25, 10, _fake_venv(tmp_path))
    assert "#SBATCH --array=0-2\n" in text and f"OUT={out}\n" in text
    assert "N=25\n" in text and "CHUNK=10\n" in text and re.search(r"@[A-Z]+@", text) is None
    script = tmp_path / "array.sbatch"
    script.write_text(text)
    assert subprocess.run(["bash", "-n", str(script)]).returncode == 0
    # as under sbatch --export=NONE: nothing but what SLURM sets
    env = {"SLURM_ARRAY_TASK_ID": str(element), "PATH": "/usr/bin:/bin"}
    proc = subprocess.run(["bash", str(script)], env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"twoscale sweep --out {out} --task {expected}"


def test_merge_and_slope_scripts_are_filled_in(tmp_path):
    venv = _fake_venv(tmp_path)
    out = tmp_path / "out"
    merge_text = sbatch.merge_script(out, venv)
    slope_text = sbatch.slope_mpi_script(out, 64, ["--engine", "lammps", "--steps", "20"], None)
    assert "#SBATCH --ntasks=64\n" in slope_text
    assert 'args=(slope --out "$OUT" --engine lammps --steps 20)' in slope_text
    assert "twoscale must be on the PATH" in slope_text
    for name, text in (("merge", merge_text), ("slope", slope_text)):
        assert re.search(r"@[A-Z]+@", text) is None
        script = tmp_path / f"{name}.sbatch"
        script.write_text(text)
        assert subprocess.run(["bash", "-n", str(script)]).returncode == 0
    proc = subprocess.run(["bash", str(tmp_path / "merge.sbatch")], env={"PATH": "/usr/bin:/bin"},
                          capture_output=True, text=True)  # fmt: skip
    assert proc.stdout.strip() == f"twoscale sweep --out {out} --merge"


def test_fill_refuses_missing_and_unused_placeholders():
    assert sbatch.fill("a @X@ b", {"X": 1}) == "a 1 b"
    with pytest.raises(ValueError, match="missing"):
        sbatch.fill("a @X@ @Y@", {"X": 1})
    with pytest.raises(ValueError, match="unused"):
        sbatch.fill("a @X@", {"X": 1, "Z": 2})


def test_print_sbatch_fills_in_the_prepared_folder(tmp_path, capsys):
    out = tmp_path / "o"
    path = write(tmp_path / "a.toml", GRID)
    assert main(["sweep", str(path), "--out", str(out), "--prepare"]) == 0
    capsys.readouterr()
    array = ["sweep", "--out", str(out), "--print-sbatch", "array", "--tasks-per-job", "4"]
    assert main([*array, "--venv", "none"]) == 0
    text = capsys.readouterr().out
    assert "#SBATCH --array=0-1\n" in text and "N=6\n" in text and "CHUNK=4\n" in text
    assert (
        main(["sweep", "--out", str(out), "--print-sbatch", "merge", "--tasks-per-job", "4"]) == 2
    )
    assert "--tasks-per-job applies to --print-sbatch array only" in capsys.readouterr().err
    assert (
        main(["sweep", "--out", str(out), "--print-sbatch", "array", "--venv", str(tmp_path)]) == 2
    )
    assert "not a virtual environment" in capsys.readouterr().err


# ------------------------------------------------------ one tiny real sweep


def _two_rves(folder: Path) -> None:
    """n70_0 (the example RVE) and n70_1 (its mirror image x <-> y): two 70-disc RVEs."""
    folder.mkdir()
    shutil.copy(example_rve_path(), folder / "n70_0.h5")
    e = load_rve(example_rve_path())
    save_rve(
        RVE(e.positions[:, ::-1].copy(), e.radii, e.cell[::-1, ::-1].copy(), e.kn, e.metadata),
        folder / "n70_1.h5",
    )


@pytest.mark.slow
def test_a_tiny_real_sweep_of_the_slope(tmp_path, capsys):
    _two_rves(tmp_path / "sets")
    write(tmp_path / "small.toml", SMALL_MESH_TOML)
    path = write(
        tmp_path / "tiny.toml",
        """
        [sweep]
        scene = "slope"
        base = "small.toml"
        sets = "sets"
        outputs = "results"
        [set]
        solver.engine = "native"
        crosscheck.sample = 0
        [grid]
        rve.size = [70]
        rve.seed = [0, 1]
        loading.footing_steps = [1, 2]
        """,
    )
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out)]) == 0
    runs = list(csv.DictReader(open(out / "runs.csv")))
    assert [r["key"] for r in runs] == [
        "n70_0__footing_steps1", "n70_0__footing_steps2", "n70_1__footing_steps1",
        "n70_1__footing_steps2",
    ]  # fmt: skip
    from workflows.output.results import read_results

    for r in runs:
        run = read_results(out / "runs" / r["key"] / "results.h5")
        assert len(run.steps) == int(r["loading.footing_steps"]) + 1
        ux, uy, theta = run.steps[-1].bodies["footing"]
        assert float(r["settlement_m"]) == -uy and float(r["horizontal_m"]) == ux
        assert float(r["tilt_deg"]) == pytest.approx(np.degrees(theta), rel=1e-15)
        assert r["status"] == "completed" and float(r["solve_s"]) > 0
    # the two RVEs answer differently; the load steps do not change the final state much
    s = {r["key"]: float(r["settlement_m"]) for r in runs}
    assert s["n70_0__footing_steps2"] != s["n70_1__footing_steps2"]
    rows = list(csv.DictReader(open(out / "sweep.csv")))
    assert [(r["loading.footing_steps"], r["runs"], r["reference"]) for r in rows] == [
        ("1", "2", "0"), ("2", "2", "1"),
    ]  # fmt: skip
    mean = (s["n70_0__footing_steps2"] + s["n70_1__footing_steps2"]) / 2
    assert float(rows[1]["settlement_mean_m"]) == pytest.approx(mean, rel=1e-14)
    # a second run of the whole sweep computes nothing and merges the same table
    before = (out / "sweep.csv").read_text()
    capsys.readouterr()
    assert main(["sweep", str(path), "--out", str(out)]) == 0
    assert capsys.readouterr().err.count("finished already") == 4
    assert (out / "sweep.csv").read_text() == before
    assert not any(p.name.endswith(".tmp") for p in out.rglob("*"))


def test_slope_print_sbatch_checks_the_scene_and_fills_in_the_options(tmp_path, capsys):
    out = tmp_path / "slope1"
    args = ["slope", "--print-sbatch", "--ranks", "8", "--out", str(out), "--steps", "5"]
    assert main([*args, "--rve", "example", "--venv", "none"]) == 0
    text = capsys.readouterr().out
    assert "#SBATCH --ntasks=8\n" in text and f"OUT={out}\n" in text
    assert 'args=(slope --out "$OUT" --steps 5 --rve example)' in text
    script = tmp_path / "slope.sbatch"
    script.write_text(text)
    assert subprocess.run(["bash", "-n", str(script)]).returncode == 0
    assert main([*args, "--rve", str(tmp_path / "none.h5")]) == 2  # checked now, not on the cluster
    assert "material.rve" in capsys.readouterr().err
    assert main(["slope", "--ranks", "8"]) == 2
    assert "--ranks applies to --print-sbatch only" in capsys.readouterr().err
    # the kinematics go into the job (they were left out: the job ran affine)
    assert main([*args, "--kinematics", "relaxed", "--engine", "native", "--venv", "none"]) == 0
    text = capsys.readouterr().out
    assert 'args=(slope --out "$OUT" --engine native --kinematics relaxed --steps 5)' in text
    # a wall limit goes into the job too (a clean stop before the job's --time)
    assert main([*args, "--wall-limit", "13000", "--venv", "none"]) == 0
    assert 'args=(slope --out "$OUT" --steps 5 --wall-limit 13000.0)' in capsys.readouterr().out


@pytest.mark.slow
def test_a_tiny_real_sweep_of_the_footing_scene(tmp_path):
    path = write(
        tmp_path / "footing.toml",
        """
        [sweep]
        scene = "footing"
        outputs = "results"
        [set]
        mesh.footing_columns = 2
        mesh.side_columns = 1
        mesh.rows = 2
        footing.check = false
        loading.steps = 2
        [grid]
        mesh.refine = [1, 2]
        """,
    )
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out)]) == 0
    runs = {r["key"]: r for r in csv.DictReader(open(out / "runs.csv"))}
    assert list(runs) == ["refine1", "refine2"]
    for key, r in runs.items():
        curve = list(csv.DictReader(open(out / "runs" / key / "load_settlement.csv")))
        assert len(curve) == 3  # the reference state and two steps
        assert float(r["force_N_per_m"]) == float(curve[-1]["force"])
        assert float(r["settlement_m"]) == pytest.approx(float(curve[-1]["settlement"]))
        assert r["status"] == "completed"
        # the plateau force: the mean over the second half of the settlement (0.3 m of 0.6)
        forces = [float(c["force"]) for c in curve if float(c["settlement"]) >= 0.3 - 1e-12]
        assert float(r["plateau_N_per_m"]) == pytest.approx(np.mean(forces), rel=1e-12)
    # refined: 4x the elements, another answer; the default recommendation is on the force
    assert runs["refine1"]["force_N_per_m"] != runs["refine2"]["force_N_per_m"]
    report = json.loads((out / "run.json").read_text())
    assert report["recommendations"][0].startswith("for 1 % footing force error use mesh.refine")


def test_an_axis_without_an_order_takes_the_named_reference(tmp_path):
    sweep = load_sweep(
        write(
            tmp_path / "s.toml",
            """
            [sweep]
            scene = "footing"
            [grid]
            solver.kinematics = ["affine", "relaxed"]
            mesh.refine = [1, 2]
            [reference]
            solver.kinematics = "relaxed"
            """,
        )
    )
    assert sweep.reference == {"solver.kinematics": "relaxed", "mesh.refine": 2}
    assert [t.key for t in sweep.tasks()][:2] == [
        "kinematicsaffine__refine1",
        "kinematicsaffine__refine2",
    ]
    assert sweep.recommend == {"force": [0.01]}  # the footing's default


def test_plateau_force_is_the_mean_over_the_second_half_of_the_settlement():
    # the reference state (0, 0) never counts; 0.1 m is half of 0.2 m: it does
    s = [0.0, 0.05, 0.1, 0.15, 0.2]
    f = [0.0, 1.0, 2.0, 4.0, 3.0]
    assert scenes.plateau_force(s, f) == pytest.approx(3.0)
    assert scenes.plateau_force([0.0, 0.2], [0.0, 5.0]) == 5.0
    assert math.isnan(scenes.plateau_force([0.0], [0.0]))


def test_the_frictional_footing_sweep_keys_are_accepted(tmp_path):
    # the shipped sweep of docs/validation.md: friction, kinematics, B-bar and the
    # rearrangement strategy are scene keys a sweep sets; every grid point loads
    sweep = load_sweep("footing_friction")
    assert sweep.config_axes == ["rve.size", "loading.steps"]
    assert sweep.reference == {"rve.size": 70, "loading.steps": 6}
    assert len(sweep.tasks()) == 10
    assert "plateau" in [o.name for o in scenes.adapter("footing").outputs]
    adapter = scenes.adapter("footing")
    for task in sweep.tasks()[:2]:
        values = {**task.params["values"], "material.rve": str(example_rve_path())}
        values = {k: v for k, v in values.items() if not k.startswith("rve.")}
        scene = adapter.load(sweep.base, values)
        assert scene["contact.mu"] == 0.5 and scene["mesh.bbar"] is True
        assert scene["solver.rearrangements"] == "commit"
        assert scene["solver.kinematics"] == "relaxed"
    # friction without relaxed kinematics is refused at the grid point, one line
    bad = {"contact.mu": 0.5, "solver.kinematics": "affine"}
    with pytest.raises(InputError, match="contact.mu: friction needs"):
        adapter.check(sweep.base, bad)
