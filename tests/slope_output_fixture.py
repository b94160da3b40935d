"""A small SlopeRun for the output tests: a 10x4 Q1 slope-shaped mesh, the
example RVE evaluated by the native engine at the F of a smooth displacement
field (real micro responses, no made-up stresses).

Only the energy norms, reactions and external loads are synthetic, since no
solver runs here; reactions balance the external loads exactly.
"""

from __future__ import annotations

import numpy as np
import skfem

from coupler.micro import make_engine
from coupler.provenance import provenance
from coupler.rve import example_rve_path, load_rve
from workflows.output.fields import _shape_gradients, shape_functions
from workflows.scenes.slope.data import SlopeRun, StepData

AREA = 15.0 * 12.0 + 9.0 * (12.0 + 6.0) / 2 + 6.0 * 6.0  # of slope_mesh() [m^2]
GAUSS = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) / np.sqrt(3.0)


def slope_mesh(nx: int = 10, ny: int = 4):
    """Nodes (n, 2) and CCW cells of a 30 m wide slope: crest y=12 (x<15), toe y=6 (x>24)."""
    m = skfem.MeshQuad.init_tensor(np.linspace(0.0, 30.0, nx + 1), np.linspace(0.0, 1.0, ny + 1))
    x, t = m.p[0], m.p[1]
    h = np.interp(x, [0.0, 15.0, 24.0, 30.0], [12.0, 12.0, 6.0, 6.0])
    nodes = np.column_stack([x, t * h])
    cells = m.t.T[:, [0, 3, 2, 1]]  # skfem: (0,0),(0,1),(1,1),(1,0) -> counter-clockwise
    return nodes, cells


def displacement_field(X: np.ndarray, amplitude: float) -> np.ndarray:
    """A smooth settlement bowl under x = 7 m plus a local dilation near (1.5, 10.5) [m].

    The dilation (about 3.6 % for amplitude 0.12) opens every RVE contact there,
    like the tension zone behind the footing.
    """
    x, y = X[:, 0], X[:, 1]
    dil = (
        0.3
        * amplitude
        * (X - [1.5, 10.5])
        * np.exp(-((x - 1.5) ** 2 + (y - 10.5) ** 2) / 8.0)[:, None]
    )
    uy = -amplitude * np.exp(-((x - 7.0) ** 2) / 18.0) * (y / 12.0)
    ux = 0.4 * amplitude * np.exp(-((x - 7.0) ** 2) / 18.0) * (y / 12.0) ** 2 * (x - 7.0) / 6.0
    return np.column_stack([ux, uy]) + dil


def gauss_F(nodes, cells, u) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-point reference coordinates (ne, 4, 2) and F = I + grad u (ne, 4, 2, 2)."""
    N = shape_functions(GAUSS)
    dN = _shape_gradients(GAUSS)  # (4 gauss, 4 nodes, 2)
    Xe, ue = nodes[cells], u[cells]
    Xg = np.einsum("ga,eai->egi", N, Xe)
    J = np.einsum("gak,eai->egik", dN, Xe)  # dX_i/dxi_k
    grad_xi = np.einsum("gak,eai->egik", dN, ue)  # du_i/dxi_k
    F = np.eye(2) + np.einsum("egik,egkJ->egiJ", grad_xi, np.linalg.inv(J))
    return Xg, F


def _boundary(nodes) -> dict:
    x, y = nodes[:, 0], nodes[:, 1]
    top = np.isclose(y, np.interp(x, [0.0, 15.0, 24.0, 30.0], [12.0, 12.0, 6.0, 6.0]))
    return {
        "bottom": np.flatnonzero(np.isclose(y, 0.0)),
        "left": np.flatnonzero(np.isclose(x, 0.0) & (y > 0)),
        "right": np.flatnonzero(np.isclose(x, 30.0) & (y > 0)),
        "footing": np.flatnonzero(top & (x > 2.9) & (x < 9.1)),
        "surface": np.flatnonzero(top),
    }


def _step(k, lam, nodes, cells, engine, bnd, amplitude) -> StepData:
    u = displacement_field(nodes, amplitude * lam)
    Xg, F = gauss_F(nodes, cells, u)
    res = engine.evaluate(F.reshape(-1, 2, 2), tangent=False)
    ext = np.zeros_like(nodes)
    ext[:, 1] = -2.5e3 * 9.81 * AREA / len(nodes)  # the weight, spread evenly
    ext[bnd["footing"], 1] += -1.0e5 * lam / len(bnd["footing"])
    reac = np.zeros_like(nodes)
    reac[bnd["bottom"]] = -ext.sum(axis=0) / len(bnd["bottom"])
    e = [1.0, 1e-2 * (1 + lam), (1e-2 * (1 + lam)) ** 2 * 3, ((1e-2 * (1 + lam)) ** 2 * 3) ** 2 * 3]
    return StepData(
        index=k,
        load_factor=lam,
        displacement=u,
        reactions=reac,
        external=ext,
        energy_norm=e,
        bodies={"footing": (0.001 * lam, -0.5 * amplitude * lam, -0.01 * lam)},
        F=F,
        P=res.first_piola.reshape(F.shape),
        contacts=res.contacts.reshape(F.shape[:2]),
        crosscheck_deviation=1e-12 * k if k else None,
        cuts=0,
        wall_time=0.1,
    )


def small_run(n_steps: int = 3, amplitude: float = 0.12) -> SlopeRun:
    """A SlopeRun with a gravity step and ``n_steps`` footing steps."""
    nodes, cells = slope_mesh()
    bnd = _boundary(nodes)
    rve = load_rve(example_rve_path())
    Xg, _ = gauss_F(nodes, cells, np.zeros_like(nodes))
    run = SlopeRun(
        nodes=nodes,
        cells=cells,
        gauss_points=Xg,
        boundary=bnd,
        footing={
            "x0": 3.0,
            "x1": 9.0,
            "load_x": 7.0,
            "force": -1.0e5,
            "centre": np.array([6.0, 12.0]),
        },
        rve_path=str(example_rve_path()),
        kn=rve.kn,
        rho=2.5e3,
        gravity=9.81,
        engine="native",
        scene={"name": "small test slope"},
        versions={"coupler": "test"},
        provenance=provenance(rve=example_rve_path(), argv=["twoscale", "slope", "--test"]),
        rve=rve,
        timings={"micro": 0.1, "assembly": 0.2, "solve": 0.05, "total": 0.5},
    )
    with make_engine("native", rve) as engine:
        lams = np.linspace(0.0, 1.0, n_steps + 1)
        run.steps = [
            _step(k, lam, nodes, cells, engine, bnd, amplitude) for k, lam in enumerate(lams)
        ]
    return run


def engine_factory():
    return make_engine("native", load_rve(example_rve_path()))
