"""Ctrl-C (a real SIGINT to a subprocess): one line, exit 130, nothing that looks whole."""

import signal
import subprocess
import sys
import time

import pytest


def interrupt_when(args, marker: str, cwd, timeout: float = 120.0, launcher=()):
    """Run ``twoscale args`` (after ``launcher``: ``mpiexec -n 2``); send SIGINT once a
    stderr/stdout line contains ``marker``.

    Returns (returncode, stdout+stderr text after the marker).
    """
    proc = subprocess.Popen(
        [*launcher, sys.executable, "-m", "workflows.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=cwd,
    )
    seen = []
    deadline = time.monotonic() + timeout
    try:
        for line in proc.stdout:
            seen.append(line)
            if marker in line:
                proc.send_signal(signal.SIGINT)
                break
            assert time.monotonic() < deadline, "marker never printed"
        else:
            pytest.fail(f"finished before {marker!r}: {''.join(seen)}")
        rest = proc.stdout.read()
        return proc.wait(timeout=60), rest
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_ctrl_c_in_generate_is_one_line_exit_130_and_leaves_no_file(tmp_path):
    out = tmp_path / "rve.h5"
    args = ["rve", "generate", "--particles", "1500", "--seed", "3", "-o", str(out)]
    code, rest = interrupt_when(args, "inserted", tmp_path)
    assert code == 130, rest
    assert "Traceback" not in rest and rest.strip().splitlines()[-1] == "twoscale: interrupted"
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_in_slope_is_one_line_exit_130_and_writes_nothing(tmp_path):
    scene = tmp_path / "small.toml"
    scene.write_text(
        "[mesh]\ncrest = [1, 2, 1, 1]\nembankment_rows = 2\nfoundation_rows = 1\n"
        "toe_columns = 2\n[material]\nrve = 'example'\n[crosscheck]\nsample = 0\n"
    )
    out = tmp_path / "out"
    args = ["slope", "--engine", "native", "--scene", str(scene), "--steps", "5000"]
    code, rest = interrupt_when([*args, "--out", str(out)], "step  1/5000", tmp_path)
    assert code == 130, rest
    assert "Traceback" not in rest and rest.strip().splitlines()[-1] == "twoscale: interrupted"
    # nothing that looks like a finished run: at most the restart point of the converged
    # steps, beside --out (workflows/run/checkpoint.py, for `twoscale slope --restart`)
    left = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*"))
    assert left in (["small.toml"], [".out.checkpoint.h5", "small.toml"]), left


@pytest.mark.mpi
def test_ctrl_c_on_two_ranks_ends_every_rank_exit_130(tmp_path):
    """One SIGINT to mpiexec (which forwards it to every rank): every rank ends, exit 130,
    one line; before, a rank left waiting in a collective kept both running (one at
    100 % CPU) until a second Ctrl-C, in about four runs of five."""
    from test_mpi import _mpiexec, _processes_writing

    scene = tmp_path / "small.toml"
    scene.write_text(
        "[mesh]\ncrest = [1, 2, 1, 1]\nembankment_rows = 2\nfoundation_rows = 1\n"
        "toe_columns = 2\n[material]\nrve = 'example'\n[crosscheck]\nsample = 0\n"
    )
    out = tmp_path / "out"
    args = ["slope", "--engine", "native", "--scene", str(scene), "--steps", "5000"]
    code, rest = interrupt_when(
        [*args, "--out", str(out)], "step  2/5000", tmp_path, launcher=(_mpiexec(), "-n", "2")
    )
    assert code == 130, rest
    assert "Traceback" not in rest and rest.strip().splitlines()[-1] == "twoscale: interrupted"
    assert rest.count("twoscale: interrupted") == 1  # rank 0 alone says it
    deadline = time.monotonic() + 30  # mpiexec's kill of the ranks takes a moment
    while _processes_writing(out) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _processes_writing(out) == []  # no rank left running
    left = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*"))
    assert left in (["small.toml"], [".out.checkpoint.h5", "small.toml"]), left


def test_a_ctrl_c_lost_in_a_weakref_callback_is_delivered_again():
    """A KeyboardInterrupt raised inside a weakref callback (a Ctrl-C during garbage
    collection) is one Python cannot raise: it printed "Exception ignored ..." with a
    traceback and the run went on (seen under mpiexec). The CLI's unraisable hook
    delivers it again to the main program, silently."""
    code = (
        "import sys, time, weakref\n"
        "from workflows.cli import _redeliver_interrupts\n"
        "sys.unraisablehook = _redeliver_interrupts(sys.unraisablehook)\n"
        "class A: pass\n"
        "def lost(ref): raise KeyboardInterrupt\n"
        "try:\n"
        "    a = A(); w = weakref.ref(a, lost); del a\n"
        "    t = time.monotonic()\n"
        "    while time.monotonic() - t < 20: pass\n"
        "    print('lost')\n"
        "except KeyboardInterrupt:\n"
        "    print('delivered again')\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.stdout.strip() == "delivered again" and res.stderr == "", res.stderr
