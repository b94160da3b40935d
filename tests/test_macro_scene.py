"""The slope scene file: defaults, validation (one-line errors naming the key)."""

import pytest

from coupler.errors import InputError
from workflows.scenes.slope.scene import DEFAULT_SCENE, load_scene


def _write(tmp_path, text):
    p = tmp_path / "scene.toml"
    p.write_text(text)
    return p


def test_shipped_scene_is_the_380_element_benchmark(tmp_path):
    scene = load_scene(DEFAULT_SCENE, {"material.rve": "example"})
    assert scene.divisions.n_elements == 380
    assert scene["footing.force"] == -4.0e7 and scene["material.kn"] == 2.8e7
    assert scene["material.rho"] == 2.5e3 and scene["loading.footing_steps"] == 20
    assert scene.geometry.load_x - 0.5 * (
        scene.geometry.footing_x0 + scene.geometry.footing_x1
    ) == pytest.approx(3.875)
    assert scene["solver.engine"] == "lammps"


def test_shipped_scene_matches_the_loader_defaults(tmp_path):
    empty = load_scene(_write(tmp_path, ""), {"material.rve": "example"})
    shipped = load_scene(DEFAULT_SCENE, {"material.rve": "example"})
    assert empty.data == shipped.data


@pytest.mark.parametrize(
    "text, key",
    [
        ("[footing]\nx1 = 'a'\n", "footing.x1"),
        ("[footing]\nwidth = 3.0\n", "footing.width"),
        ("[wind]\nspeed = 3\n", "wind"),
        ("[mesh]\ncrest = [1, 2, 3]\n", "mesh.crest"),
        ("[mesh]\ntoe_columns = 0\n", "mesh.toe_columns"),
        ("[material]\nkn = -1.0\n", "material.kn"),
        ("[material]\nkn = 1.7e308\n", "material.kn"),  # finite, but W, P, A overflow
        ("[material]\nrve = 'no/such.h5'\n", "material.rve"),
        ("[solver]\nengine = 'abaqus'\n", "solver.engine"),
        ("[footing]\nx1 = 40.0\n", "geometry/footing"),
        ("[loading]\nfooting_steps = 2.5\n", "loading.footing_steps"),
        ("x = [\n", "not valid TOML"),
        ("[footing]\nforce = inf\n", "footing.force"),
        ("[footing]\nforce = -inf\n", "footing.force"),
        ("[footing]\nx0 = nan\n", "footing.x0"),
        ("[geometry]\nwidth = 1e400\n", "geometry.width"),
        ("[geometry]\nwidth = 1e308\n", "geometry.width"),  # finite, but overflows later
        ("[geometry]\ncrest_x = 2e6\n", "geometry.crest_x"),
        ("[footing]\nx0 = -1e300\n", "footing.x0"),
        ("[footing]\nforce = 1" + "0" * 400 + "\n", "footing.force"),  # an int past float
        ("[mesh]\nembankment_rows = 100000000\n", "mesh"),
        ("[mesh]\ncrest = [3, 10, 5, 40000]\n", "mesh"),
        ("[loading]\nfooting_steps = 100000\n", "loading.footing_steps"),
    ],
)
def test_bad_scenes_are_one_line_input_errors_naming_the_key(tmp_path, text, key):
    with pytest.raises(InputError) as info:
        load_scene(_write(tmp_path, text))
    msg = str(info.value)
    assert key in msg and "\n" not in msg


def test_missing_default_rve_is_reported_by_name(tmp_path, monkeypatch):
    import coupler.rve

    monkeypatch.setattr(coupler.rve, "default_rve_path", lambda: tmp_path / "absent.h5")
    with pytest.raises(InputError, match="material.rve: RVE 'default': no such file"):
        load_scene(_write(tmp_path, "[material]\nrve = 'default'\n"))


def test_missing_scene_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_scene(tmp_path / "nope.toml")


def test_refused_mesh_creates_no_out_folder(tmp_path):
    import subprocess
    import sys

    scene = _write(tmp_path, "[mesh]\nembankment_rows = 100000000\n")
    out = tmp_path / "out"
    res = subprocess.run(
        [sys.executable, "-m", "workflows.cli", "slope", "--scene", str(scene), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "elements" in res.stderr
    assert not out.exists()


def test_a_scene_file_with_a_byte_order_mark_reads_as_without(tmp_path):
    """Failed before the fix: "not valid TOML" (tomllib takes no BOM; editors write one)."""
    text = "[material]\nrve = 'example'\n[loading]\nfooting_steps = 4\n"
    plain, marked = tmp_path / "plain.toml", tmp_path / "marked.toml"
    plain.write_text(text, encoding="utf-8")
    marked.write_text(text, encoding="utf-8-sig")
    assert load_scene(marked).data == load_scene(plain).data
