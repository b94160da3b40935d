"""coupler.atomic_files: a failed write keeps the old file and leaves no temporary file."""

import numpy as np
import pytest

from coupler.atomic_files import atomic_path, write_json, write_text
from coupler.lammps.data import write_lammps_data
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


@pytest.mark.parametrize("exchange", [True, False])
def test_atomic_folder_replaces_the_whole_folder_or_nothing(tmp_path, monkeypatch, exchange):
    import coupler.atomic_files as atomic

    if not exchange:  # the two-rename path of systems without renameat2
        monkeypatch.setattr(atomic, "_exchange", lambda a, b: False)
    out = tmp_path / "out"
    with atomic.atomic_folder(out) as stage:
        (stage / "a.txt").write_text("first")
        (stage / "b.txt").write_text("first")
    with pytest.raises(KeyboardInterrupt), atomic.atomic_folder(out) as stage:
        (stage / "a.txt").write_text("second")
        raise KeyboardInterrupt
    assert {p.name: p.read_text() for p in out.iterdir()} == {"a.txt": "first", "b.txt": "first"}
    with atomic.atomic_folder(out) as stage:
        (stage / "a.txt").write_text("third")
    assert {p.name: p.read_text() for p in out.iterdir()} == {"a.txt": "third"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_leftovers_of_dead_writers_are_removed_and_of_live_ones_kept(tmp_path):
    import os
    import subprocess
    import sys

    from coupler.atomic_files import atomic_folder, leftovers

    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True
    )
    dead_pid = int(dead.stdout)
    stale = tmp_path / f".out.{dead_pid}.abcd.partial"
    live = tmp_path / f".out.{os.getppid()}.abcd.partial"  # a running process (pytest's parent)
    for p in (stale, live):
        p.mkdir()
    (tmp_path / ".outer.1.abcd.partial").mkdir()  # another folder's name: not ours
    assert leftovers(tmp_path / "out") == [stale]
    with atomic_folder(tmp_path / "out") as stage:
        (stage / "x").write_text("")
    assert not stale.exists() and live.exists() and (tmp_path / ".outer.1.abcd.partial").exists()


def test_atomic_folder_follows_a_symlink_and_refuses_the_current_folder(tmp_path, monkeypatch):
    from coupler.atomic_files import atomic_folder

    real = tmp_path / "real"
    real.mkdir()
    (real / "old.txt").write_text("old")
    link = tmp_path / "link"
    link.symlink_to(real)
    with atomic_folder(link) as stage:
        (stage / "new.txt").write_text("new")
    assert link.is_symlink() and [p.name for p in real.iterdir()] == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]
    monkeypatch.chdir(real)
    for here in (".", str(real), str(tmp_path)):
        with pytest.raises(OSError, match="current folder"), atomic_folder(here):
            pass
    assert [p.name for p in real.iterdir()] == ["new.txt"]


@pytest.mark.parametrize("at", ["create", "rename"])
def test_ctrl_c_at_the_edges_of_a_write_leaves_no_temporary(tmp_path, monkeypatch, at):
    """A real SIGINT while the temporary is created (or renamed): no '.x.*.tmp' is left.

    Before the fix a Ctrl-C just after ``mkstemp`` leaked the temporary (seen as
    '..out.checkpoint.h5.*.tmp' beside an interrupted slope run).
    """
    import os
    import signal

    import coupler.atomic_files as atomic

    target = tmp_path / "x.json"
    name = "close" if at == "create" else "replace"
    real = getattr(os, name)

    def interrupted(*args):
        os.kill(os.getpid(), signal.SIGINT)  # Python raises KeyboardInterrupt at once
        return real(*args)

    monkeypatch.setattr(atomic.os, name, interrupted)
    with pytest.raises(KeyboardInterrupt), atomic_path(target) as tmp:
        tmp.write_text("{}")
    monkeypatch.setattr(atomic.os, name, real)
    assert not list(tmp_path.glob(".x.json.*.tmp"))
    assert target.exists() == (at == "rename")  # a finished rename stands


def test_an_hdf5_write_that_fails_is_one_oserror_naming_the_file_and_no_crash(tmp_path):
    """A write past a file-size cap (EFBIG; ENOSPC takes the same path): HDF5 used to
    print a traceback from every object's destructor and end in a segmentation fault;
    the files are built in memory now, so Python's write fails, once, naming the file,
    and the old file and no temporary file are left."""
    import subprocess
    import sys

    from full_disk import file_size_limit

    code = (
        "import errno, sys, numpy as np\n"
        "from coupler.atomic_files import write_h5\n"
        "path = sys.argv[1]\n"
        "def fill(f):\n"
        "    for i in range(100):\n"
        "        f.create_dataset(f'd{i}', data=np.arange(2000.0)).attrs['units'] = 'm'\n"
        "try:\n"
        "    write_h5(path, fill)\n"
        "except OSError as exc:\n"
        "    print(exc.errno == errno.EFBIG, exc.filename == path)\n"
    )
    target = write_text(tmp_path / "r.h5", "old\n")
    res = subprocess.run(
        [sys.executable, "-c", code, str(target)],
        capture_output=True,
        text=True,
        preexec_fn=file_size_limit(100_000),
    )
    assert res.returncode == 0 and res.stdout.split() == ["True", "True"], res.stderr[-2000:]
    assert res.stderr == ""
    assert target.read_text() == "old\n" and [p.name for p in tmp_path.iterdir()] == ["r.h5"]


def test_an_hdf5_file_built_in_memory_has_the_bytes_of_one_written_on_disk(tmp_path):
    import h5py

    from coupler.atomic_files import write_h5

    def fill(f):
        f.attrs["kind"] = "test"
        g = f.create_group("steps", track_order=True)
        for i in range(12):
            g.create_dataset(f"{i:03d}", data=np.arange(1000.0) * i).attrs["units"] = "m"

    with h5py.File(tmp_path / "disk.h5", "w", track_order=True) as f:
        fill(f)
    write_h5(tmp_path / "memory.h5", fill, track_order=True)
    assert (tmp_path / "memory.h5").read_bytes() == (tmp_path / "disk.h5").read_bytes()
