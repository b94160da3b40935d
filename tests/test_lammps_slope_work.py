"""The LAMMPS slope does the README main job's work and no more: one LAMMPS instance
per pool thread for the run (``threads``, coupler/micro/pool.py), two LAMMPS commands
per Gauss-point evaluation (the box, ``run 0 post no``), one batched call per Newton
iteration and nothing from the run loop's per-step work (cross-check, commit,
rebalance, bookkeeping) on the run's engine.

The counts, not a timing, guard the main job's cost: a hook, a template line or a
per-step call that adds LAMMPS work fails here on any machine (the main job at
117222c issued 76062 commands for 38001 Gauss-point evaluations in
``twoscale slope --steps 2``, the same as at 23c5073).
"""

import threading

import numpy as np
import pytest
from macro_small import SMALL_MESH_TOML

from coupler.lammps.instance import RveInBox
from coupler.micro import make_engine
from coupler.micro.affine import lammps as lammps_engine
from coupler.parallel import gauss_point_threads
from coupler.rve import example_rve_path, load_rve
from workflows.scenes.slope.run import run_slope
from workflows.scenes.slope.scene import load_scene

pytestmark = pytest.mark.lammps

#: change_box to F's box, then ``run 0 post no`` (lammps_inputs/rve_box_2d.lmp, rve_run.lmp)
COMMANDS_PER_GAUSS_POINT = 2

SCENE = SMALL_MESH_TOML + (
    '[material]\nrve = "example"\n[loading]\nfooting_steps = 2\n[solver]\nengine = "lammps"\n'
)


def _counted_run(tmp_path, monkeypatch):
    lammps = pytest.importorskip("lammps")
    log = {"commands": 0, "starts": 0, "in_evaluate": 0, "gauss_points": 0, "batches": []}
    command = lammps.lammps.command
    lock = threading.Lock()  # the pool's threads count too

    def counted_command(self, cmd):
        with lock:
            log["commands"] += 1
        return command(self, cmd)

    start = RveInBox.start

    def counted_start(self):
        log["starts"] += 1
        return start(self)

    evaluate = lammps_engine.LammpsEngine.evaluate

    def counted_evaluate(self, F, *, tangent=True):
        before = log["commands"]
        res = evaluate(self, F, tangent=tangent)
        log["in_evaluate"] += log["commands"] - before
        log["gauss_points"] += len(np.asarray(F).reshape(-1, 2, 2))
        log["batches"].append((len(np.asarray(F).reshape(-1, 2, 2)), tangent))
        return res

    monkeypatch.setattr(lammps.lammps, "command", counted_command)
    monkeypatch.setattr(RveInBox, "start", counted_start)
    monkeypatch.setattr(lammps_engine.LammpsEngine, "evaluate", counted_evaluate)
    scene = tmp_path / "s.toml"
    scene.write_text(SCENE)
    run = run_slope(load_scene(scene), out_dir=None, progress=lambda line: None)
    return run, log


def _commands_of_one_start() -> int:
    """LAMMPS commands of a fresh LAMMPS engine's start (the RVE's setup), not counting
    its first evaluation."""
    import lammps

    log = {"commands": 0}
    command = lammps.lammps.command

    def counted_command(self, cmd):
        log["commands"] += 1
        return command(self, cmd)

    lammps.lammps.command = counted_command
    try:
        with make_engine("lammps", load_rve(example_rve_path()), threads=1) as engine:
            engine.evaluate(np.eye(2)[None], tangent=False)
    finally:
        lammps.lammps.command = command
    return log["commands"] - COMMANDS_PER_GAUSS_POINT


def test_the_lammps_slope_issues_two_commands_per_gauss_point_and_starts_once(
    tmp_path, monkeypatch
):
    pytest.importorskip("lammps")
    one_start = _commands_of_one_start()
    run, log = _counted_run(tmp_path, monkeypatch)
    assert run.failure is None and len(run.steps) == 3
    # one instance per pool thread for the whole run: no restart per step, batch or hook
    threads = gauss_point_threads()
    assert log["starts"] == threads
    # every command inside an evaluation is a Gauss point's own, but the setup of the
    # pool's helpers, made on the first batch
    helpers = (threads - 1) * one_start
    assert log["in_evaluate"] == COMMANDS_PER_GAUSS_POINT * log["gauss_points"] + helpers
    # outside the evaluations only the one setup: nothing per step (the cross-check's
    # partner is the native engine; commit and rebalance do not reach LAMMPS)
    setup = log["commands"] - log["in_evaluate"]
    assert setup == one_start > 0
    # the solver's batches: the reference state, one per Newton iteration, the last
    # (closing) one without the tangent; the only other call is the scene's P at F = I
    n_gauss = 4 * len(run.cells)
    iterations = sum(len(s.energy_norm) for s in run.steps)
    solver = [b for b in log["batches"] if b[0] == n_gauss]
    assert solver == [(n_gauss, True)] * iterations + [(n_gauss, False)]
    assert len(log["batches"]) == len(solver) + 1  # P(I): the confining traction (problem.py)
    assert run.evaluations == {"tangent": iterations * n_gauss, "stress": n_gauss}
