"""MPI over Gauss points and checkpoint/restart (issue 13 items 1, 2, 6; docs/mpi.md).

The 2-rank runs are real ``mpiexec -n 2`` subprocesses (the mpich wheel's
mpiexec beside this Python) on a 17-element slope with the example RVE:

* a 2-rank slope equals a serial one bitwise (results.h5, every dataset but
  ``wall_time``, every attribute but ``provenance`` and ``timings``);
* a serial run killed with SIGKILL after its checkpoint of step 1, resumed
  with ``--restart`` on 2 ranks, equals the uninterrupted serial run bitwise;
* restarts with another scene, RVE, version or sampler are refused in one line;
* commands that do not run under MPI refuse 2 ranks in one line (exit 2).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from macro_small import SMALL_MESH_TOML
from results_compare import differences, numeric_datasets

from coupler.errors import InputError
from coupler.micro.state.distributed import balanced_bounds
from workflows.benchsuite.mpi import mpiexec, parse_timings
from workflows.run.checkpoint import (
    CHECKPOINT_NAME,
    check_restart,
    read_checkpoint,
    running_checkpoint_path,
)

SCENE = (
    SMALL_MESH_TOML
    + """[material]
rve = "{rve}"
[solver]
engine = "native"
"""
)
STEPS = 8
HERE = Path(__file__).parent
#: run-folder files that quote no timing: equal byte for byte as well
SAME_BYTES = (
    "newton.csv",
    "table2.md",
    "slope.h5",
    "slope.xdmf",
    "slope_gauss.xdmf",
    "mesh_bc.png",
    "newton.png",
    "von_mises.png",
)


def _same_files(a: Path, b: Path) -> list[str]:
    return [n for n in SAME_BYTES if (a / n).read_bytes() != (b / n).read_bytes()]


def _mpiexec() -> str:
    found = mpiexec()
    if found is None:
        pytest.fail("no mpiexec: the mpich wheel (a dependency) installs one beside python")
    return found


def _slope(scene, out, *extra, ranks: int = 1, steps: int = STEPS) -> list[str]:
    cmd = [sys.executable, "-m", "workflows.cli", "slope", "--scene", str(scene)]
    cmd += ["--steps", str(steps), *extra]
    if out is not None:
        cmd += ["--out", str(out)]
    return cmd if ranks == 1 else [_mpiexec(), "-n", str(ranks), *cmd]


def _run(cmd, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    path = tmp_path_factory.mktemp("scene") / "small.toml"
    path.write_text(SCENE.format(rve="example"))
    return path


@pytest.fixture(scope="module")
def serial(scene, tmp_path_factory):
    """The uninterrupted serial run (no MPI at all) every other run is compared with."""
    out = tmp_path_factory.mktemp("serial") / "out"
    res = _run(_slope(scene, out))
    assert res.returncode == 0, res.stderr
    return out


# -- the split ----------------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(
    cost=st.lists(st.floats(0.0, 1e3, allow_nan=False), min_size=0, max_size=60),
    parts=st.integers(1, 8),
)
def test_blocks_are_contiguous_cover_the_batch_and_are_balanced(cost, parts):
    b = balanced_bounds(cost, parts)
    assert len(b) == parts + 1 and b[0] == 0 and b[-1] == len(cost)
    assert np.all(np.diff(b) >= 0)
    c = np.asarray(cost, dtype=float)
    if c.sum() > 0:
        worst = max(c[b[r] : b[r + 1]].sum() for r in range(parts))
        assert worst <= c.sum() / parts + c.max() * (1 + 1e-12)
    else:  # no cost measured: equal counts
        assert np.ptp(np.diff(b)) <= 1


def test_blocks_follow_the_cost():
    assert balanced_bounds(np.ones(10), 2).tolist() == [0, 5, 10]
    assert balanced_bounds([9.0, 1, 1, 1, 1, 1, 1, 1, 1, 1], 2).tolist() == [0, 1, 10]


# -- the engine under mpiexec -------------------------------------------------------------


def _engine_script(name: str) -> dict:
    res = _run([_mpiexec(), "-n", "2", sys.executable, str(HERE / "mpi_engine_script.py"), name])
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


def _check_engine_record(rec: dict, *, same_index: bool = True) -> None:
    assert rec["ranks"] == 2
    for out in rec["results"]:  # what every rank got back
        for case in ("batch", "stress_only", "rebalanced", "single_F", "after_error"):
            assert out[case] is True, case
        assert out["serial_error"] is not None  # the F the last rank holds is refused ...
    errors = rec["results"][0]["errors"]  # ... and both ranks raise what serial raised
    serial = rec["results"][0]["serial_error"]
    assert errors[0] == errors[1]
    if same_index:
        assert errors[0] == serial
    else:  # the native engine names a distorted F by its index among the batch's distorted F
        assert [errors[0][0], re.sub(r"F\[\d+\]", "F[k]", errors[0][1])] == [
            serial[0],
            re.sub(r"F\[\d+\]", "F[k]", serial[1]),
        ]


@pytest.mark.mpi
def test_distributed_native_engine_equals_serial_bitwise_and_shares_errors():
    _check_engine_record(_engine_script("native"), same_index=False)


@pytest.mark.mpi
@pytest.mark.lammps
def test_distributed_lammps_engine_equals_serial_bitwise_and_shares_errors():
    _check_engine_record(_engine_script("lammps"))


# -- the slope on 2 ranks -----------------------------------------------------------------


@pytest.mark.mpi
def test_two_rank_slope_equals_serial_bitwise(scene, serial, tmp_path):
    out = tmp_path / "two"
    res = _run(_slope(scene, out, ranks=2))
    assert res.returncode == 0, res.stderr
    assert "2 MPI ranks" in res.stdout
    assert res.stdout.count(f"step  {STEPS}/{STEPS}") == 1  # rank 0 alone prints
    assert res.stdout.count("timings [s]") == 1
    assert differences(serial / "results.h5", out / "results.h5") == []
    assert numeric_datasets(out / "results.h5") > 10 * (STEPS + 1)
    assert _same_files(serial, out) == []
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in serial.iterdir())
    mpi = json.loads((out / "run.json").read_text())["provenance"]["mpi"]
    assert mpi["ranks"] == 2 and mpi["numba_threads"] == max(1, len(os.sched_getaffinity(0)) // 2)
    assert mpi["imbalance"] >= 1.0  # slowest rank's time / the mean, per engine call


def test_the_comparison_sees_a_one_bit_change(serial, tmp_path):
    copy = tmp_path / "results.h5"
    shutil.copy(serial / "results.h5", copy)
    with h5py.File(copy, "r+") as f:
        P = f["steps/003/P"]
        v = P[()]
        v.view(np.int64).flat[5] ^= 1  # the last bit of one stress component
        P[...] = v
    assert differences(serial / "results.h5", copy) == ["steps/003/P"]


@pytest.mark.mpi
@pytest.mark.lammps
def test_two_rank_lammps_slope_equals_serial_bitwise(scene, tmp_path):
    one, two = tmp_path / "one", tmp_path / "two"
    for out, ranks in ((one, 1), (two, 2)):
        res = _run(_slope(scene, out, "--engine", "lammps", ranks=ranks, steps=2))
        assert res.returncode == 0, res.stderr
    assert differences(one / "results.h5", two / "results.h5") == []


@pytest.mark.mpi
@pytest.mark.slow
def test_a_failed_two_rank_run_equals_the_failed_serial_run(tmp_path):
    """10x the footing force: both stop as FAILED (exit 1) with the same steps and reason."""
    from test_macro_overload import OVERLOAD_SCENE

    scene = tmp_path / "overload.toml"
    scene.write_text(OVERLOAD_SCENE)
    one, two = tmp_path / "one", tmp_path / "two"
    for out, ranks in ((one, 1), (two, 2)):
        res = _run(_slope(scene, out, ranks=ranks, steps=2))
        assert res.returncode == 1, res.stderr
        assert res.stderr.count("twoscale: failed") == 1  # rank 0 alone says it
    assert json.loads((two / "run.json").read_text())["status"] == "FAILED"
    assert differences(one / "results.h5", two / "results.h5") == []


# -- checkpoint and restart ---------------------------------------------------------------


def _checkpoint_step(path: Path) -> int | None:
    try:
        with h5py.File(path, "r") as f:
            return int(f.attrs["step"])
    except (OSError, KeyError):
        return None


def _kill_after_checkpoint(cmd, path: Path, step: int) -> int:
    """Start ``cmd``; SIGKILL it once ``path`` is the checkpoint of ``step`` or later."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            k = _checkpoint_step(path) if path.exists() else None
            if k is not None and k >= step:
                proc.send_signal(signal.SIGKILL)
                return proc.wait(timeout=60)
            time.sleep(0.002)
        pytest.fail(f"the run ended before the kill (rc {proc.returncode}): {proc.stderr.read()}")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.mpi
def test_a_killed_run_resumed_on_two_ranks_equals_the_uninterrupted_run(scene, serial, tmp_path):
    out = tmp_path / "killed"
    running = running_checkpoint_path(out)
    code = _kill_after_checkpoint(_slope(scene, out), running, 1)
    assert code == -signal.SIGKILL
    assert not out.exists()  # the checkpoint lives beside --out until the run is written
    done = read_checkpoint(running).step
    assert 1 <= done < STEPS  # killed mid-way: steps are left to do
    res = _run(_slope(scene, out, "--restart", ranks=2))
    assert res.returncode == 0, res.stderr
    assert f"resuming at step {done + 1}" in res.stdout
    assert f"step  {done}/{STEPS}" not in res.stdout  # the steps done are not done again
    assert differences(serial / "results.h5", out / "results.h5") == []
    assert _same_files(serial, out) == []
    assert read_checkpoint(out / CHECKPOINT_NAME).step == STEPS
    assert not running.exists()  # moved into the run folder
    run = json.loads((out / "run.json").read_text())
    assert run["provenance"]["restart"] == {"step": done, "ranks": 1}


def _processes_writing(out: Path) -> list[int]:
    """Process ids whose command line names ``out`` (Linux /proc)."""
    found = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and str(out).encode() in (proc / "cmdline").read_bytes():
                found.append(int(proc.name))
        except OSError:
            continue
    return found


@pytest.mark.mpi
@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs Linux /proc")
def test_a_killed_two_rank_run_resumed_serially_equals_the_uninterrupted_run(
    scene, serial, tmp_path
):
    out = tmp_path / "killed2"
    running = running_checkpoint_path(out)
    code = _kill_after_checkpoint(_slope(scene, out, ranks=2), running, 1)
    assert code == -signal.SIGKILL  # mpiexec itself; its ranks go with it:
    deadline = time.monotonic() + 30
    while _processes_writing(out) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _processes_writing(out) == []
    done = read_checkpoint(running).step
    assert 1 <= done < STEPS and not out.exists()
    res = _run(_slope(scene, out, "--restart"))
    assert res.returncode == 0, res.stderr
    assert f"resuming at step {done + 1}" in res.stdout and "(2 ranks)" in res.stdout
    assert differences(serial / "results.h5", out / "results.h5") == []
    assert _same_files(serial, out) == []


def test_a_restart_of_a_finished_run_rewrites_its_outputs(scene, serial, tmp_path):
    out = tmp_path / "finished"
    shutil.copytree(serial, out)
    res = _run(_slope(scene, out, "--restart"))
    assert res.returncode == 0, res.stderr
    assert f"resuming at step {STEPS + 1}" in res.stdout and "step  " not in res.stdout
    assert differences(serial / "results.h5", out / "results.h5") == []
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in serial.iterdir())


@pytest.mark.parametrize("ranks", [1, pytest.param(2, marks=pytest.mark.mpi)])
def test_a_checkpoint_that_cannot_be_written_stops_the_run_in_one_line(scene, tmp_path, ranks):
    """Rank 0 alone writes it; on 2 ranks the other rank stops with it (no hang)."""
    out = tmp_path / "blocked"
    blocked = running_checkpoint_path(out)
    blocked.mkdir(parents=True)  # a folder where the file must go
    (blocked / "x").write_text("")
    res = _run(_slope(scene, out, steps=1, ranks=ranks), timeout=300)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert CHECKPOINT_NAME in res.stderr and "step  0/1" in res.stdout
    assert not (out / "results.h5").exists()


@pytest.mark.mpi
@pytest.mark.parametrize("size, stopped_at", [("100k", ".out.checkpoint.h5"), ("300k", "slope.h5")])
def test_a_full_disk_on_two_ranks_is_one_line_and_exit_2(scene, tmp_path, size, stopped_at):
    """As serially (tests/test_run_folder.py): a checkpoint or an output rank 0 cannot
    write (a tmpfs of ``size`` at the folder of --out, in a mount namespace of its own)
    is one line and exit 2 on every rank; it used to be h5py tracebacks and a
    segmentation fault.  (A file-size cap would also cap MPI's shared memory.)"""
    from full_disk import can_mount_tmpfs, on_small_tmpfs

    disk = tmp_path / "disk"
    disk.mkdir()
    if not can_mount_tmpfs(disk):
        pytest.skip("no mount namespace for a tmpfs here (unshare --mount --map-root-user)")
    cmd = _slope(scene, disk / "out", ranks=2)
    res = _run(on_small_tmpfs(cmd, disk, size, disk / ".out.checkpoint.h5"), timeout=300)
    lines = res.stdout.splitlines()
    assert "rc 2" in lines, (res.stdout[-2000:], res.stderr[-3000:])
    assert res.stderr.count("\n") == 1 and "No space left on device" in res.stderr
    assert stopped_at in res.stderr
    assert lines[lines.index("rc 2") + 1] == ".out.checkpoint.h5"
    assert lines[lines.index("rc 2") + 2].startswith("checkpoint step ")


@pytest.mark.mpi
def test_a_two_rank_run_holds_the_lock_of_its_out(scene, tmp_path):
    """Rank 0 of a 2-rank run holds the lock beside --out: a serial run and another
    2-rank run into the same folder are refused in one line (every rank, exit 2)."""
    from test_run_folder import _start_and_wait_for_checkpoint

    out = tmp_path / "out"
    first = _start_and_wait_for_checkpoint(
        _slope(scene, out, ranks=2, steps=5000), running_checkpoint_path(out)
    )
    try:
        for ranks in (1, 2):
            res = _run(_slope(scene, out, ranks=ranks, steps=2), timeout=120)
            assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
            assert "another run is writing it (pid " in res.stderr and "step" not in res.stdout
    finally:
        first.send_signal(signal.SIGKILL)
        first.wait()


def _copy_checkpoint(serial: Path, tmp_path: Path, **attrs) -> Path:
    out = tmp_path / "restart"
    out.mkdir()
    shutil.copy(serial / CHECKPOINT_NAME, out / CHECKPOINT_NAME)
    with h5py.File(out / CHECKPOINT_NAME, "r+") as f:
        for k, v in attrs.items():
            f.attrs[k] = v
    return out


def test_a_restart_with_another_scene_is_refused_in_one_line(scene, serial, tmp_path):
    out = _copy_checkpoint(serial, tmp_path)
    before = (out / CHECKPOINT_NAME).read_bytes()
    res = _run(_slope(scene, out, "--restart", steps=STEPS + 1))
    assert res.returncode == 2 and res.stderr.count("\n") == 1
    assert "scene loading.footing_steps is 8 in the checkpoint, 9 now" in res.stderr
    assert "step" not in res.stdout  # refused before any work
    assert [p.name for p in out.iterdir()] == [CHECKPOINT_NAME]
    assert (out / CHECKPOINT_NAME).read_bytes() == before


def test_a_restart_without_a_checkpoint_is_refused_in_one_line(scene, tmp_path):
    res = _run(_slope(scene, tmp_path / "none", "--restart"))
    assert res.returncode == 2 and res.stderr.count("\n") == 1
    assert "no checkpoint to resume from" in res.stderr
    assert not (tmp_path / "none").exists()


@pytest.mark.parametrize(
    "attrs, message",
    [
        ({"version": "0.0.1"}, "granular-twoscale 0.0.1, this is"),
        ({"rve_sha256": "0" * 64}, "has SHA-256"),
        ({"format": "something else"}, "is not a slope checkpoint"),
    ],
)
def test_a_restart_with_another_rve_or_version_is_refused(scene, serial, tmp_path, attrs, message):
    from workflows.scenes.slope.scene import load_scene

    out = _copy_checkpoint(serial, tmp_path, **attrs)
    with pytest.raises(InputError, match=message):
        check_restart(
            read_checkpoint(out / CHECKPOINT_NAME),
            load_scene(str(scene), {"loading.footing_steps": STEPS}),
        )


@pytest.mark.parametrize("dataset, value", [("state/z", np.nan), ("steps/003/F", np.inf)])
def test_a_checkpoint_with_a_non_finite_value_is_refused_as_corrupt(
    scene, serial, tmp_path, dataset, value
):
    """A NaN in the stored unknowns read as "det F = -inf" at the restart's first
    evaluation (and one in a stored step was copied into results.h5): now the
    checkpoint is refused on read, in one line naming the file and the dataset."""
    out = _copy_checkpoint(serial, tmp_path)
    with h5py.File(out / CHECKPOINT_NAME, "r+") as f:
        data = f[dataset][()]
        data.flat[3] = value
        f[dataset][...] = data
    res = _run(_slope(scene, out, "--restart"))
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert f"{out / CHECKPOINT_NAME} is corrupt: /{dataset} holds a non-finite value" in (
        res.stderr
    )
    assert "step" not in res.stdout


def test_a_restart_whose_sampler_state_differs_is_refused(scene, serial, tmp_path):
    from workflows.scenes.slope.scene import load_scene

    out = _copy_checkpoint(serial, tmp_path)
    with h5py.File(out / CHECKPOINT_NAME, "r+") as f:
        state = json.loads(f["crosscheck"].attrs["next_rng_state"])
        state["state"]["state"] += 1
        f["crosscheck"].attrs["next_rng_state"] = json.dumps(state)
    ckpt = read_checkpoint(out / CHECKPOINT_NAME)
    with pytest.raises(InputError, match="sampler"):
        check_restart(ckpt, load_scene(str(scene), {"loading.footing_steps": STEPS}))


def test_the_rve_file_is_checked_by_content(tmp_path):
    """Same scene text, another RVE file at the same path: refused by its SHA-256."""
    from coupler.provenance import package_version, rve_record
    from coupler.rve import default_rve_path, example_rve_path
    from workflows.run.checkpoint import Checkpoint, rng_state
    from workflows.scenes.slope.scene import load_scene

    rve_file = tmp_path / "my_rve.h5"
    shutil.copy(example_rve_path(), rve_file)
    path = tmp_path / "scene.toml"
    path.write_text(SCENE.format(rve=rve_file))
    scene = load_scene(str(path))
    seed = int(scene["crosscheck.seed"])
    ckpt = Checkpoint(
        path=tmp_path / CHECKPOINT_NAME,
        version=package_version(),
        git_commit="unknown",
        ranks=1,
        engine="native",
        scene=json.loads(json.dumps(scene.data)),
        rve_name=rve_file.name,
        rve_sha256=rve_record(rve_file)["sha256"],
        step=0,
        last_step=STEPS,
        z=np.zeros(1),
        load=None,
        evaluations={},
        crosscheck_seed=seed,
        next_rng_state=json.loads(json.dumps(rng_state(seed, 1))),
        steps=[],
    )
    check_restart(ckpt, scene)  # the same file: accepted
    shutil.copy(default_rve_path(), rve_file)
    with pytest.raises(InputError, match="SHA-256"):
        check_restart(ckpt, scene)


@pytest.mark.mpi
def test_two_rank_run_of_a_slope_file_equals_the_serial_slope_bitwise(scene, serial, tmp_path):
    """``mpiexec -n 2 twoscale run FILE`` (``scene = "slope"``) is the serial slope's run."""
    typed = tmp_path / "typed.toml"
    typed.write_text('scene = "slope"\n' + scene.read_text())
    out = tmp_path / "two"
    cmd = [sys.executable, "-m", "workflows.cli", "run", str(typed), "--out", str(out)]
    res = _run([_mpiexec(), "-n", "2", *cmd, "--set", f"loading.footing_steps={STEPS}"])
    assert res.returncode == 0, res.stderr
    assert differences(serial / "results.h5", out / "results.h5") == ["/@scene"]  # its source
    with h5py.File(serial / "results.h5") as a, h5py.File(out / "results.h5") as b:
        sa, sb = (json.loads(f.attrs["scene"]) for f in (a, b))
    assert sa.pop("source") != sb.pop("source") and sa == sb


@pytest.mark.mpi
@pytest.mark.parametrize("name", ["slope", "footing"])
def test_a_bad_override_under_mpi_is_one_line_and_exit_2(name, tmp_path):
    cmd = [sys.executable, "-m", "workflows.cli", "run", name, "--set", "nosection.key=1"]
    res = _run([_mpiexec(), "-n", "2", *cmd], timeout=120)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "unknown section [nosection]" in res.stderr and "Traceback" not in res.stderr


# -- commands that do not run under MPI ---------------------------------------------------


@pytest.mark.mpi
@pytest.mark.parametrize(
    "args",
    [["rve", "eval", "example", "--F", "1,0,0,1"], ["bench", "--quick", "--out", "{tmp}/b"]],
)
def test_commands_without_mpi_refuse_two_ranks_in_one_line(args, tmp_path):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    res = _run([_mpiexec(), "-n", "2", sys.executable, "-m", "workflows.cli", *args])
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "does not run under MPI (2 ranks)" in res.stderr
    assert res.stdout == "" and not (tmp_path / "b").exists()


@pytest.mark.mpi
def test_the_bench_row_times_one_and_two_ranks(scene):
    from workflows.benchsuite.mpi import mpi_row
    from workflows.benchsuite.report import _mpi

    row = mpi_row(engine="native", steps=1, scene=scene, progress=lambda line: None)
    assert [r["ranks"] for r in row["runs"]] == [1, 2] and row["available"] is True
    one, two = row["runs"]
    assert row["speedup_total"] == one["timings"]["total"] / two["timings"]["total"]
    assert all(r["cpu"] > 0 and r["wall"] > r["timings"]["total"] for r in row["runs"])
    text = "\n".join(_mpi(row))
    assert "| 2 |" in text and "speed-up" in text


def test_the_timings_line_is_read_back():
    line = "timings [s]: crosscheck 0.05, micro 4.16, assembly 0.51, total 19.25"
    assert parse_timings(f"step 0\n{line}\n") == {
        "crosscheck": 0.05,
        "micro": 4.16,
        "assembly": 0.51,
        "total": 19.25,
    }


def test_every_checkpoint_dataset_has_units(serial):
    from coupler.units import datasets_without_units

    assert datasets_without_units(serial / CHECKPOINT_NAME) == []
