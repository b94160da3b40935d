"""A slope --out folder is always one whole run (issue 9 item 10): reruns killed
with SIGKILL or SIGINT while writing leave the earlier run intact, and the next
run removes what the killed one left."""

import hashlib
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from macro_small import SMALL_MESH_TOML

from workflows.output.results import read_results
from workflows.run.checkpoint import CHECKPOINT_NAME, read_checkpoint

SCENE = (
    SMALL_MESH_TOML
    + """[material]
rve = "example"
[solver]
engine = "native"
[crosscheck]
sample = 0
"""
)


def _slope(scene, out, steps):
    args = [sys.executable, "-m", "workflows.cli", "slope", "--scene", str(scene)]
    return args + ["--out", str(out), "--steps", str(steps)]


def _digest(folder) -> dict:
    """Every file of the run folder, its checkpoint.h5 included: a rerun writes its own
    checkpoint beside the folder until its outputs are swapped in (docs/mpi.md)."""
    files = sorted(folder.iterdir())
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


def _assert_one_run(out, steps: int):
    """Every file of ``out`` tells of the same run of ``steps`` footing steps."""
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]
    run = read_results(out / "results.h5")
    assert [s.index for s in run.steps] == list(range(steps + 1))
    csv_steps = {line.split(",")[0] for line in (out / "newton.csv").read_text().splitlines()[1:]}
    assert csv_steps == {str(k) for k in range(steps + 1)}
    assert f"Final step {steps} " in (out / "report.md").read_text()
    assert read_checkpoint(out / CHECKPOINT_NAME).step == steps  # the run's last checkpoint


def _kill_while_writing(args, parent, name, files: int, sig) -> int:
    """Start ``args``; send ``sig`` once its staging folder beside ``parent / name`` holds
    ``files`` entries.  Returns the exit status."""
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            stages = list(parent.glob(f".{name}.*.partial"))
            if stages and len(list(stages[0].iterdir())) >= files:
                proc.send_signal(sig)
                return proc.wait(timeout=60)
            time.sleep(0.002)
        pytest.fail(f"the run ended before the signal (rc {proc.returncode}): {proc.stderr.read()}")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    path = tmp_path_factory.mktemp("scene") / "small.toml"
    path.write_text(SCENE)
    return path


@pytest.mark.slow  # three slope runs each (~20 s on the loaded 2-core machine)
@pytest.mark.parametrize(
    "sig, files", [(signal.SIGKILL, 1), (signal.SIGKILL, 11), (signal.SIGINT, 6)]
)
def test_a_rerun_killed_while_writing_leaves_the_earlier_run_whole(tmp_path, scene, sig, files):
    out = tmp_path / "out"
    assert subprocess.run(_slope(scene, out, 1), capture_output=True).returncode == 0
    _assert_one_run(out, 1)
    (out / ".von_mises.png.x1y2.tmp").write_bytes(b"left by an older kill")
    before = _digest(out)
    code = _kill_while_writing(_slope(scene, out, 3), tmp_path, "out", files, sig)
    assert code == (130 if sig == signal.SIGINT else -signal.SIGKILL)
    if _digest(out) != before:  # the signal came just after the swap: the new run, whole
        assert files > 1
        _assert_one_run(out, 3)
    # else: the earlier run, byte for byte
    left = list(tmp_path.glob(".out.*"))
    staged = list(tmp_path.glob(".out.*.partial"))
    assert len(staged) <= (0 if sig == signal.SIGINT else 1)  # Ctrl-C cleans up itself
    if _digest(out) == before:  # killed before the swap: its restart point stays beside out
        assert read_checkpoint(tmp_path / ".out.checkpoint.h5").step == 3
    # the next run replaces the folder as a whole and removes the killed run's leftovers
    res = subprocess.run(_slope(scene, out, 2), capture_output=True, text=True)
    assert res.returncode == 0
    assert ("removed .out." in res.stdout) == bool(left)  # reported
    _assert_one_run(out, 2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_an_out_folder_with_other_files_is_refused_before_any_work(tmp_path, scene):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    res = subprocess.run(_slope(scene, out, 1), capture_output=True, text=True)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "notes.txt" in res.stderr
    assert "step" not in res.stdout
    assert [p.name for p in out.iterdir()] == ["notes.txt"]


def test_the_current_folder_is_refused_as_out(tmp_path, scene):
    here = tmp_path / "empty"
    here.mkdir()
    res = subprocess.run(_slope(scene, ".", 1), capture_output=True, text=True, cwd=here)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "current folder" in res.stderr
    assert here.is_dir() and not list(here.iterdir())


def _assert_stopped_on_a_full_disk(res, tmp_path, reason: str, stopped_at: str):
    """Exit 2 in one line naming the file (no traceback, no crash); no run folder, no
    temporary or staging file; the last checkpoint beside --out whole."""
    assert res.returncode == 2, (res.returncode, res.stderr[-3000:])
    assert res.stderr.count("\n") == 1 and reason in res.stderr and stopped_at in res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == [".out.checkpoint.h5"]
    assert read_checkpoint(tmp_path / ".out.checkpoint.h5").step >= 0


@pytest.mark.parametrize(
    "cap, stopped_at",
    [(100_000, ".out.checkpoint.h5"), (200_000, "out/slope.h5")],  # a checkpoint, the outputs
)
def test_a_write_past_a_file_size_cap_is_one_line_and_exit_2(tmp_path, scene, cap, stopped_at):
    """Every file capped (RLIMIT_FSIZE: EFBIG, as ENOSPC for the writers): a checkpoint
    during the run or slope.h5 among the outputs fails; it used to be ~28 h5py tracebacks
    and a segmentation fault (exit 139)."""
    from full_disk import file_size_limit

    res = subprocess.run(
        _slope(scene, tmp_path / "out", 8),
        capture_output=True,
        text=True,
        preexec_fn=file_size_limit(cap),
    )
    _assert_stopped_on_a_full_disk(res, tmp_path, "File too large", stopped_at)


def test_a_full_disk_is_one_line_and_exit_2(tmp_path, scene):
    """A real full disk (ENOSPC): a 300 kB tmpfs at the folder of --out (in a mount
    namespace of its own), which the checkpoints fit and the outputs do not."""
    from full_disk import can_mount_tmpfs, on_small_tmpfs

    disk = tmp_path / "disk"
    disk.mkdir()
    if not can_mount_tmpfs(disk):
        pytest.skip("no mount namespace for a tmpfs here (unshare --mount --map-root-user)")
    out = disk / "out"
    cmd = on_small_tmpfs(_slope(scene, out, 8), disk, "300k", disk / ".out.checkpoint.h5")
    res = subprocess.run(cmd, capture_output=True, text=True)
    lines = res.stdout.splitlines()
    assert "rc 2" in lines, (res.stdout[-2000:], res.stderr[-3000:])
    assert res.stderr.count("\n") == 1 and "No space left on device" in res.stderr
    assert "out/slope.h5" in res.stderr
    assert lines[lines.index("rc 2") + 1 :] == [".out.checkpoint.h5", "checkpoint step 8"]


def _start_and_wait_for_checkpoint(cmd, checkpoint):
    """Start ``cmd``; return the process once its first checkpoint exists (it runs)."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not checkpoint.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"no checkpoint (rc {proc.poll()}): {proc.stderr.read()}")
        time.sleep(0.01)
    return proc


def test_a_second_run_into_the_same_out_is_refused_naming_the_first(tmp_path, scene):
    """A lock beside --out, held by the running run (flock): a second run, a --restart
    too, is refused in one line naming it, before any work (it used to delete the
    first's live checkpoint as 'interrupted' and replace its results); the lock of a
    killed run does not hold (the kernel releases it), and a run removes its lock."""
    out, running = tmp_path / "out", tmp_path / ".out.checkpoint.h5"
    first = _start_and_wait_for_checkpoint(_slope(scene, out, 5000), running)
    try:
        for extra in ([], ["--restart"]):
            res = subprocess.run(_slope(scene, out, 2) + extra, capture_output=True, text=True)
            assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
            assert f"another run is writing it (pid {first.pid} " in res.stderr
            assert "step" not in res.stdout and running.exists()
    finally:
        first.kill()
        first.wait()
    assert (tmp_path / ".out-lock").exists()  # the killed run's file, no longer locked
    res = subprocess.run(_slope(scene, out, 1), capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    _assert_one_run(out, 1)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


@pytest.mark.parametrize("inside", [False, True])
def test_an_out_on_a_read_only_mount_is_refused_before_any_work(tmp_path, scene, inside):
    """--out a read-only mount point (the run could not rename its folder into place:
    "Device or resource busy" after every step, no outputs) or a new folder inside one
    (nothing can be written there): one line, exit 2, before the first step."""
    from full_disk import can_mount_tmpfs, on_read_only_bind

    source, target = tmp_path / "source", tmp_path / "mounted"
    source.mkdir()
    target.mkdir()
    if not can_mount_tmpfs(target):
        pytest.skip("no mount namespace here (unshare --mount --map-root-user)")
    out = target / "new" if inside else target
    res = subprocess.run(
        on_read_only_bind(_slope(scene, out, 2), source, target), capture_output=True, text=True
    )
    assert res.returncode == 2 and res.stderr.count("\n") == 1, (res.returncode, res.stderr)
    assert ("not writable" if inside else "is a mount point") in res.stderr
    assert "step" not in res.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mounted", "source"]


def test_a_mount_point_is_told_from_a_folder(tmp_path):
    from workflows.output.writer import is_mount_point

    assert is_mount_point("/") and not is_mount_point(tmp_path)
    if Path("/proc/self/mountinfo").exists():
        assert is_mount_point("/proc")
