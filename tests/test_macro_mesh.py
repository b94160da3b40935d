"""The slope mesh of docs/theory.md §6: 380 Q1 elements, footing nodes, boundary sets."""

import numpy as np
import pytest

from coupler.errors import InputError
from workflows.scenes.slope.mesh import SlopeDivisions, SlopeGeometry, slope_mesh


def _signed_areas(nodes, cells):
    x, y = nodes[cells, 0], nodes[cells, 1]
    return 0.5 * np.sum(x * np.roll(y, -1, 1) - np.roll(x, -1, 1) * y, axis=1)


def test_default_mesh_has_380_counter_clockwise_elements_covering_the_slope():
    sm = slope_mesh()
    assert sm.cells.shape == (380, 4)
    areas = _signed_areas(sm.nodes, sm.cells)
    assert areas.min() > 0.0
    assert areas.sum() == pytest.approx(75 * 10 + 35 * 20 + 0.5 * 20 * 20, rel=1e-13)
    # conforming: every interior facet shared by two elements, boundary = outline length
    facets = sm.mesh.boundary_facets()
    length = np.linalg.norm(np.diff(sm.mesh.p[:, sm.mesh.facets[:, facets]], axis=1), axis=0)
    outline = 75 + 10 + 20 + np.hypot(20, 20) + 35 + 30  # bottom, right, toe, face, crest, left
    assert length.sum() == pytest.approx(outline, rel=1e-13)


def test_footing_edges_and_load_point_are_nodes_on_the_crest():
    sm = slope_mesh()
    X = sm.nodes[sm.boundary["footing"]]
    assert np.all(X[:, 1] == 30.0)
    for x in (5.0, 20.5, 28.25):
        assert np.any(np.isclose(X[:, 0], x, rtol=0, atol=1e-12))
    assert X[:, 0].min() == pytest.approx(5.0) and X[:, 0].max() == pytest.approx(28.25)


def test_boundary_sets_lie_on_their_edges():
    sm = slope_mesh()
    X, b = sm.nodes, sm.boundary
    assert np.all(X[b["bottom"], 1] == 0.0) and len(b["bottom"]) == 33
    assert np.all(X[b["left"], 0] == 0.0) and len(b["left"]) == 16
    assert np.all(X[b["right"], 0] == 75.0) and len(b["right"]) == 6
    s = X[b["surface"]]
    on_top = np.isclose(s[:, 1], np.interp(s[:, 0], [0, 35, 55, 75], [30, 30, 10, 10]))
    assert np.all(on_top) and np.all(np.diff(s[:, 0]) > 0)


def test_bad_geometry_is_a_one_line_input_error():
    with pytest.raises(InputError, match="footing x0"):
        slope_mesh(SlopeGeometry(footing_x0=30.0))
    with pytest.raises(InputError, match="division"):
        slope_mesh(div=SlopeDivisions(crest=(1, 0, 1, 1)))


def test_meshes_past_1000_nodes_build_without_scikit_fem_warnings(tmp_path, caplog):
    """Every mesh the project builds hands MeshQuad C-contiguous arrays (the ones it
    would copy to, bitwise): no "Transforming over 1000 vertices" warning on stderr."""
    import logging

    from skfem import MeshQuad

    from coupler.macro.gmsh import read_gmsh, write_gmsh
    from coupler.macro.mesh import rectangle
    from workflows.scenes.footing.mesh import ground_mesh
    from workflows.scenes.slope.mesh import SlopeDivisions, SlopeGeometry, slope_mesh

    caplog.set_level(logging.WARNING, logger="skfem")
    box = rectangle(1.0, 2.0, 40, 40)
    write_gmsh(box, tmp_path / "box.msh")
    meshes = [
        box.mesh,
        ground_mesh(10.0, 5.0, 2.0, footing_columns=40, side_columns=20, rows=20).mesh,
        slope_mesh(SlopeGeometry(), SlopeDivisions((6, 20, 10, 8), 20, 10, 20)).mesh,
        read_gmsh(tmp_path / "box.msh").macro_mesh().mesh,
    ]
    assert all(m.p.shape[1] > 1000 for m in meshes)
    assert [r.getMessage() for r in caplog.records] == []
    old = MeshQuad(box.mesh.p.T.copy().T, box.mesh.t.T.copy().T)  # transposed views
    assert np.array_equal(old.p, box.mesh.p) and np.array_equal(old.t, box.mesh.t)
