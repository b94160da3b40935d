"""coupler.atomic: a failed write keeps the old file and leaves no temporary file."""

import numpy as np
import pytest

from coupler.atomic import atomic_path, write_json, write_text
from coupler.lammps_data import write_lammps_data
from coupler.rve import example_rve_path, load_rve, save_rve


def test_failed_write_keeps_old_file_and_leaves_no_temporary(tmp_path):
    target = write_text(tmp_path / "a.txt", "old\n")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("crash in the middle")
    assert target.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


def test_json_takes_numpy_values(tmp_path):
    p = write_json(tmp_path / "r.json", {"a": np.float64(1.5), "b": np.arange(3)})
    assert p.read_text() == '{\n  "a": 1.5,\n  "b": [\n    0,\n    1,\n    2\n  ]\n}\n'


def test_rve_writers_leave_no_temporary_on_failure(tmp_path):
    rve = load_rve(example_rve_path())
    bad = type(rve)(rve.positions, rve.radii, rve.cell, rve.kn, {"x": object()})
    with pytest.raises(TypeError):
        save_rve(bad, tmp_path / "r.h5")
    assert not list(tmp_path.iterdir())
    write_lammps_data(rve, tmp_path / "r.data")
    assert [p.name for p in tmp_path.iterdir()] == ["r.data"]
