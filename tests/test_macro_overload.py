"""Overload (issue 9 item 1): a load that cannot be reached ends the run as FAILED,
exit 1, with every converged step written and the reports saying where and why."""

import json

import numpy as np
import pytest
from macro_small import SMALL_MESH_TOML

from coupler.micro.engine import MicroResponse
from coupler.tensors import smallest_singular_value
from workflows.cli import main
from workflows.output.results import read_results

OVERLOAD_SCENE = (
    SMALL_MESH_TOML
    + """[material]
rve = "example"
[footing]
force = -4.0e8          # 10x the paper's
[loading]
footing_steps = 2
[solver]
engine = "native"
[crosscheck]
sample = 0
"""
)


def _run(tmp_path, capsys):
    scene = tmp_path / "overload.toml"
    scene.write_text(OVERLOAD_SCENE)
    out = tmp_path / "out"
    code = main(["slope", "--scene", str(scene), "--out", str(out)])
    return code, out, capsys.readouterr()


def _check_failed_folder(out, step: int, reason: str, limit_state: bool):
    """The reports say FAILED at ``step``; the converged steps (and, with
    ``limit_state``, the failed step's last converged sub-increment) are written."""
    report = (out / "report.md").read_text().splitlines()
    assert report[2].startswith(f"**Status: FAILED** at load step {step} of 2")
    assert "limit-load estimate" in report[2] and reason in report[2]
    info = json.loads((out / "run.json").read_text())
    assert list(info)[:2] == ["status", "failure"] and info["status"] == "FAILED"
    f = info["failure"]
    assert f["step"] == step and f["target"]["footing"] == step / 2 and reason in f["reason"]
    run = read_results(out / "results.h5")
    n = step + 1 if limit_state else step
    assert [s.index for s in run.steps] == list(range(n)) and run.failure == f
    assert [s.limit_state for s in run.steps] == [False] * step + [True] * (n - step)
    assert [s["limit_state"] for s in info["steps"]] == [s.limit_state for s in run.steps]
    if limit_state:  # the state at the limit-load estimate
        assert f["limit_state_step"] == step and "(limit state)" in "\n".join(report)
        assert run.steps[-1].load_factor == f["last_converged"]["footing"]
        assert run.steps[-1].energy_norm[-1] <= 1e-10
    else:
        assert "limit_state_step" not in f
    return f


@pytest.mark.slow
def test_an_engine_refusal_in_a_trial_is_a_failed_load_step_not_a_user_error(
    tmp_path, capsys, monkeypatch
):
    """The native engine refuses sigma_min(F) < 0.9 here (the candidate cap lowered so a
    70-disc RVE reaches it as the 700-disc default does at 0.001); before the fix the
    refusal was an InputError: exit 2, nothing written."""
    import coupler.micro.geometry.candidates as candidates

    monkeypatch.setattr(candidates, "MAX_CANDIDATES", 220)
    code, out, std = _run(tmp_path, capsys)
    assert code == 1 and std.err.startswith("twoscale: failed: ") and std.err.count("\n") == 1
    f = _check_failed_folder(out, 1, "too extreme", limit_state=True)
    assert "element" in f["reason"] and "Gauss point" in f["reason"]
    assert 0.0 < f["last_converged"]["footing"] < 0.5  # cut sub-increments converged


class _NaNBelow:
    """Native law, but P is NaN wherever sigma_min(F) < ``limit`` (a law that breaks down)."""

    def __init__(self, engine, limit):
        self.engine, self.name, self.rve, self.limit = engine, engine.name, engine.rve, limit

    def evaluate(self, F, *, tangent=True):
        res = self.engine.evaluate(F, tangent=tangent)
        P = res.first_piola.copy()
        P[smallest_singular_value(np.reshape(F, (-1, 2, 2))) < self.limit] = np.nan
        return MicroResponse(res.energy, P, res.tangent, res.contacts)

    def contacts(self, F):
        return self.engine.contacts(F)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.engine.close()


def test_a_non_finite_micro_response_is_a_failed_load_step(tmp_path, capsys, monkeypatch):
    import workflows.run.runner
    from coupler.micro import make_engine

    monkeypatch.setattr(
        workflows.run.runner,
        "make_engine",
        lambda name, rve: _NaNBelow(make_engine(name, rve), 0.9),
    )
    code, out, std = _run(tmp_path, capsys)
    assert code == 1 and std.err.count("\n") == 1
    f = _check_failed_folder(out, 1, "non-finite micro response", limit_state=True)
    assert "Gauss point" in f["reason"]


@pytest.mark.slow
def test_the_overload_without_refusals_fails_at_the_limit_load(tmp_path, capsys):
    code, out, std = _run(tmp_path, capsys)
    assert code == 1
    f = _check_failed_folder(out, 2, "", limit_state=False)
    # step 1 (half the 10x load) converged, the next 1/256 of the increment did not
    assert f["last_converged"]["footing"] == pytest.approx(0.5)
    assert f["cuts"] == 8
    # no single point refused: the reason names the most compressed Gauss point
    assert "smallest sigma_min(F) = " in f["reason"] and "Gauss point" in f["reason"]


class _Refusing(_NaNBelow):
    """Native law; below ``limit`` it refuses F the way an engine reports a limit to a
    user (InputError), or fails as LAMMPS can (LammpsError)."""

    def __init__(self, engine, limit, error):
        super().__init__(engine, limit)
        self.error = error

    def evaluate(self, F, *, tangent=True):
        if np.any(smallest_singular_value(np.reshape(F, (-1, 2, 2))) < self.limit):
            raise self.error("F beyond what this engine evaluates")
        return self.engine.evaluate(F, tangent=tangent)


def test_an_engine_input_error_on_a_trial_is_a_failed_load_step(tmp_path, capsys, monkeypatch):
    import workflows.run.runner
    from coupler.errors import InputError
    from coupler.micro import make_engine

    monkeypatch.setattr(
        workflows.run.runner,
        "make_engine",
        lambda name, rve: _Refusing(make_engine(name, rve), 0.9, InputError),
    )
    code, out, std = _run(tmp_path, capsys)
    assert code == 1 and std.err.count("\n") == 1  # was 2: a user error, nothing written
    f = _check_failed_folder(out, 1, "beyond what this engine evaluates", limit_state=True)
    assert "Gauss point" in f["reason"]


def test_a_lammps_failure_mid_run_keeps_the_converged_steps(tmp_path, capsys, monkeypatch):
    import workflows.run.runner
    from coupler.errors import LammpsError
    from coupler.micro import make_engine

    monkeypatch.setattr(
        workflows.run.runner,
        "make_engine",
        lambda name, rve: _Refusing(make_engine(name, rve), 0.9, LammpsError),
    )
    code, out, std = _run(tmp_path, capsys)
    assert code == 1 and "beyond what this engine" in std.err  # was 1 with nothing written
    report = (out / "report.md").read_text().splitlines()
    assert report[2].startswith("**Status: FAILED** at load step 1 of 2: ")
    assert read_results(out / "results.h5").failure["step"] == 1


def test_a_cross_check_the_other_engine_refuses_is_skipped_not_fatal(tmp_path, monkeypatch):
    """The other engine of the per-step cross-check refusing an F (the LAMMPS engine
    reports its limits as InputError) skips that step's cross-check; the run goes on."""
    import workflows.run.runner
    from coupler.errors import InputError
    from coupler.micro import make_engine
    from workflows.scenes.slope.run import run_slope
    from workflows.scenes.slope.scene import load_scene

    calls = []

    def factory(name, rve):
        calls.append(name)
        engine = make_engine("native", rve)
        return engine if len(calls) == 1 else _Refusing(engine, 2.0, InputError)

    monkeypatch.setattr(workflows.run.runner, "make_engine", factory)
    scene = tmp_path / "s.toml"
    scene.write_text(OVERLOAD_SCENE.replace("-4.0e8", "-4.0e7").replace("sample = 0", "sample = 3"))
    lines = []
    run = run_slope(load_scene(scene), progress=lines.append)
    assert run.failure is None and len(run.steps) == 3 and calls == ["native", "lammps"]
    assert all(s.crosscheck_deviation is None for s in run.steps)
    assert sum("cross-check skipped" in line for line in lines) == 3
