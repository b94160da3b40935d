"""Model only what the scene requires (issue 11 item 6): the tangent only where Newton
uses it, contact networks only for the Gauss points the scene draws, only the
outputs a scene lists."""

import numpy as np
from macro_small import SMALL_MESH_TOML

import workflows.run.runner
from coupler.micro import make_engine
from workflows.scenes.slope.run import run_slope
from workflows.scenes.slope.scene import load_scene

SCENE = SMALL_MESH_TOML + (
    '[material]\nrve = "example"\n[loading]\nfooting_steps = 2\n[solver]\nengine = "native"\n'
    "[crosscheck]\nsample = 0\n"
)


class _Counting:
    """Counts the engine's batched calls (tangent or not) and its contact networks."""

    def __init__(self, engine, log):
        self.engine, self.log = engine, log
        self.name, self.rve = engine.name, engine.rve

    def evaluate(self, F, *, tangent=True):
        F = np.asarray(F)
        if F.ndim == 3 and len(F) > 1:
            self.log.append(("evaluate", len(F), tangent))
        return self.engine.evaluate(F, tangent=tangent)

    def contacts(self, F):
        self.log.append(("contacts", 1, None))
        return self.engine.contacts(F)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.engine.close()


def _run(tmp_path, monkeypatch, text, out=True):
    log = []
    monkeypatch.setattr(
        workflows.run.runner,
        "make_engine",
        lambda name, rve: _Counting(make_engine(name, rve), log),
    )
    scene = tmp_path / "s.toml"
    scene.write_text(text)
    run = run_slope(load_scene(scene), out_dir=tmp_path / "out" if out else None,
                    progress=lambda line: None)  # fmt: skip
    return run, log


def test_the_last_closing_evaluation_asks_for_no_tangent(tmp_path, monkeypatch):
    run, log = _run(tmp_path, monkeypatch, SCENE, out=False)
    batches = [(n, t) for kind, n, t in log if kind == "evaluate"]
    n_gauss = 4 * len(run.cells)
    iterations = sum(len(s.energy_norm) for s in run.steps)
    # the reference state, then one batch per Newton iteration; only the last is P alone
    assert batches == [(n_gauss, True)] * iterations + [(n_gauss, False)]


def test_contact_networks_only_for_the_four_points_the_slope_draws(tmp_path, monkeypatch):
    run, log = _run(tmp_path, monkeypatch, SCENE)
    assert [k for k, _, _ in log].count("contacts") == 4
    assert (tmp_path / "out" / "von_mises.png").is_file()


def test_a_scene_that_lists_its_outputs_gets_those_alone(tmp_path, monkeypatch):
    from workflows.output.results import read_results
    from workflows.output.writer import write_all

    run, _ = _run(tmp_path, monkeypatch, SCENE)
    run = read_results(tmp_path / "out" / "results.h5")
    run.outputs = ["table2.md"]
    out = tmp_path / "few"
    log = []
    write_all(out, run, engine_factory=lambda: _Counting(make_engine("native", run.rve), log))
    assert sorted(p.name for p in out.iterdir()) == ["report.md", "results.h5", "run.json",
                                                     "table2.md"]  # fmt: skip
    assert log == []  # no figure, so no contact network
    report = (out / "report.md").read_text()
    assert "| A |" in report  # the points of interest are still listed
    assert "](von_mises.png)" not in report and "](newton.csv)" not in report  # not written
