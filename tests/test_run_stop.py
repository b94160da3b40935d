"""A run stopped on purpose (a wall limit, SIGTERM) is not a failure (workflows/run/stop.py).

It writes every converged step, its figures, a report saying STOPPED (never FAILED) and
its checkpoint, exits 3, and ``--restart`` continues it bitwise as the uninterrupted run.
The runs are the 17-element slope with the example RVE (native engine, no cross-check).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import h5py
import pytest
from macro_small import SMALL_MESH_TOML
from results_compare import differences

from workflows.run.checkpoint import check_restart, read_checkpoint, restart_checkpoint_path
from workflows.run.stop import STOPPED, RunStopped, StopRule, handling_signals
from workflows.scenes.slope.run import run_slope
from workflows.scenes.slope.scene import load_scene

SCENE = 'scene = "slope"\n' + SMALL_MESH_TOML
SCENE += '[material]\nrve = "example"\n[solver]\nengine = "native"\n[crosscheck]\nsample = 0\n'
STEPS = 6


def _cli(*args) -> list[str]:
    return [sys.executable, "-m", "workflows.cli", *args]


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("scene") / "small.toml"
    path.write_text(SCENE)
    return path


@pytest.fixture(scope="module")
def whole(scene_file, tmp_path_factory):
    """The uninterrupted run every stopped-and-resumed one is compared with."""
    out = tmp_path_factory.mktemp("whole") / "out"
    run_slope(_scene(scene_file), out_dir=out, progress=lambda line: None)
    return out


def _scene(path, steps=STEPS):
    return load_scene(path, {"loading.footing_steps": steps})


class Ticks:
    """A clock that advances one second per converged step (its progress line)."""

    def __init__(self):
        self.now = 0.0

    def __call__(self) -> float:
        return self.now

    def progress(self, line: str) -> None:
        if line.startswith("step "):
            self.now += 1.0


def test_a_wall_limit_stops_after_the_step_that_crosses_it_written_as_stopped(scene_file, tmp_path):
    out = tmp_path / "out"
    ticks = Ticks()
    rule = StopRule(2.5, clock=ticks)
    with pytest.raises(RunStopped) as info:
        run_slope(_scene(scene_file), out_dir=out, progress=ticks.progress, stop=rule)
    run = info.value.run
    assert [s.index for s in run.steps] == [0, 1, 2]  # step 2 crossed 2.5 s; no step 3
    assert str(info.value) == "stopped (wall limit 2.5 s) at step 2 of 6, load factor 0.333333"
    report = (out / "report.md").read_text()
    assert "**Status: STOPPED** (wall limit 2.5 s, after 3 s) at step 2 of 6" in report
    assert "FAILED" not in report and "failed" not in report.split("\n## ")[0]
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "STOPPED" and meta["failure"] is None
    assert meta["stopped"]["reason"] == "wall limit" and meta["stopped"]["step"] == 2
    with h5py.File(out / "results.h5") as f:
        assert f.attrs["status"] == "STOPPED" and len(f["steps"]) == 3
    assert (out / "von_mises.png").is_file() and (out / "newton.png").is_file()
    assert read_checkpoint(restart_checkpoint_path(out)).step == 2  # for --restart: the
    # restarts of a stopped run are bitwise the uninterrupted one in the two tests below


def test_sigterm_inside_a_step_abandons_it_keeps_the_steps_before_and_restart_is_bitwise(
    scene_file, whole, tmp_path, monkeypatch
):
    """SIGTERM while step 2 is being solved (raised from inside its Newton solve):
    step 2 is abandoned at once, steps 0-1 are written as STOPPED, and the restart
    (which solves step 2 from the start) equals the uninterrupted run bitwise."""
    import workflows.run.runner as runner

    solve, calls = runner.solve_increment, []

    def solve_with_sigterm(system, state, load, *args, **kwargs):
        calls.append(1)
        if len(calls) == 3:  # step 2
            signal.raise_signal(signal.SIGTERM)
        return solve(system, state, load, *args, **kwargs)

    monkeypatch.setattr(runner, "solve_increment", solve_with_sigterm)
    out, rule = tmp_path / "out", StopRule()
    with handling_signals(rule), pytest.raises(RunStopped) as info:
        run_slope(_scene(scene_file), out_dir=out, progress=lambda line: None, stop=rule)
    assert [s.index for s in info.value.run.steps] == [0, 1]
    stopped = json.loads((out / "run.json").read_text())["stopped"]
    assert stopped["signal"] == "SIGTERM" and stopped["abandoned"] and stopped["step"] == 1
    report = (out / "report.md").read_text()
    assert "**Status: STOPPED** (signal SIGTERM" in report
    assert "The step in progress (2) was abandoned." in report
    monkeypatch.setattr(runner, "solve_increment", solve)
    scene = _scene(scene_file)
    ckpt = read_checkpoint(restart_checkpoint_path(out))
    check_restart(ckpt, scene)
    run_slope(scene, out_dir=out, progress=lambda line: None, restart=ckpt)
    assert differences(whole / "results.h5", out / "results.h5") == []


def test_a_signal_in_a_step_abandons_it_and_between_steps_stops_at_the_next():
    rule = StopRule()
    rule.arm()  # a load step being solved, serially
    with pytest.raises(BaseException) as info:
        rule.on_signal(signal.SIGTERM)
    assert rule.abandoned(info.value)
    assert rule.record["reason"] == "signal" and rule.record["abandoned"]
    assert rule.record["signal"] == "SIGTERM"
    assert not rule.abandoned(KeyboardInterrupt())
    later = StopRule()
    later.arm()
    later.disarm()
    later.on_signal(signal.SIGTERM)  # while a step is committed: no exception
    assert later.due() and later.record["signal"] == "SIGTERM"
    assert "abandoned" not in later.record
    calm = StopRule(wall_limit=None)
    assert not calm.due() and calm.record is None
    on_ranks = StopRule()
    on_ranks.arm(comm=object())  # under MPI a signal never abandons a step
    on_ranks.on_signal(signal.SIGTERM)
    assert on_ranks.signal == "SIGTERM" and on_ranks.record is None


def test_sigterm_is_routed_to_the_rule_and_the_handler_put_back():
    before = signal.getsignal(signal.SIGTERM)
    rule = StopRule()
    with handling_signals(rule):
        signal.raise_signal(signal.SIGTERM)
        assert rule.signal == "SIGTERM"
    assert signal.getsignal(signal.SIGTERM) is before


def test_sigterm_stops_the_cli_run_written_exit_3_and_restart_is_bitwise(
    scene_file, whole, tmp_path
):
    """A real SIGTERM (as a scheduler sends) to ``twoscale run slope``: exit 3, the folder
    written with a STOPPED report, ``--restart --wall-limit 0`` rewrites it without a
    step, ``--restart`` finishes it bitwise as an uninterrupted run."""
    args = ["run", str(scene_file), "--set", f"loading.footing_steps={STEPS}"]
    out = tmp_path / "out"
    proc = subprocess.Popen(
        _cli(*args, "--out", str(out)), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        deadline = time.monotonic() + 120
        for line in proc.stdout:
            if line.startswith("step  1/"):
                proc.send_signal(signal.SIGTERM)
                break
            assert time.monotonic() < deadline, "step 1 never printed"
        rest = proc.stdout.read()
        code = proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert code == STOPPED, rest
    assert "Traceback" not in rest
    assert rest.strip().splitlines()[-1].startswith("twoscale: stopped (signal SIGTERM) at step")
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "STOPPED" and meta["stopped"]["signal"] == "SIGTERM"
    done = meta["stopped"]["step"]
    assert 1 <= done < STEPS
    assert "**Status: STOPPED** (signal SIGTERM" in (out / "report.md").read_text()
    # a kept record's outputs again, no step solved
    again = subprocess.run(
        _cli(*args, "--out", str(out), "--restart", "--wall-limit", "0"),
        capture_output=True,
        text=True,
    )
    assert again.returncode == STOPPED, again.stderr
    assert "step  " not in again.stdout.replace(f"steps 0..{done}", "")
    assert f"stopped (wall limit 0 s) at step {done} of {STEPS}" in again.stderr
    # and on to the end
    res = subprocess.run(
        _cli(*args, "--out", str(out), "--restart"), capture_output=True, text=True
    )
    assert res.returncode == 0, res.stderr
    assert f"resuming at step {done + 1}" in res.stdout
    assert differences(whole / "results.h5", out / "results.h5") == []


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["slope", "--wall-limit", "-1"], "--wall-limit: must be a finite number of seconds"),
        (["slope", "--wall-limit", "inf"], "--wall-limit: must be a finite number of seconds"),
        (["run", "footing", "--wall-limit", "60"], "--wall-limit: the footing scene keeps no"),
        (["run", "biaxial", "--wall-limit", "60"], "--wall-limit: the biaxial scene keeps no"),
    ],
)
def test_a_bad_or_unsupported_wall_limit_is_one_line_exit_2(args, message, tmp_path):
    res = subprocess.run(_cli(*args), capture_output=True, text=True, cwd=tmp_path)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], res.stderr
