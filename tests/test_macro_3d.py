"""The macro core in 3D (docs/3d.md): hexahedral Q1 elements with 2x2x2 Gauss points and a
3D affine RVE of spheres (native kernel), against central differences, a patch test,
objectivity under a finite 3D rotation and Newton's quadratic convergence; rigid bodies
with the exact rotation-vector map; the XDMF and results.h5 writers on a 3D record."""

import json

import numpy as np
import pytest
import scipy.sparse as sp
from central_differences import jacobian
from skfem import MeshHex

from coupler.errors import InputError
from coupler.macro.assembly import (
    element_dofs,
    hexahedral_element_stiffness,
    internal_force,
    stiffness,
)
from coupler.macro.constraints import Fixed, prescribed_displacement, roller
from coupler.macro.kinematics import deformation_gradient, gauss_gradients
from coupler.macro.loads import BodyForce, Confining, confining_load
from coupler.macro.mesh import MacroMesh, box
from coupler.macro.newton import NewtonSettings, solve_increment
from coupler.macro.problem import MacroProblem
from coupler.macro.rigid import COMPONENTS_3D, RigidBody
from coupler.macro.schedule import LoadState, Stage
from coupler.macro.system import MacroSystem
from coupler.micro.affine.native import NativeEngine
from rve_gen.packing import generate_rve, save_generated

#: a homogeneous compression with shear, det F ~ 0.98
F0 = np.array([[0.995, 0.004, 0.002], [-0.003, 0.990, 0.001], [0.002, -0.001, 0.993]])
I3 = np.eye(3)


@pytest.fixture(scope="module")
def engine(tmp_path_factory):
    """A jammed periodic packing of 64 spheres at p0 = 1e5 Pa (LAMMPS, ~10 s), written to
    and read back from a tmp file (the 3D RVE file path)."""
    from coupler.rve import load_rve

    rve = generate_rve(64, seed=1, dimension=3)
    path = save_generated(rve, tmp_path_factory.mktemp("rve3d") / "spheres64.h5")
    return NativeEngine(load_rve(path))


def _distorted_box() -> MacroMesh:
    """3 x 2 x 2 hexahedra of a 1.2 x 0.8 x 1.0 m box, the two interior nodes moved."""
    m = box((1.2, 0.8, 1.0), (3, 2, 2))
    p = m.mesh.p.copy()
    inner = np.setdiff1d(np.arange(p.shape[1]), m.mesh.boundary_nodes())
    assert len(inner) == 2
    p[:, inner] += np.random.default_rng(7).uniform(-0.08, 0.08, (3, len(inner)))
    return MacroMesh(MeshHex(p, m.mesh.t), m.node_sets)


def test_hexahedral_gauss_data_is_2x2x2_and_integrates_the_volume():
    mesh = _distorted_box()
    gg = gauss_gradients(mesh.mesh)
    assert gg.dimension == 3 and gg.shape == (12, 8) and gg.grad.shape == (12, 8, 8, 3)
    assert np.all(gg.weight > 0.0)
    assert abs(gg.weight.sum() - 1.2 * 0.8 * 1.0) < 1e-14
    # affine fields: F exact at every Gauss point of the distorted mesh
    X = mesh.nodes
    F = deformation_gradient(gg, X @ (F0 - I3).T)
    assert np.abs(F - F0).max() < 1e-14


def test_two_step_3d_tangent_equals_the_one_einsum_of_21_to_round_off():
    """The 3D element tangents (two batched products) against the 2D path's one einsum of
    (21) on the distorted box with a random (unsymmetric) A: entry by entry within the
    reordered-summation bound 2 gamma_n sum |dN_a A dN_b w|, n = 8 Gauss points x 3 x 3
    terms + 4 products + 8 elements at a node (gamma_n = n eps / (1 - n eps))."""
    gg = gauss_gradients(_distorted_box().mesh)
    A = np.random.default_rng(11).standard_normal(gg.shape + (3,) * 4)
    ne = len(gg.cells)
    Ke_ref = np.einsum("eqaJ,eqiJkL,eqbL,eq->eaibk", gg.grad, A, gg.grad, gg.weight)
    Ke = hexahedral_element_stiffness(gg.grad, A, gg.weight)
    assert Ke.shape == Ke_ref.shape == (ne, 8, 3, 8, 3)
    g = np.abs(gg.grad)
    Ke_abs = np.einsum("eqaJ,eqiJkL,eqbL,eq->eaibk", g, np.abs(A), g, gg.weight)
    n = 8 * 3 * 3 + 4 + 8
    gamma = n * np.finfo(float).eps / (1 - n * np.finfo(float).eps)
    assert np.all(np.abs(Ke - Ke_ref) <= 2 * gamma * Ke_abs)
    # the global matrix: stiffness() on the 3D path against the einsum's, assembled alike
    dofs = element_dofs(gg)
    rows = np.broadcast_to(dofs[:, :, None], (ne, 24, 24)).ravel()
    cols = np.broadcast_to(dofs[:, None, :], (ne, 24, 24)).ravel()

    def assembled(Ke):
        return sp.csr_matrix((Ke.ravel(), (rows, cols)), shape=(108, 108)).toarray()

    K = stiffness(gg, A).toarray()
    assert np.all(np.abs(K - assembled(Ke_ref)) <= 2 * gamma * assembled(Ke_abs))


@pytest.mark.lammps  # the fixture packs the RVE with LAMMPS
def test_assembled_3d_tangent_matches_central_differences_of_the_internal_force(engine):
    mesh = _distorted_box()
    gg = gauss_gradients(mesh.mesh)
    rng = np.random.default_rng(3)
    u0 = mesh.nodes @ (F0 - I3).T + 2e-3 * rng.standard_normal(mesh.nodes.shape)

    def force(u_flat):
        F = deformation_gradient(gg, u_flat.reshape(-1, 3))
        P = engine.evaluate(F.reshape(-1, 3, 3), tangent=False).first_piola
        return internal_force(gg, P.reshape(F.shape)).ravel()

    F = deformation_gradient(gg, u0)
    A = engine.evaluate(F.reshape(-1, 3, 3)).tangent.reshape(gg.shape + (3,) * 4)
    K = stiffness(gg, A).toarray()
    assert K.shape == (3 * 36, 3 * 36)
    K_fd = jacobian(force, u0.ravel(), 1e-7)
    assert np.abs(K - K_fd).max() < 1e-6 * np.abs(K).max()
    assert np.abs(K - K.T).max() < 1e-10 * np.abs(K).max()


def _compression(mesh: MacroMesh, *, rho=2.5e3, strain=0.01, steps=2) -> MacroProblem:
    """Rollers on three faces (x, y, z), the top pushed down by ``strain`` of the height,
    gravity in -z and the confining traction P(I) N on the whole boundary."""
    height = 1.0
    return MacroProblem(
        mesh=mesh,
        constraints=[
            roller("bottom", "z"),
            roller("left", "x"),
            roller("front", "y"),
            prescribed_displacement("top", (0.0, 0.0, -strain * height), "platen", ["z"]),
        ],
        loads=[Confining(), BodyForce(rho, (0.0, 0.0, -9.81), "gravity")],
        stages=[Stage("gravity", 1, {"gravity": 1.0}), Stage("compress", steps, {"platen": 1.0})],
    )


@pytest.mark.lammps
def test_reduced_3d_tangent_with_rollers_platen_and_loads_matches_central_differences(engine):
    system = _compression(_distorted_box()).system(engine)
    load = LoadState(gravity=1.0, platen=0.5)
    rng = np.random.default_rng(5)
    z = 1e-3 * rng.standard_normal(system.n_unknowns)
    K = system.evaluate(z, load).K.toarray()
    K_fd = jacobian(lambda zz: system.evaluate(zz, load, tangent=False).R, z, 1e-7)
    assert np.abs(K - K_fd).max() < 1e-6 * np.abs(K).max()


@pytest.mark.lammps
def test_3d_patch_test_homogeneous_F_at_every_gauss_point(engine):
    mesh = _distorted_box()
    gg = gauss_gradients(mesh.mesh)
    X, edge = mesh.nodes, mesh.mesh.boundary_nodes()
    system = MacroSystem(gg, engine, [Fixed(edge, None, X[edge] @ (F0 - I3).T)], [])
    assert system.n_unknowns == 6  # the two interior nodes
    state = system.evaluate(np.zeros(system.n_unknowns), LoadState())
    res = solve_increment(system, state, LoadState(), NewtonSettings())
    u, F = res.state.response.u, res.state.response.F
    assert np.abs(u - X @ (F0 - I3).T).max() < 1e-14
    assert np.abs(F - F0).max() < 1e-14
    P = res.state.response.P
    assert np.abs(P - P[0, 0]).max() < 1e-12 * np.abs(P).max()
    scale = np.abs(res.state.r_full).max()
    inner = np.setdiff1d(np.arange(len(X)), edge)
    assert np.abs(res.state.r_full[inner]).max() < 1e-13 * scale
    # the boundary forces of a uniform P are the traction P N on the hexahedra's faces
    assert np.abs(res.state.r_full - confining_load(mesh.mesh, P[0, 0])).max() < 1e-13 * scale


def _rotation(angle: float, axis) -> np.ndarray:
    """Rodrigues' rotation by ``angle`` [rad] about ``axis``."""
    n = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    W = np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])
    return I3 + np.sin(angle) * W + (1.0 - np.cos(angle)) * W @ W


@pytest.mark.lammps
def test_superposed_rigid_rotation_turns_P_by_R(engine):
    """Boundary data x = R x0 on every boundary node (x0 a non-homogeneous compression):
    the solution is the rotated one, F -> R F and P -> R P at every Gauss point."""
    mesh = _distorted_box()
    gg = gauss_gradients(mesh.mesh)
    X, edge = mesh.nodes, mesh.mesh.boundary_nodes()
    bulge = 2e-3 * np.sin(np.pi * X[:, [2]]) * np.c_[X[:, 0] - 0.6, X[:, 1] - 0.4, 0 * X[:, 0]]
    x0 = X @ F0.T + bulge
    R = _rotation(0.7, (1.0, 2.0, 3.0))
    out = {}
    for name, Q in (("plain", I3), ("rotated", R)):
        u_b = (x0 @ Q.T - X)[edge]
        system = MacroSystem(gg, engine, [Fixed(edge, None, u_b)], [])
        guess = (X @ (Q @ F0).T - X).ravel()[system.free_dofs]  # the interior moved along
        state = system.evaluate(guess, LoadState())
        out[name] = solve_increment(system, state, LoadState(), NewtonSettings()).state
    a, b = out["plain"].response, out["rotated"].response
    assert np.abs(a.F - F0).max() > 1e-3  # not a patch test
    assert np.abs(b.F - R @ a.F).max() < 1e-12
    assert np.abs(b.P - R @ a.P).max() < 1e-12 * np.abs(a.P).max()
    f = out["plain"].r_full
    assert np.abs(out["rotated"].r_full - f @ R.T).max() < 1e-12 * np.abs(f).max()


@pytest.mark.lammps
def test_newton_converges_quadratically_on_a_confined_3d_compression(engine):
    """Gravity, then 0.1 % axial strain in two steps.  (At 1 % this 64-sphere RVE loses
    half its contacts and Newton needs 7-8 iterations, quadratic only at the end.)"""
    problem = _compression(box((1.0, 1.0, 1.0), (2, 2, 2)), rho=1e3, strain=1e-3)
    system = problem.system(engine)
    state = system.evaluate(np.zeros(system.n_unknowns), problem.initial_load())
    assert np.abs(state.R).max() < 1e-12 * system.force_scale(state)  # P(I) N balances u = 0
    settings = NewtonSettings()
    for _stage, load in problem.load_steps():
        res = solve_increment(system, state, load, settings)
        e = res.energy_norm
        assert res.cuts == 0 and e[-1] <= 1e-20 and len(e) <= 6, e
        pairs = [(a, b) for a, b in zip(e[1:], e[2:], strict=False) if a < 1e-2 and b > 1e-22]
        assert pairs, e
        for a, b in pairs:  # e_{k+1} ~ C e_k^2: the exponent roughly doubles
            assert np.log(b) / np.log(a) > 1.8, e
        state = res.state
    # the support forces balance the weight rho g V (the confining resultant on the
    # closed surface is zero): the bottom's carries it and the platen's push
    reactions = system.reactions(state).sum(axis=0)
    weight = 1e3 * 9.81 * 1.0
    assert np.abs(reactions[:2]).max() < 1e-9 * weight
    top = problem.mesh.node_set("top")
    bottom = problem.mesh.node_set("bottom")
    assert abs(reactions[2] - weight) < 1e-9 * weight
    assert np.abs(state.R).max() < 1e-9 * weight
    platen = state.r_full[top, 2].sum()  # the support force on the body: down
    assert platen < 0.0 and abs(state.r_full[bottom, 2].sum() + platen - weight) < 1e-9 * weight
    assert np.all(state.response.F[..., 2, 2] < 1.0)


@pytest.mark.lammps
def test_3d_refuses_clearly_what_is_2d_only_or_wrong(engine):
    mesh = box((1.0, 1.0, 1.0), (1, 1, 1))
    body = RigidBody("plate", "top", prescribed={"theta": 0.1})  # the 2D rotation
    problem = MacroProblem(mesh, [roller("bottom", "z"), body], [], [Stage("s", 1, {})])
    with pytest.raises(InputError, match="no component 'theta' in 3D"):
        problem.system(engine)
    with pytest.raises(InputError, match="B-bar .* is 2D only"):
        gauss_gradients(mesh.mesh, bbar=True)
    with pytest.raises(ValueError, match="3 components on a 3D mesh, got 2"):
        MacroProblem(mesh, [], [BodyForce(1.0, (0.0, -9.81))], []).nodal_loads(engine)
    from coupler.rve import example_rve_path, load_rve

    with pytest.raises(InputError, match="a 2D material law .* on a 3D mesh"):
        MacroSystem(gauss_gradients(mesh.mesh), NativeEngine(load_rve(example_rve_path())))


def _run_record(engine):
    """A hand-built 3D run record (workflows/run/data.py) of one step on the distorted
    box: a perturbed compression u, its F, P and contacts, a rigid body's motion and load."""
    from workflows.run.data import Run, StepData

    mesh = _distorted_box()
    gg = gauss_gradients(mesh.mesh)
    X, cells = mesh.nodes, mesh.cells
    rng = np.random.default_rng(9)
    u = X @ (F0 - I3).T + 2e-3 * rng.standard_normal(X.shape)
    F = deformation_gradient(gg, u)
    res = engine.evaluate(F.reshape(-1, 3, 3), tangent=False)
    P, contacts = res.first_piola.reshape(F.shape), res.contacts.reshape(gg.shape)
    f = internal_force(gg, P)
    q, Q = (0.0, 0.0, -1e-3, 0.01, 0.0, 0.0), (1.0, 2.0, 3.0, 0.1, 0.2, 0.3)
    step = StepData(0, 1.0, u, f, 0 * u, [1.0, 1e-3], {"platen": q}, F, P, contacts)
    step.body_loads = {"platen": Q}
    sets = {k: np.asarray(v) for k, v in mesh.node_sets.items()}
    run = Run(X, cells, gg.points, sets, "", engine.rve.kn, "native", kind="cube", steps=[step])
    return run, gg


@pytest.mark.lammps
def test_3d_xdmf_writes_hexahedra_in_vtk_order_and_the_3d_fields(engine, tmp_path):
    """The XDMF writer on a hexahedral run (docs/3d.md): VTK's corner order, XYZ
    geometry, 8 Gauss points per cell, the 3D fields as they are; the Gauss-point
    displacement (trilinear inversion in workflows/output/fields.py) against scikit-fem's
    own shape functions, and the L2 projection reproducing a Q1 field."""
    import xml.etree.ElementTree as ET

    import h5py

    from workflows.output.fields import gauss_displacement, nodal_projection
    from workflows.output.results import step_key
    from workflows.output.xdmf import write_xdmf

    run, gg = _run_record(engine)
    X, cells = run.nodes, run.cells
    (step,) = run.steps
    u, F, P = step.displacement, step.F, step.P
    rng = np.random.default_rng(10)

    at_gauss = np.einsum("eqa,eai->eqi", gg.value, u[cells])
    assert np.abs(gauss_displacement(run, u) - at_gauss).max() < 1e-15
    phi = rng.standard_normal(len(X))
    values = np.einsum("eqa,ea->eq", gg.value, phi[cells])
    assert np.abs(nodal_projection(run, values) - phi).max() < 1e-12

    write_xdmf(tmp_path, run)
    with h5py.File(tmp_path / "cube.h5", "r") as f:
        vtk = f["/mesh/cells"][()]
        s = "/steps/" + step_key(0, 0)
        assert np.array_equal(f[f"{s}/point/displacement"][()], u)
        assert np.array_equal(f[f"{s}/gauss/F"][()], F.reshape(-1, 9))
        assert np.array_equal(f[f"{s}/gauss/P"][()], P.reshape(-1, 9))
        assert np.abs(f[f"{s}/cell/P"][()] - P.mean(axis=1).reshape(-1, 9)).max() == 0.0
        assert np.abs(f[f"{s}/gauss/displacement"][()] - at_gauss.reshape(-1, 3)).max() < 1e-15
        assert f["/gauss/points"].shape == (96, 3)
    # VTK's hexahedron: corners 0-3 one face in turn, 4-7 the opposite face over them,
    # right-handed; on the undistorted box's cells (parallelepipeds) exactly:
    c = box((1.2, 0.8, 1.0), (3, 2, 2)).nodes[vtk]
    a, b, h = c[:, 1] - c[:, 0], c[:, 3] - c[:, 0], c[:, 4] - c[:, 0]
    assert np.all(np.einsum("ei,ei->e", np.cross(a, b), h) > 0.0)
    assert np.abs(c[:, 2] - (c[:, 0] + a + b)).max() < 1e-15
    assert np.abs(c[:, 4:] - (c[:, :4] + h[:, None])).max() < 1e-15
    root = ET.parse(tmp_path / "cube.xdmf").getroot()
    topo, geo = root.find(".//Topology"), root.find(".//Geometry")
    assert (topo.get("TopologyType"), topo.get("NodesPerElement")) == ("Hexahedron", "8")
    assert geo.get("GeometryType") == "XYZ"
    gauss = ET.parse(tmp_path / "cube_gauss.xdmf").getroot()
    P_item = [a for a in gauss.iter("Attribute") if a.get("Name") == "P"][0]
    assert P_item.get("AttributeType") == "Tensor" and P_item[0].get("Dimensions") == "96 9"


@pytest.mark.parametrize(
    "psi", [(0.0, 0.0, 0.0), (1e-9, 0.0, 2e-9), (0.3, -0.2, 0.5), (1.2, 1.0, -0.9), (2.5, 1.0, 0.3)]
)
def test_rotation_vector_map_is_rodrigues_with_exact_derivatives(psi):
    """R(psi) against scipy's rotation vector; dR and d2R against central differences of
    the next lower derivative (|psi| across the series / closed-form switch at 2 rad)."""
    from scipy.spatial.transform import Rotation

    from coupler.macro.rotation3d import rotation_vector

    psi = np.asarray(psi)
    assert np.abs(rotation_vector(psi) - Rotation.from_rotvec(psi).as_matrix()).max() < 1e-15
    h = 1e-6
    for order in (1, 2):
        fd = np.stack(
            [
                (
                    rotation_vector(psi + h * I3[k], order - 1)
                    - rotation_vector(psi - h * I3[k], order - 1)
                )
                / (2 * h)
                for k in range(3)
            ],
            axis=-1,
        )
        assert np.abs(rotation_vector(psi, order) - fd).max() < 1e-9
    d2 = rotation_vector(psi, 2)
    assert np.abs(d2 - np.swapaxes(d2, -1, -2)).max() < 1e-15


def _platen_problem(prescribed: dict, force=None) -> MacroProblem:
    """The distorted box on rollers at the bottom, left and front, under P(I) N, with a
    rigid platen on its top face (``prescribed`` components under "platen"; a dead force
    ``force`` at an off-centre point of it)."""
    from coupler.macro.loads import RigidBodyForce

    loads = [Confining()]
    if force is not None:
        loads.append(RigidBodyForce("platen", np.asarray(force), np.array([0.9, 0.5, 1.1]), "push"))
    mesh = _distorted_box()
    top = mesh.node_set("top")
    return MacroProblem(
        mesh=mesh,
        constraints=[
            roller("bottom", "z"),
            roller(np.setdiff1d(mesh.node_set("left"), top), "x"),  # the top edges: on the platen
            roller(np.setdiff1d(mesh.node_set("front"), top), "y"),
            RigidBody("platen", "top", prescribed=prescribed, schedule="platen"),
        ],
        loads=loads,
        stages=[Stage("press", 1, {"platen": 1.0, "push": 1.0})],
    )


@pytest.mark.lammps
@pytest.mark.parametrize(
    "prescribed",
    [{"u_z": -2e-3}, {"u_z": -2e-3, "psi_z": 0.05}, {}],
    ids=["u_z-prescribed", "u_z-psi_z-prescribed", "force-control"],
)
def test_reduced_3d_tangent_with_a_rigid_platen_matches_central_differences(engine, prescribed):
    """Finite platen rotations (0.3 rad and more in z), off equilibrium: the (psi, psi)
    block of sum r . d2u/dpsi2 and the dead force's load stiffness make K_z = dR_z/dz."""
    system = _platen_problem(prescribed, force=(2e3, -1e3, -5e4)).system(engine)
    body = system.body("platen")
    assert len(body.free) == 6 - len(prescribed)
    load = LoadState(platen=1.0, push=1.0)
    rng = np.random.default_rng(2)
    z = 1e-3 * rng.standard_normal(system.n_unknowns)
    idx = system.body_unknowns["platen"]
    free = dict(zip(body.free, idx, strict=True))
    for c, value in ((3, 0.2), (4, -0.15), (5, 0.3)):  # finite rotations where free
        if c in free:
            z[free[c]] = value
    for c in (0, 1, 2):  # the pole moves with them (the top face stays near the mesh)
        if c in free:
            z[free[c]] = 1e-3 * rng.standard_normal()
    K = system.evaluate(z, load).K.toarray()
    K_fd = jacobian(lambda zz: system.evaluate(zz, load, tangent=False).R, z, 1e-7)
    assert np.abs(K - K_fd).max() < 1e-6 * np.abs(K).max()


@pytest.mark.lammps
def test_a_rigid_body_tying_the_whole_boundary_turns_the_body_exactly(engine):
    """Every boundary node on one rigid body, all six components prescribed (a finite
    rotation of 0.8 rad): the mesh follows exactly, F = R(psi) at every Gauss point,
    P = R P(I), and the body transmits no net force or moment."""
    from coupler.macro.rotation3d import rotation_vector

    mesh = _distorted_box()
    psi = np.array([0.4, -0.5, 0.5])
    q = dict(zip(COMPONENTS_3D, (1e-2, -2e-2, 3e-2, *psi), strict=True))
    body = RigidBody("all", mesh.mesh.boundary_nodes(), prescribed=q)
    problem = MacroProblem(mesh, [body], [], [Stage("turn", 1, {})])
    system = problem.system(engine)
    assert system.n_unknowns == 6
    state = system.evaluate(np.zeros(6), LoadState())
    ((_, load),) = problem.load_steps()
    state = solve_increment(system, state, load, NewtonSettings()).state
    R = rotation_vector(psi)
    P0 = engine.evaluate(I3, tangent=False).first_piola[0]
    assert np.abs(state.response.F - R).max() < 1e-14
    assert np.abs(state.response.P - R @ P0).max() < 1e-12 * np.abs(P0).max()
    Q = system.body_load(state, "all")
    assert np.abs(Q).max() < 1e-10 * np.abs(P0).max()


@pytest.mark.lammps
def test_newton_is_quadratic_with_a_tilting_3d_platen(engine):
    """The platen pushed down by 0.01 % of the height, free to tilt and slide under an
    eccentric dead force: quadratic convergence, and at equilibrium the platen transmits
    the dead force's generalised load in its free components.  (At 0.1 % some of this
    small RVE's contacts open and close within the iterations, and the order falls to
    about 1.7 at e ~ 1e-8 with the platen's rotations free or prescribed alike.)"""
    force = np.array([0.0, 0.0, -2e3])
    problem = _platen_problem({"u_z": -1e-4}, force=force)
    system = problem.system(engine)
    state = system.evaluate(np.zeros(system.n_unknowns), problem.initial_load())
    ((_, load),) = problem.load_steps()
    res = solve_increment(system, state, load, NewtonSettings())
    e = res.energy_norm
    assert res.cuts == 0 and e[-1] <= 1e-20 and len(e) <= 6, e
    pairs = [(a, b) for a, b in zip(e[1:], e[2:], strict=False) if a < 1e-2 and b > 1e-22]
    assert pairs, e
    for a, b in pairs:
        assert np.log(b) / np.log(a) > 1.8, e
    state = res.state
    body = system.body("platen")
    q = state.response.q["platen"]
    assert abs(q[3]) + abs(q[4]) > 1e-6  # it tilts
    Q = body.generalised_load(q, force, np.array([0.9, 0.5, 1.1]))
    transmitted = system.body_load(state, "platen")
    assert np.abs(transmitted[body.free] - Q[body.free]).max() < 1e-9 * np.abs(Q).max()


@pytest.mark.lammps
def test_3d_results_h5_round_trip_with_3d_units(engine, tmp_path):
    """results.h5 of a 3D run record: every array back bitwise, forces in N, kn in N/m,
    a rigid body's six components with their units, no dataset without units."""
    import h5py

    from coupler.units import datasets_without_units
    from workflows.output.results import read_results, write_results

    run, _ = _run_record(engine)
    path = write_results(tmp_path / "results.h5", run)
    back = read_results(path)
    (a,), (b,) = run.steps, back.steps
    for name in ("displacement", "reactions", "external", "F", "P", "contacts"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(back.nodes, run.nodes) and np.array_equal(back.cells, run.cells)
    assert np.array_equal(back.gauss_points, run.gauss_points)
    assert b.bodies == a.bodies and b.body_loads == a.body_loads
    assert datasets_without_units(path) == []
    with h5py.File(path, "r") as f:
        g = f["steps/000"]
        assert g["reactions"].attrs["units"] == "N" and g["P"].attrs["units"] == "Pa"
        assert g["platen"].attrs["units"] == "m,m,m,rad,rad,rad"
        assert g["platen_load"].attrs["units"] == "N,N,N,N m,N m,N m"
        assert json.loads(f.attrs["attribute_units"])["kn"] == "N/m"
        assert g["von_mises"].shape == (12, 8)


@pytest.mark.lammps
def test_the_python_example_of_docs_3d_runs(engine, monkeypatch, capsys):
    """docs/3d.md's example, with this module's RVE in place of its own packing."""
    import re
    from pathlib import Path

    import rve_gen.packing

    text = (Path(__file__).parents[1] / "docs" / "3d.md").read_text()
    (block,) = re.findall(r"```python\n(.*?)```", text, re.S)
    monkeypatch.setattr(rve_gen.packing, "generate_rve", lambda *a, **k: engine.rve)
    exec(compile(block, "docs/3d.md", "exec"), {})
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines[:3]] == ["gravity", "compress", "compress"]
    for line in lines[:3]:
        e = [float(v) for v in line.split(" ", 1)[1].strip("[]").split(",")]
        assert e[-1] <= 1e-20 and len(e) <= 6
    reactions = [float(v) for v in lines[3].strip("[]").split()]
    assert abs(reactions[2] - 9810.0) < 1e-8 * 9810.0 and max(map(abs, reactions[:2])) < 1e-6
