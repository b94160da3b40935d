"""One run at a time per ``--out`` folder (issue 27 item 7).

A run takes the lock ``.<out>-lock`` beside its ``--out`` folder (next to its running
checkpoint, ``workflows/run/checkpoint.py``) before any work and holds it until it ends:
an exclusive ``flock`` on the file, which the operating system releases when the process
ends, however it ends, so a killed run never leaves a lock that holds.  A second run
into the same folder meanwhile is refused in one line naming the run that holds it (its
process id, host, start and command line, which the holder writes into the file).
Under MPI rank 0 holds the lock and every rank learns the outcome.  The holder removes
the file when it is done (a new holder checks that the file it locked is still the one
at the path, so a removal cannot let two runs hold it).
"""

from __future__ import annotations

import fcntl
import os
import socket
import sys
from contextlib import contextmanager
from pathlib import Path

from coupler import parallel
from coupler.errors import InputError
from coupler.provenance import utc_now


def lock_path(out_dir) -> Path:
    """``<parent>/.<out>-lock``: the lock of the runs into ``out_dir`` (not ``.<out>.*``,
    the names of what a killed run leaves and the next one removes)."""
    out = Path(os.path.realpath(out_dir))
    return out.parent / f".{out.name}-lock"


def _holder(fd: int) -> str:
    try:
        text = os.pread(fd, 4096, 0).decode("utf-8", "replace").strip()
    except OSError:
        text = ""
    return text or "a run that has not said who it is yet"


def acquire(out_dir) -> int:
    """Lock ``out_dir`` for this process: the open file descriptor of the held lock.

    InputError (one line) when another run holds it; OSError when the lock file cannot
    be made (its folder is made if missing)."""
    path = lock_path(out_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            who = _holder(fd)
            os.close(fd)
            raise InputError(
                f"--out {out_dir}: another run is writing it ({who}); wait for it to end, "
                "or give another --out"
            ) from None
        try:  # the file locked may have been removed by the holder before: lock the new one
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    os.ftruncate(fd, 0)
    who = f"pid {os.getpid()} on {socket.gethostname()}, since {utc_now()}: {' '.join(sys.argv)}"
    os.pwrite(fd, (who + "\n").encode(), 0)
    return fd


def release(out_dir, fd: int) -> None:
    """Remove the lock file (while it is held) and release it."""
    try:
        os.unlink(lock_path(out_dir))
    except FileNotFoundError:
        pass
    finally:
        os.close(fd)


@contextmanager
def holding(out_dir, comm=None):
    """Hold the lock of ``out_dir`` for the block (rank 0 under MPI; a refusal is raised
    on every rank).  ``out_dir`` None: nothing to lock."""
    if out_dir is None:
        yield
        return
    fd, error = None, None
    if parallel.rank(comm) == 0:
        try:
            fd = acquire(out_dir)
        except (InputError, OSError) as exc:
            error = exc
    parallel.share_outcome(comm, error)
    path = lock_path(out_dir)
    forget = parallel.before_abort(lambda: path.unlink(missing_ok=True))
    try:
        yield
    finally:
        forget()
        if fd is not None:
            release(out_dir, fd)
