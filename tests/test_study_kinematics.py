"""The RVE study with kinematics as a key: relaxed tasks, moduli at F = I, the merge."""

from __future__ import annotations

import csv
import json

import h5py
import numpy as np
import pytest

from coupler.errors import InadmissibleState, InputError
from coupler.micro import make_engine
from coupler.micro.relaxed import native as relaxed
from coupler.rve import example_rve_path, load_rve, save_rve
from rve_gen.jammed import jammed_packing
from workflows.cli import main
from workflows.studies import study, tasks
from workflows.studies.study_cases import LOAD_CASES
from workflows.studies.tasks import write_task_list


@pytest.fixture(scope="module")
def example():
    return load_rve(example_rve_path())


@pytest.fixture(scope="module")
def sets_dir(tmp_path_factory, example):
    d = tmp_path_factory.mktemp("ksets")
    save_rve(example, d / "n70_0.h5")
    save_rve(jammed_packing(32, seed=0, kn=2.8e7), d / "n32_0.h5")
    return d


# ------------------------------------------------------------ the key


def test_tasks_carry_kinematics_and_affine_keys_are_those_of_before(sets_dir):
    rves = study.find_rve_sets(sets_dir)
    both = study.tasks_of(rves, kinematics="affine,relaxed")
    affine = study.tasks_of(rves)
    assert len(both) == 2 * len(affine) == 2 * len(rves) * len(LOAD_CASES)
    assert [t.key for t in both if t.params["kinematics"] == "affine"] == [t.key for t in affine]
    assert affine[0].key == "n32_0__compression_11"  # the key of before
    relaxed_keys = [t.key for t in both if t.params["kinematics"] == "relaxed"]
    assert relaxed_keys[0] == "n32_0__compression_11__relaxed"
    assert all(k.endswith("__relaxed") for k in relaxed_keys)
    assert study.task_kinematics(tasks.Task("old", {"case": "shear_12"})) == "affine"


@pytest.mark.parametrize("bad", ["", "taylor", "relaxed,relaxed", "affine,,relaxed"])
def test_unknown_or_repeated_kinematics_are_refused(bad):
    with pytest.raises(InputError, match="kinematics"):
        study.parse_kinematics(bad)


def test_kinematics_are_ordered_and_frozen_in_a_prepared_study(tmp_path, sets_dir, capsys):
    assert study.parse_kinematics("relaxed,affine") == ("affine", "relaxed")
    out = tmp_path / "s"
    study.prepare(out, sets_dir, increments=2, kinematics=("relaxed",))
    frozen = tasks.read_task_list(out)[1]
    assert frozen["kinematics"] == ["relaxed"]
    with pytest.raises(InputError, match="kinematics"):
        study.prepare(out, sets_dir, increments=2, kinematics=("affine",))
    rc = main(["rve", "study", "--out", str(out), "--kinematics", "affine", "--list-tasks"])
    assert rc == 2 and "--kinematics affine conflicts" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["rve", "study", "--out", str(out), "--kinematics", "taylor", "--list-tasks"])
    assert exc.value.code == 2 and "kinematics" in capsys.readouterr().err


def test_an_old_study_without_the_key_reads_as_affine(tmp_path, sets_dir):
    out = tmp_path / "old"
    task_list = study.tasks_of(study.find_rve_sets(sets_dir))
    for t in task_list:
        del t.params["kinematics"]
    old = {"kind": "rve_study", "engine": "native", "increments": 2, "sets": str(sets_dir)}
    write_task_list(out, task_list, old)
    assert study.prepare(out, sets_dir, increments=2) == tasks.read_task_list(out)[0]


# ------------------------------------------------------------ relaxed paths


def test_relaxed_path_relaxes_each_increment_from_the_last_committed_state(example):
    case = LOAD_CASES["shear_12"]
    with make_engine("native", example, kinematics="relaxed") as eng:
        arrays, failure = study.relaxed_path_response(eng, case, 3)
    assert failure == ""
    _, F = case.path(3)
    state = relaxed.evaluate(example, np.eye(2), relaxed.initial_state(example)).state
    for k in range(len(F)):  # the chain by hand: increment k from the state of k - 1
        r = relaxed.evaluate(example, F[k], state, tangent=k == 0)
        assert np.array_equal(arrays["first_piola"][k], r.first_piola)
        if k == 0:
            assert np.array_equal(arrays["tangent_identity"], r.tangent)
        state = r.state
    assert arrays["iterations"].shape == (4,) and arrays["iterations"][1:].min() >= 1
    # from the F = I state each time instead, the last increment ends elsewhere
    start = relaxed.evaluate(example, np.eye(2), relaxed.initial_state(example)).state
    direct = relaxed.evaluate(example, F[-1], start, tangent=False).first_piola
    assert not np.array_equal(direct, arrays["first_piola"][-1])


class _FailsAboveStep:
    """A fake relaxed engine: an increment of F beyond ``limit`` raises InadmissibleState."""

    def __init__(self, limit):
        self.limit, self.committed, self.trial = limit, np.eye(2), None
        self.last_iterations, self.last_rattlers, self.commits = [1], [0], []

    def evaluate(self, F, tangent=True):
        F = F[0]
        if np.abs(F - self.committed).max() > self.limit:
            raise InadmissibleState("too far")
        self.trial = F.copy()
        return type("R", (), {"first_piola": F[None], "tangent": None, "contacts": [0]})()

    def commit(self):
        self.committed = self.trial
        self.commits.append(self.trial[0, 1])

    def discard(self):
        self.trial = None


def test_a_failing_relaxed_increment_is_cut_into_committed_sub_steps():
    F0, F1 = np.eye(2), np.array([[1.0, 0.1], [0.0, 1.0]])
    eng = _FailsAboveStep(0.03)
    res, its = study._relaxed_increment(eng, F0, F1, tangent=False)
    assert np.array_equal(res.first_piola[0], F1)
    assert eng.commits == pytest.approx([0.025, 0.05, 0.075, 0.1])  # 4 sub-steps of 0.025
    assert its == 4
    with pytest.raises(InadmissibleState):  # beyond 2**MAX_CUTS sub-steps: raised
        study._relaxed_increment(_FailsAboveStep(1e-4), F0, F1, tangent=False)


# ------------------------------------------------------------ moduli


def test_moduli_of_an_isotropic_tangent_are_lame_sums():
    lam, mu = 3.0e6, 1.25e6
    d = np.eye(2)
    A = lam * np.einsum("ij,kl->ijkl", d, d) + mu * (
        np.einsum("ik,jl->ijkl", d, d) + np.einsum("il,jk->ijkl", d, d)
    )
    K, G = study.moduli_of(np.eye(2), np.zeros((2, 2)), A)
    assert K == pytest.approx(lam + mu, rel=1e-14) and G == pytest.approx(mu, rel=1e-14)


def test_relaxed_shear_modulus_is_below_the_affine_one(example):
    with make_engine("native", example) as eng:
        r = eng.evaluate(np.eye(2)[None], tangent=True)
        K_a, G_a = study.moduli_of(np.eye(2), r.first_piola[0], r.tangent[0])
    start = relaxed.evaluate(example, np.eye(2), relaxed.initial_state(example))
    r = relaxed.evaluate(example, np.eye(2), start.state)
    K_r, G_r = study.moduli_of(np.eye(2), r.first_piola, r.tangent)
    assert 0 < G_r < 0.6 * G_a  # relaxation softens shear most (0.14-0.37 measured)
    assert 0 < K_r < K_a
    assert G_r / G_a < K_r / K_a


# ------------------------------------------------------------ the merge


def test_merge_with_kinematics(tmp_path, sets_dir, example):
    out = tmp_path / "merge"
    rves = [r for r in study.find_rve_sets(sets_dir) if r[0] == 70]
    task_list = study.tasks_of(rves, cases=("compression_11",), kinematics="affine,relaxed")
    frozen = {
        "kind": "rve_study",
        "engine": "native",
        "increments": 3,
        "sets": str(sets_dir),
        "kinematics": ["affine", "relaxed"],
    }
    write_task_list(out, task_list, frozen)
    study.run_tasks(out)
    report = study.merge(out)
    kin = {c.kinematics: c for c in report.curves}
    assert set(kin) == {"affine", "relaxed"}
    ra = tasks.read_result_h5(tasks.result_path(out, task_list[1]))
    assert ra.attrs["kinematics"] == "relaxed" and ra.attrs["failure"] == ""
    np.testing.assert_array_equal(kin["relaxed"].mean, ra.arrays["cauchy"])  # one member
    # the affine arrays are bitwise those of the affine engine over the whole path
    aa = tasks.read_result_h5(tasks.result_path(out, task_list[0])).arrays
    with make_engine("native", example) as eng:
        ref = study.load_path_response(eng, LOAD_CASES["compression_11"], 3)
    for name in ("x", "F", "first_piola", "cauchy", "contacts"):
        assert np.array_equal(aa[name], ref[name]), name
    # relaxed is softer along the path: less compressive stress at the end
    assert kin["relaxed"].mean[-1, 0, 0] > kin["affine"].mean[-1, 0, 0]
    with h5py.File(out / "study.h5") as f:
        assert "kinematics" not in f["compression_11/n70"].attrs  # affine as before
        assert f["compression_11/n70_relaxed"].attrs["kinematics"] == "relaxed"
        np.testing.assert_array_equal(f["compression_11/n70_relaxed/count"][()], [1, 1, 1, 1])
    with open(out / "study.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["kinematics"] for r in rows} == {"affine", "relaxed"}
    with open(out / "moduli.csv") as fh:
        mod = {(r["kinematics"], r["rve"]): r for r in csv.DictReader(fh)}
    start = relaxed.evaluate(example, np.eye(2), relaxed.initial_state(example))
    r = relaxed.evaluate(example, np.eye(2), start.state)
    K, G = study.moduli_of(np.eye(2), r.first_piola, r.tangent)
    assert float(mod["relaxed", "n70_0"]["shear_Pa"]) == G
    assert float(mod["relaxed", "n70_0"]["bulk_Pa"]) == K
    assert float(mod["affine", "n70_0"]["shear_Pa"]) > G
    info = json.loads((out / "run.json").read_text())
    assert {m["kinematics"] for m in info["moduli"]} == {"affine", "relaxed"}
    for name in ("fig4_compression.png", "fig5_shear.png", "moduli.png"):
        assert (out / name).stat().st_size > 0


def test_merge_reports_a_failed_relaxed_task_and_keeps_its_increments(tmp_path, capsys):
    out = tmp_path / "f"
    t_ok = tasks.Task("n9_0__shear_12__relaxed", {"size": 9, "index": 0, "case": "shear_12"})
    t_ok.params["kinematics"] = "relaxed"
    t_bad = tasks.Task("n9_1__shear_12__relaxed", {**t_ok.params, "index": 1})
    write_task_list(out, [t_ok, t_bad], {"engine": "native", "kinematics": ["relaxed"]})
    x, F = LOAD_CASES["shear_12"].path(2)
    for t, n, why in ((t_ok, 3, ""), (t_bad, 2, "increment 2: no minimum")):
        sig = np.tile(-np.eye(2), (n, 1, 1)) * (1 + t.params["index"])
        arrays = {"x": x[:n], "F": F[:n], "first_piola": sig, "cauchy": sig}
        res = tasks.TaskResult(arrays, {"failure": why}, {k: "1" for k in arrays})
        tasks.run_task(out, t, lambda _t, res=res: res)
    report = study.merge(out)
    assert report.failed == (("n9_1__shear_12__relaxed", "increment 2: no minimum"),)
    assert "FAILED" in capsys.readouterr().err
    (c,) = report.curves
    np.testing.assert_array_equal(c.count, [2, 2, 1])
    assert c.mean[0, 0, 0] == -1.5 and c.mean[2, 0, 0] == -1.0  # the RVE that got there
    assert np.isnan(c.std[2, 0, 0]) and c.std[0, 0, 0] == pytest.approx(np.std([1, 2], ddof=1))
    assert main(["rve", "study", "--out", str(out), "--merge"]) == 1  # a convergence failure
    assert "FAILED: 1 task(s)" in capsys.readouterr().err
