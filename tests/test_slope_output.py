"""Tests of the slope outputs (workflows/output/writer.py and its pieces) on a
small slope-shaped mesh with real native-engine micro responses."""

from __future__ import annotations

import csv
import io
import json
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest
from slope_output_fixture import AREA, GAUSS, engine_factory, small_run

from coupler.citation import PAPER_ABSTRACT_START, RELATED_ARTICLE
from coupler.errors import InputError
from coupler.provenance import file_sha256
from coupler.rve import example_rve_path
from coupler.units import datasets_without_units
from workflows.output.fields import (
    gauss_displacement,
    local_coordinates,
    nodal_projection,
    shape_functions,
    von_mises_gauss,
)
from workflows.output.results import read_results, step_key
from workflows.output.rve_plot import cell_polygon, disc_copies, force_segments
from workflows.output.writer import main as slope_output_main
from workflows.output.writer import write_all
from workflows.output.xdmf import tensor9
from workflows.run.data import StepData
from workflows.scenes.slope import tables as slope_tables
from workflows.scenes.slope.figures import colour_norm, colour_ticks, label_offsets, magnification
from workflows.scenes.slope.points import points_of_interest
from workflows.scenes.slope.report import balance, flatten, mesh_area

EXPECTED = [
    "mesh_bc.png", "von_mises.png", "newton.png", "newton.csv", "newton.md", "table2.md",
    "slope.xdmf", "slope_gauss.xdmf", "slope.h5", "results.h5", "report.md", "run.json",
]  # fmt: skip


@pytest.fixture(scope="module")
def run():
    return small_run()


@pytest.fixture(scope="module")
def written(run, tmp_path_factory):
    out = tmp_path_factory.mktemp("slope_out")
    messages = []
    result = write_all(out, run, engine_factory=engine_factory, progress=messages.append)
    return out, result, messages


def test_write_all_writes_every_output_and_no_temporary_files(written):
    out, result, messages = written
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(EXPECTED)
    from workflows.scenes.slope.output import OUTPUT_NAMES  # the names a rerun may replace

    assert sorted(OUTPUT_NAMES) == sorted(EXPECTED)
    assert len(messages) == len(result["files"]) == len(EXPECTED) - 1  # slope.h5 with the xdmf
    for name in ("mesh_bc.png", "von_mises.png", "newton.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_write_all_rejects_a_run_without_steps(run, tmp_path):
    empty = type(run)(**{**run.__dict__, "steps": []})
    with pytest.raises(InputError, match="no load steps"):
        write_all(tmp_path, empty)


def test_every_written_dataset_has_a_unit(written):
    out, _, _ = written
    files = sorted(out.glob("*.h5"))
    assert [p.name for p in files] == ["results.h5", "slope.h5"]
    assert {p.name: datasets_without_units(p) for p in files} == {p.name: [] for p in files}
    with h5py.File(out / "results.h5") as f:
        step = f["steps"][next(iter(f["steps"]))]
        units = {name: step[name].attrs["units"] for name in ("P", "reactions", "F", "wall_time")}
        assert units == {"P": "Pa", "reactions": "N/m", "F": "1", "wall_time": "s"}
        assert f["rve/positions"].attrs["units"] == "m" and f["rve"].attrs["kn_units"] == "N/m^2"
        assert json.loads(f.attrs["attribute_units"])["footing_force"] == "N/m"


def test_results_h5_holds_the_contract_layout_and_values(written, run):
    out, _, _ = written
    with h5py.File(out / "results.h5", "r") as f:
        n, ne = len(run.nodes), len(run.cells)
        np.testing.assert_array_equal(f["/mesh/nodes"][()], run.nodes)
        np.testing.assert_array_equal(f["/mesh/cells"][()], run.cells)
        assert f["/mesh/gauss_points"].shape == (ne, 4, 2)
        np.testing.assert_array_equal(f["/mesh/boundary/footing"][()], run.boundary["footing"])
        keys = [f"{s.index:03d}" for s in run.steps]
        assert list(f["steps"]) == keys == sorted(keys)
        np.testing.assert_array_equal(f["/index/step"][()], [s.index for s in run.steps])
        np.testing.assert_array_equal(
            f["/index/load_factor"][()], [s.load_factor for s in run.steps]
        )
        assert [k.decode() for k in f["/index/group"][()]] == keys
        for st in run.steps:
            g = f[f"/steps/{st.index:03d}"]
            for name, shape in (("displacement", (n, 2)), ("reactions", (n, 2)),
                                ("external", (n, 2)), ("P", (ne, 4, 2, 2)), ("F", (ne, 4, 2, 2)),
                                ("contacts", (ne, 4))):  # fmt: skip
                assert g[name].shape == shape
                np.testing.assert_array_equal(g[name][()], getattr(st, name))
            assert g["load_factor"][()] == st.load_factor
            np.testing.assert_array_equal(g["energy_norm"][()], st.energy_norm)
            np.testing.assert_array_equal(g["footing"][()], st.bodies["footing"])
            dev = g["crosscheck_deviation"][()]
            assert (
                np.isnan(dev) if st.crosscheck_deviation is None else dev == st.crosscheck_deviation
            )
        assert f.attrs["kn"] == run.kn and f.attrs["engine"] == run.engine
        assert json.loads(f.attrs["versions"]) == run.versions
        assert f.attrs["footing_force"] == run.footing["force"]


def test_step_groups_sort_as_text_in_step_order():
    keys = [step_key(k, 20) for k in range(21)]
    assert keys[0] == "000" and keys[-1] == "020" and sorted(keys) == keys
    keys = [step_key(k, 1500) for k in (0, 9, 10, 999, 1000, 1500)]
    assert keys[0] == "0000" and sorted(keys) == keys


def test_results_h5_records_the_rve_by_hash_and_embeds_it(written, run):
    out, _, _ = written
    with h5py.File(out / "results.h5", "r") as f:
        assert f.attrs["rve_sha256"] == file_sha256(run.rve_path)
        assert f.attrs["rve_name"] == "coupler/data/example_rve.h5"
        np.testing.assert_array_equal(f["/rve/positions"][()], run.rve.positions)
        assert f["/rve"].attrs["kn"] == run.kn
        assert json.loads(f.attrs["provenance"])["git_commit"] == run.provenance["git_commit"]


def test_redraw_needs_only_results_h5(written, tmp_path):
    """The embedded RVE draws the RVE panels when the RVE file has gone."""
    out, _, _ = written
    back = read_results(out / "results.h5")
    back.rve_path = str(tmp_path / "gone.h5")
    write_all(tmp_path / "redraw", back)
    assert (tmp_path / "redraw" / "von_mises.png").is_file()


def _plane_von_mises(s):
    """sqrt(sxx^2 + syy^2 - sxx syy + 3 sxy^2): plane stress (s33 = 0), written out."""
    sxx, syy, sxy = s[..., 0, 0], s[..., 1, 1], 0.5 * (s[..., 0, 1] + s[..., 1, 0])
    return np.sqrt(sxx**2 + syy**2 - sxx * syy + 3 * sxy**2)


def test_von_mises_of_the_cauchy_stress_matches_the_written_out_formula(run):
    st = run.steps[-1]
    F, P = st.F, st.P
    sigma = np.einsum("egiJ,egkJ->egik", P, F) / np.linalg.det(F)[..., None, None]
    assert np.max(np.abs(sigma[..., 0, 1] - sigma[..., 1, 0])) < 1e-9 * np.abs(sigma).max()
    np.testing.assert_allclose(von_mises_gauss(st), _plane_von_mises(sigma), rtol=1e-12)


def _data_items(path):
    root = ET.parse(path).getroot()
    assert root.tag == "Xdmf" and root.get("Version") == "3.0"
    return root, root.findall(".//DataItem")


@pytest.mark.parametrize("name", ["slope.xdmf", "slope_gauss.xdmf"])
def test_xdmf_references_existing_datasets_with_their_shapes(written, name):
    out, _, _ = written
    root, items = _data_items(out / name)
    assert items
    with h5py.File(out / "slope.h5", "r") as f:
        for item in items:
            assert item.get("Format") == "HDF"
            file, key = item.text.strip().split(":")
            assert file == "slope.h5"
            dims = tuple(int(v) for v in item.get("Dimensions").split())
            assert f[key].shape == dims, key
            assert (item.get("NumberType") == "Int") == (f[key].dtype.kind == "i")


def _series(path):
    root, _ = _data_items(path)
    series = root.findall("./Domain/Grid")
    assert len(series) == 1 and series[0].get("CollectionType") == "Temporal"
    return series[0]


def test_xdmf_series_run_over_every_step_with_the_fields(written, run):
    out, _, _ = written
    mesh, gauss = _series(out / "slope.xdmf"), _series(out / "slope_gauss.xdmf")
    for s in (mesh, gauss):
        times = [float(g.find("Time").get("Value")) for g in s.findall("./Grid")]
        assert times == [st.load_factor for st in run.steps]  # Time = load factor
        steps = [int(g.find("Information[@Name='step']").get("Value")) for g in s.findall("./Grid")]
        assert steps == [st.index for st in run.steps]
    topo = mesh.find("./Grid/Topology")
    assert topo.get("TopologyType") == "Quadrilateral"
    assert int(topo.get("NumberOfElements")) == len(run.cells)
    names = {a.get("Name"): a.get("Center") for a in mesh.find("./Grid").findall("Attribute")}
    assert names["displacement"] == "Node" and names["von_mises"] == "Cell"
    assert names["P"] == "Cell" and names["contacts_min"] == "Cell"
    topo = gauss.find("./Grid/Topology")
    assert topo.get("TopologyType") == "Polyvertex"
    assert int(topo.get("NumberOfElements")) == 4 * len(run.cells)
    fields = {a.get("Name") for a in gauss.find("./Grid").findall("Attribute")}
    assert {"von_mises", "P", "F", "sigma", "contacts", "displacement"} <= fields


def test_xdmf_heavy_data_are_the_run_fields(written, run):
    out, _, _ = written
    st = run.steps[-1]
    with h5py.File(out / "slope.h5", "r") as f:
        g = f[f"/steps/{st.index:03d}"]
        P9 = g["gauss/P"][()].reshape(len(run.cells), 4, 3, 3)
        np.testing.assert_array_equal(P9[..., :2, :2], st.P)  # row-major xx xy xz yx ...
        assert np.all(P9[..., 2, :] == 0) and np.all(P9[..., :, 2] == 0)
        np.testing.assert_allclose(g["cell/P"][()], tensor9(st.P.mean(axis=1)))
        np.testing.assert_array_equal(g["gauss/contacts"][()], st.contacts.reshape(-1))
        np.testing.assert_array_equal(g["cell/contacts_min"][()], st.contacts.min(axis=1))
        np.testing.assert_array_equal(g["point/displacement"][:, :2], st.displacement)
        assert np.all(g["point/displacement"][:, 2] == 0)
    assert tensor9(np.array([[1.0, 2.0], [3.0, 4.0]])).tolist() == [1, 2, 0, 3, 4, 0, 0, 0, 0]


def test_meshio_reads_the_xdmf_series_when_available(written, run):
    meshio = pytest.importorskip("meshio")
    out, _, _ = written
    with meshio.xdmf.TimeSeriesReader(out / "slope.xdmf") as reader:
        points, cells = reader.read_points_cells()
        assert len(points) == len(run.nodes)
        _, point_data, _ = reader.read_data(reader.num_steps - 1)
        np.testing.assert_array_equal(point_data["displacement"][:, :2], run.steps[-1].displacement)


def _synthetic_steps(n=21):
    """Steps 0..n-1 with energy norms e_{k+1} = (k_step + 1) e_k^2 (no fields needed)."""
    steps = []
    for k in range(n):
        e = [1.0, 1e-2 / (k + 1)]
        while e[-1] > 1e-25:
            e.append((k + 1) * e[-1] ** 2)
        z = np.zeros((1, 2))
        steps.append(
            StepData(
                k, k / (n - 1), z, z, z, e, {"footing": (0, 0, 0)}, None, None, None, cuts=k % 2
            )
        )
    return steps


def test_table2_has_the_paper_layout_and_step_mapping(run):
    synthetic = type(run)(**{**run.__dict__, "steps": _synthetic_steps()})
    text = slope_tables.table2_markdown(synthetic)
    ours, paper = text.split("The paper's Table 2")
    lines = ours.splitlines()
    header = next(line for line in lines if line.startswith("| iter"))
    assert header == "| iter | step 1 | step 5 | step 9 | step 14 | step 17 |"
    rows = {line.split("|")[1].strip(): line for line in lines if line.startswith("| ")}
    first = [c.strip() for c in rows["1"].split("|")[2:-1]]
    assert first == ["1.000E+00"] * 5
    second = [c.strip() for c in rows["2"].split("|")[2:-1]]
    # paper step s is StepData.index s - 1, whose e_2 = 1e-2 / s
    assert second == [f"{1e-2 / s:.3E}" for s in (2, 6, 10, 15, 18)]
    assert "| paper's step | 2 | 6 | 10 | 15 | 18 |" in lines
    assert "Not in this run" not in text
    assert "| 6 | 3.057E-26 |" in paper  # the paper's values, for comparison


def test_newton_csv_round_trips_every_energy_norm(run):
    synthetic = type(run)(**{**run.__dict__, "steps": _synthetic_steps()})
    rows = list(csv.DictReader(io.StringIO(slope_tables.newton_csv(synthetic))))
    assert len(rows) == sum(len(s.energy_norm) for s in synthetic.steps)
    for st in synthetic.steps:
        mine = [r for r in rows if int(r["step"]) == st.index]
        assert [float(r["energy_norm"]) for r in mine] == st.energy_norm
        assert [int(r["iteration"]) for r in mine] == list(range(1, len(st.energy_norm) + 1))
    md = slope_tables.newton_markdown(synthetic)
    assert md.count("| iter |") == 3  # 21 steps, 7 per table


def test_convergence_order_is_two_for_quadratic_and_one_for_linear_sequences():
    quad = [1.0, 1e-2, 3 * 1e-4, 3 * (3e-4) ** 2]
    assert slope_tables.convergence_order(quad) == pytest.approx(2.0, rel=1e-12)
    assert slope_tables.convergence_order([1.0, 0.1, 0.01, 0.001]) == pytest.approx(1.0)
    assert slope_tables.convergence_order([1.0, 0.1]) is None


def test_convergence_order_leaves_out_iterations_at_round_off():
    # quadratic down to 1e-16, then a last iteration at round-off (as in every slope step)
    e = [1.0, 1e-4, 1e-8, 1e-16, 1e-27]
    assert slope_tables.convergence_order(e, round_off=0.0) == pytest.approx(11 / 8)
    assert slope_tables.convergence_order(e) == pytest.approx(2.0)  # default: below 1e-20 out
    assert slope_tables.convergence_order([1.0, 1e-4, 1e-21, 1e-27]) is None


def test_local_coordinates_invert_a_distorted_bilinear_element():
    corners = np.array([[[0.0, 0.0], [3.0, 0.4], [2.6, 2.0], [-0.3, 1.5]]])
    xi = np.array([[[0.3, -0.7], [-0.9, 0.95], [0.0, 0.0]]])
    points = np.einsum("mka,mai->mki", shape_functions(xi), corners)
    np.testing.assert_allclose(local_coordinates(corners, points), xi, atol=1e-13)


def test_gauss_displacement_is_exact_for_an_affine_field(run):
    G = np.array([[0.01, -0.02], [0.005, 0.03]])
    u = run.nodes @ G.T + [0.1, -0.2]
    expected = run.gauss_points @ G.T + [0.1, -0.2]
    np.testing.assert_allclose(gauss_displacement(run, u), expected, atol=1e-13)
    # the fixture's Gauss points are the +-1/sqrt(3) points of each element
    xi = local_coordinates(run.nodes[run.cells], run.gauss_points)
    np.testing.assert_allclose(xi, np.broadcast_to(GAUSS, xi.shape), atol=1e-12)


def test_points_of_interest_follow_their_criteria(run):
    st = run.steps[-1]
    pois = points_of_interest(run, st)
    assert [p.label for p in pois] == ["A", "B", "C", "D"]
    assert len({(p.element, p.gauss) for p in pois}) == 4
    a, _, c, d = pois
    assert np.isin(run.cells[a.element], run.boundary["footing"]).any()
    assert st.contacts[d.element, d.gauss] == st.contacts.min()
    gp = run.gauss_points.reshape(-1, 2)
    toe = np.array([24.0, 6.0])
    assert np.linalg.norm(c.X - toe) == pytest.approx(np.linalg.norm(gp - toe, axis=1).min())


def test_rve_panels_use_contacts_consistent_with_the_run(written, run):
    _, result, _ = written
    for p in result["points"]:
        assert p["count"] == p["count_run"]


def _all_copies(rve, F, cs):
    x = rve.positions @ F.T
    n = np.array([[a, b] for a in (-1, 0, 1) for b in (-1, 0, 1)], float) @ (F @ rve.cell).T
    start = np.concatenate([x[cs.i] + s for s in n])
    return start, start + np.tile(cs.current_branch, (9, 1)), np.tile(cs.force, (9, 1))


def _touches_unit_square(a, b, samples=201):
    """Does the segment a-b (fractional coordinates) meet [0, 1]^2? By dense sampling."""
    t = np.linspace(0.0, 1.0, samples)[:, None]
    p = a + t * (b - a)
    return bool(np.any(np.all((p >= 0) & (p <= 1), axis=1)))


def test_force_segments_keep_every_copy_that_reaches_into_the_cell(run):
    F = run.steps[-1].F[3, 0]  # the dilated, sheared point of the fixture
    with engine_factory() as engine:
        rve = engine.rve
        cs = engine.contacts(F)
    segs, mag = force_segments(rve, F, cs)
    kept = {tuple(np.round(seg.ravel(), 12)): m for seg, m in zip(segs, mag, strict=True)}
    start, end, force = _all_copies(rve, F, cs)
    inv = np.linalg.inv(F @ rve.cell)
    touching = 0
    for a, b, f in zip(start, end, force, strict=True):
        if _touches_unit_square(inv @ a, inv @ b):  # drawn, with its force kn * overlap
            touching += 1
            assert kept[tuple(np.round(np.concatenate([a, b]), 12))] == np.linalg.norm(f)
    assert touching <= len(segs) < 9 * len(cs)  # copies far outside are left out
    np.testing.assert_allclose(np.linalg.norm(cs.force, axis=1), rve.kn * cs.overlap, rtol=1e-12)


def _distance_to_parallelogram(p, corners):
    """0 inside, else the distance to the nearest edge [m]."""
    inv = np.linalg.inv(np.column_stack([corners[1], corners[3]]))
    if np.all((inv @ p >= 0) & (inv @ p <= 1)):
        return 0.0
    d = []
    for a, b in zip(corners, np.roll(corners, -1, axis=0), strict=True):
        t = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        d.append(np.linalg.norm(p - (a + t * (b - a))))
    return min(d)


def test_disc_copies_are_exactly_those_overlapping_the_cell(run):
    F = run.steps[-1].F[3, 0]
    with engine_factory() as engine:
        rve = engine.rve
    centres, radii = disc_copies(rve, F)
    corners = cell_polygon(F @ rve.cell)
    kept = {tuple(np.round(c, 12)) for c in centres}
    x = rve.positions @ F.T
    shifts = np.array([[a, b] for a in (-1, 0, 1) for b in (-1, 0, 1)], float) @ (F @ rve.cell).T
    for s in shifts:
        for c, r in zip(x + s, rve.radii, strict=True):
            if _distance_to_parallelogram(c, corners) < r:
                assert tuple(np.round(c, 12)) in kept
    assert len(rve.radii) <= len(centres) < 9 * len(rve.radii)


def test_report_states_the_numbers_of_the_run(written, run):
    out, _, _ = written
    text = (out / "report.md").read_text()
    st = run.steps[-1]
    for name in ("mesh_bc.png", "von_mises.png", "newton.png"):
        assert f"]({name})" in text
    vm = _plane_von_mises(np.einsum("egiJ,egkJ->egik", st.P, st.F)
                          / np.linalg.det(st.F)[..., None, None])  # fmt: skip
    assert f"{vm.max() / 1e3:.4g} kPa" in text
    assert f"tilts by {np.degrees(st.bodies['footing'][2]):.3g}°" in text
    assert f"at least {st.contacts.min()} per RVE" in text
    assert "relative deviation 0.0e+00" in text  # the fixture's reactions balance exactly
    assert PAPER_ABSTRACT_START in text and RELATED_ARTICLE["url"] in text
    meta = json.loads((out / "run.json").read_text())
    assert meta["versions"] == run.versions
    prov = meta["provenance"]
    assert prov["argv"] == ["twoscale", "slope", "--test"] and prov["host"]
    assert prov["rve"]["name"] == "coupler/data/example_rve.h5"
    assert prov["rve"]["sha256"] == file_sha256(example_rve_path()) in text
    assert meta["timings"]["micro"] == run.timings["micro"] and "output" in meta["timings"]
    assert len(meta["steps"]) == len(run.steps)


def test_balance_uses_the_weight_of_the_mesh_and_the_footing_force(run):
    st = run.steps[-1]
    assert mesh_area(run) == pytest.approx(AREA, rel=1e-14)
    assert balance(run, st)["relative_imbalance"] < 1e-14
    wrong = StepData(**{**st.__dict__, "reactions": st.reactions * 1.01})
    assert balance(run, wrong)["relative_imbalance"] == pytest.approx(0.01, rel=1e-9)


def test_colour_scale_spans_the_peak_without_clipping():
    peaked = np.linspace(0.0, 1.0e6, 1000)
    peaked[-3:] = 8.0e6
    norm = colour_norm(peaked, scale=1e3)
    assert norm.vmin == 0.0 and norm.vmax == 8.0e3  # kPa, the true maximum
    assert norm(8.0e3) == 1.0 and 0.3 < norm(1.0e3) < 0.4  # square root: 1/8 -> 0.35
    ticks = colour_ticks(norm.vmax)
    assert ticks[0] == 0.0 and ticks[-1] == norm.vmax and ticks == sorted(ticks)


def test_nodal_projection_reproduces_a_linear_field(run):
    X = np.asarray(run.gauss_points)
    nodal = nodal_projection(run, 3.0e5 + 2.0e4 * X[..., 0] - 5.0e3 * X[..., 1])
    exact = 3.0e5 + 2.0e4 * run.nodes[:, 0] - 5.0e3 * run.nodes[:, 1]
    assert np.max(np.abs(nodal - exact)) <= 1e-9 * np.max(np.abs(exact))


def test_no_point_label_covers_a_marked_point(run):
    import matplotlib.pyplot as plt

    from workflows.output.fields import gauss_displacement
    from workflows.scenes.slope.figures import _mark_points

    st = run.steps[-1]
    pois = points_of_interest(run, st)
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.set_xlim(run.nodes[:, 0].min(), run.nodes[:, 0].max())
    ax.set_ylim(run.nodes[:, 1].min(), run.nodes[:, 1].max() + 10)
    ax.set_aspect("equal")
    labels = _mark_points(ax, run, st, pois, 1.0)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    ug = gauss_displacement(run, st.displacement)
    marks = [ax.transData.transform(p.X + ug[p.element, p.gauss]) for p in pois]
    for label in labels:
        # 8 pt of margin: a label must leave the Gauss patch around every marker visible
        box = label.get_bbox_patch().get_window_extent(renderer).padded(8 * fig.dpi / 72)
        assert not any(box.contains(*m) for m in marks), label.get_text()
    plt.close(fig)


def test_magnification_is_true_scale_for_visible_displacements(run):
    size = np.max(np.ptp(run.nodes, axis=0))
    u = np.zeros_like(run.nodes)
    u[0] = [0.0, -0.02 * size]
    assert magnification(run, u) == 1.0
    u[0] = [0.0, -1e-4 * size]
    assert magnification(run, u) == 500.0  # 5 % of the size, rounded to 1-2-5


def test_flatten_gives_dotted_scene_keys():
    scene = {"solver": {"engine": "native", "tolerance": 1e-20}, "mesh": {"crest": [3, 10]}}
    flat = flatten(scene)
    assert flat == {"solver.engine": "native", "solver.tolerance": 1e-20, "mesh.crest": [3, 10]}


def test_fewest_contacts_ties_go_to_the_most_dilated_point(run):
    st = run.steps[-1]
    F = st.F.copy()
    F[5, 2] = 1.05 * np.eye(2)  # two contact-free, stress-free RVEs; the second more dilated
    F[7, 1] = 1.08 * np.eye(2)
    contacts, P = st.contacts.copy(), st.P.copy()
    contacts[5, 2] = contacts[7, 1] = 0
    P[5, 2] = P[7, 1] = 0.0
    opened = StepData(**{**st.__dict__, "F": F, "P": P, "contacts": contacts})
    d = points_of_interest(run, opened)[3]
    assert (d.element, d.gauss) == (7, 1)


def test_label_offsets_push_close_labels_apart():
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [50.0, 50.0]])
    off = label_offsets(xy, radius=3.0)
    assert off[0, 0] < 0 < off[1, 0]  # the close pair: one to the left, one to the right
    assert off[2].tolist() == [0.0, 2.4 * 9.0]  # the lone one straight above its point
    assert np.all(off[:, 1] > 0)


def test_results_h5_reads_back_into_the_same_run(written, run):
    out, _, _ = written
    back = read_results(out / "results.h5")
    for name in ("nodes", "cells", "gauss_points"):
        np.testing.assert_array_equal(getattr(back, name), getattr(run, name))
    assert back.boundary.keys() == run.boundary.keys()
    for k in run.boundary:
        np.testing.assert_array_equal(back.boundary[k], run.boundary[k])
    assert back.footing.keys() == run.footing.keys()
    for k in run.footing:
        np.testing.assert_array_equal(back.footing[k], run.footing[k])
    names = ("rve_path", "kn", "rho", "gravity", "engine", "scene", "versions", "provenance")
    for name in (*names, "timings"):
        assert getattr(back, name) == getattr(run, name), name
    for name in ("positions", "radii", "cell"):  # the embedded RVE
        np.testing.assert_array_equal(getattr(back.rve, name), getattr(run.rve, name))
    assert back.rve.kn == run.rve.kn
    assert len(back.steps) == len(run.steps)
    for a, b in zip(back.steps, run.steps, strict=True):
        for name, value in b.__dict__.items():
            if isinstance(value, np.ndarray):
                np.testing.assert_array_equal(getattr(a, name), value)
            else:
                assert getattr(a, name) == value


def test_redraw_from_results_h5_gives_the_same_report(written, tmp_path):
    out, _, _ = written
    assert slope_output_main([str(out / "results.h5"), str(tmp_path)]) == 0

    def strip(text):
        return [line for line in text.splitlines() if not line.startswith("| output [s]")]

    assert strip((tmp_path / "report.md").read_text()) == strip((out / "report.md").read_text())
    with pytest.raises(SystemExit) as exc:
        slope_output_main([str(tmp_path / "missing.h5"), str(tmp_path)])
    assert exc.value.code == 2


def test_mesh_bc_labels_the_force_arrow_by_magnitude(run):
    import matplotlib.pyplot as plt

    from workflows.scenes.slope.figures import plot_mesh_bc

    fig = plot_mesh_bc(run)
    texts = [
        t.get_text() for t in fig.axes[0].texts if "F" in t.get_text() and "N/m" in t.get_text()
    ]
    assert texts == [f"|F| = {abs(run.footing['force']):.2E} N/m"]  # the arrow gives the sign
    assert run.footing["force"] < 0 and "-" not in texts[0]
    plt.close(fig)
