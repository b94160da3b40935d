"""The biaxial scene (workflows/scenes/biaxial): a scene-level patch test of the chain
mesh -> F -> engine -> P, against the material-point driver and ``twoscale rve eval``."""

import json
from pathlib import Path

import numpy as np
import pytest

from coupler.macro.gmsh import read_gmsh
from coupler.macro.material_point import mixed_path
from coupler.macro.mesh import rectangle
from coupler.macro.newton import NewtonSettings, solve_increment
from coupler.micro import make_engine
from coupler.rve import RVE, example_rve_path, load_rve, save_rve
from workflows.cli import main
from workflows.scenes.biaxial.problem import biaxial_problem, specimen_average

GMSH = Path(__file__).parent / "data" / "specimen_v41.msh"


def triangular_lattice(nx=4, ny=4, a=1.0, R=0.505, kn=1.0e3) -> RVE:
    """Equal discs on a triangular lattice, rows along x: its response has the mirror
    symmetry x -> -x, so P_12 = 0 under a diagonal F."""
    X = [((i + 0.5 * (j % 2)) * a, j * a * np.sqrt(3) / 2) for j in range(ny) for i in range(nx)]
    return RVE(np.array(X), np.full(nx * ny, R), np.diag([nx * a, ny * a * np.sqrt(3) / 2]), kn)


def _solve(problem, engine):
    system = problem.system(engine)
    state = system.evaluate(np.zeros(system.n_unknowns), problem.initial_load())
    states = []
    for _, load in problem.load_steps():
        state = solve_increment(system, state, load, NewtonSettings(tolerance=1e-24)).state
        states.append(state)
    return system, states


MESHES = {
    "rectangle": lambda: rectangle(1.0, 2.0, 2, 4),
    "gmsh": lambda: read_gmsh(GMSH).macro_mesh(),
}


@pytest.mark.parametrize("mesh", sorted(MESHES))
def test_specimen_deforms_homogeneously_as_the_material_point(mesh):
    rve = triangular_lattice()
    engine = make_engine("native", rve)
    P0 = engine.evaluate(np.eye(2), tangent=False).first_piola[0]
    problem = biaxial_problem(MESHES[mesh](), strain=0.03, steps=3)
    system, states = _solve(problem, engine)
    assert len(states) == 3
    F_path = []
    for state in states:
        F = state.response.F.reshape(-1, 2, 2)
        assert np.abs(F - F[0]).max() < 1e-12  # homogeneous
        F_path.append(F[0])
    F_path = np.array(F_path)
    assert np.allclose(F_path[-1, 1], [0.0, 0.97], rtol=0, atol=1e-14)  # the platen's strain
    # the same path at one material point: F_yy prescribed, P_11, P_12 held at the traction
    point = mixed_path(make_engine("native", rve), F_path, [(0, 0), (0, 1)], P0,
                       measure="first_piola")  # fmt: skip
    assert point.completed and np.abs(point.F - F_path).max() < 1e-12


def test_every_gauss_point_stress_is_rve_eval_at_its_deformation(tmp_path, capsys):
    """The whole chain: ``twoscale run FILE`` writes results.h5; P at every Gauss point
    of every step equals ``twoscale rve eval`` at the same F to 1e-10."""
    import h5py

    rve_file = save_rve(triangular_lattice(), tmp_path / "lattice.h5")
    scene = tmp_path / "biaxial.toml"
    scene.write_text(
        'scene = "biaxial"\n[mesh]\nnx = 2\nny = 4\n'
        f'[material]\nrve = "{rve_file}"\nkn = 1.0e3\n[loading]\nsteps = 2\nstrain = 0.02\n'
    )
    assert main(["run", str(scene), "--out", str(tmp_path / "out")]) == 0
    capsys.readouterr()
    with h5py.File(tmp_path / "out" / "results.h5") as f:
        groups = list(f["index/group"].asstr()[()])
        F = np.concatenate([f[f"steps/{g}/F"][()].reshape(-1, 2, 2) for g in groups])
        P = np.concatenate([f[f"steps/{g}/P"][()].reshape(-1, 2, 2) for g in groups])
    assert len(F) == 2 * 32 and np.abs(F - F[-1]).max() > 1e-3  # two steps, 32 points each
    np.save(tmp_path / "F.npy", F.reshape(len(F), 4))
    assert main(["rve", "eval", str(rve_file), "--kn", "1e3", "--F-file", str(tmp_path / "F.npy"),
                 "--no-tangent"]) == 0  # fmt: skip
    P_eval = np.array([json.loads(x)["P"] for x in capsys.readouterr().out.splitlines()])
    assert np.abs(P_eval - P).max() <= 1e-10 * np.abs(P).max()


def test_a_general_rve_is_inhomogeneous_but_its_average_stays_close_to_the_point():
    """The 70-disc example couples normal strain to shear stress, which frictionless
    platens cannot carry: F varies over the specimen, the specimen average stays
    within 1e-3 of the material point (documented in docs/scenes.md)."""
    engine = make_engine("native", load_rve(example_rve_path()))
    P0 = engine.evaluate(np.eye(2), tangent=False).first_piola[0]
    problem = biaxial_problem(rectangle(1.0, 2.0, 2, 4), strain=0.02, steps=2)
    system, states = _solve(problem, engine)
    F = states[-1].response.F.reshape(-1, 2, 2)
    spread = np.abs(F - F.mean(axis=0)).max()
    assert 1e-6 < spread < 1e-3
    Fb, _, _ = specimen_average(system.gg.weight, F, states[-1].response.P)
    path = np.tile(np.eye(2), (3, 1, 1))
    path[:, 1, 1] = [1.0, 0.99, 0.98]
    point = mixed_path(make_engine("native", load_rve(example_rve_path())), path,
                       [(0, 0), (0, 1)], P0, measure="first_piola")  # fmt: skip
    assert np.abs(point.F[-1] - Fb).max() < 1e-3


def test_biaxial_scene_on_the_gmsh_specimen_writes_its_files(tmp_path):
    """The shipped scene on a gmsh mesh with the lattice RVE (examples as tests): the
    outputs carry the patch test, results.h5 holds every Gauss point's F and P."""
    import h5py

    from workflows.scenes.biaxial import load_scene

    rve_file = save_rve(triangular_lattice(), tmp_path / "lattice.h5")
    scene = load_scene(None, {"mesh.file": str(GMSH), "material.rve": str(rve_file),
                              "material.kn": 1.0e3, "loading.steps": 2,
                              "loading.strain": 0.02})  # fmt: skip
    run, analysis = scene.run(out_dir=tmp_path / "out", progress=lambda line: None)
    assert run.failure is None and analysis.point.completed
    assert analysis.spread.max() < 1e-12 and analysis.deviation < 1e-12
    out = tmp_path / "out"
    for name in ("results.h5", "curves.csv", "biaxial.png", "run.json", "report.md"):
        assert (out / name).is_file(), name
    with h5py.File(out / "results.h5") as f:
        F = f["steps/001/F"][()]
        assert F.shape == (6, 4, 2, 2) and abs(F[..., 1, 1] - 0.98).max() < 1e-14
    assert json.loads((out / "run.json").read_text())["biaxial"]["F_spread_max"] < 1e-12
    assert "largest spread of F" in (out / "report.md").read_text()


def test_a_gmsh_specimen_without_a_needed_group_is_one_line(tmp_path):
    """The scene's gmsh mesh must carry the physical groups its problem needs
    (``SolverScene.gmsh_mesh``): a missing one is named in one line."""
    from dataclasses import replace

    from coupler.errors import InputError
    from coupler.macro.gmsh import write_gmsh
    from workflows.scenes.biaxial import load_scene

    m = read_gmsh(GMSH).macro_mesh()
    sets = {k: v for k, v in m.node_sets.items() if k != "top"}
    facets = {k: v for k, v in m.facet_sets.items() if k != "top"}
    write_gmsh(replace(m, node_sets=sets, facet_sets=facets), tmp_path / "no_top.msh")
    with pytest.raises(InputError, match="mesh.file: no physical group 'top'"):
        load_scene(None, {"mesh.file": str(tmp_path / "no_top.msh")})


@pytest.mark.parametrize("mesh", ["rectangle", "gmsh"])
@pytest.mark.parametrize("cuts, start", [(8, False), (0, True)])
def test_a_failed_first_step_is_written_with_its_limit_state(tmp_path, mesh, cuts, start):
    """90 % axial strain in one step fails: the run is written with its limit state, a cut
    sub-increment's or (no cuts) the reference state, as every scene's (one writer path)."""
    from coupler.errors import ConvergenceError
    from workflows.output.results import read_results
    from workflows.scenes.biaxial import load_scene

    overrides = {"loading.strain": 0.9, "loading.steps": 1, "solver.max_cuts": cuts}
    if mesh == "gmsh":
        overrides["mesh.file"] = str(GMSH)
    out = tmp_path / "out"
    with pytest.raises(ConvergenceError):
        load_scene(None, overrides).run(out_dir=out, progress=lambda line: None)
    run = read_results(out / "results.h5")
    failure = json.loads((out / "run.json").read_text())["failure"]
    assert [s.limit_state for s in run.steps] == [True] and failure["limit_state_step"] == 0
    assert failure.get("limit_state_start", False) is start
    assert (run.steps[0].load["platen"] == 0.0) is start
    assert (out / "curves.csv").is_file() and (out / "biaxial.png").is_file()
