"""MPI for the commands that run under ``mpiexec`` (docs/mpi.md).

A plain ``twoscale ...`` never imports mpi4py here: :func:`launched_size`
reads the size from the launcher's environment (MPICH/Hydra and Intel MPI
``PMI_SIZE``, Open MPI ``OMPI_COMM_WORLD_SIZE``; a PMIx launch such as
``srun --mpi=pmix`` asks MPI itself), and only a size above 1 starts MPI.

The runs are SPMD: every rank makes the same deterministic macro solve and
only the micro evaluation is split (``coupler.micro.state.distributed``); rank 0
alone prints and writes.  Waits of ranks with nothing to do (rank 0 writes
the outputs, the others wait for its exit code) sleep instead of spinning
(:func:`quiet_wait`), so a waiting rank leaves its core to the others.

A Ctrl-C ends every rank (:func:`end_every_rank_on_interrupt`): mpiexec forwards
SIGINT to every rank, but a rank waiting in a collective that another rank has left
(for its KeyboardInterrupt) never returns to Python to raise its own, and the run hung
(issue 27 item 5).  Rank 0 aborts every rank (``MPI_Abort``, exit 130) once its
KeyboardInterrupt has cleaned up (temporary files, the staging folder), and a watchdog
thread, woken by the signal itself, aborts them where the main thread cannot.
"""

from __future__ import annotations

import os
import signal
import socket
import sys
import threading
import time

_SIZE_VARIABLES = ("PMI_SIZE", "OMPI_COMM_WORLD_SIZE")
_POLL = 0.005  # s between tests of a pending collective while waiting


def launched_size() -> int:
    """Number of ranks the launcher started (1 outside ``mpiexec``), without starting MPI."""
    for name in _SIZE_VARIABLES:
        value = os.environ.get(name, "")
        if value.isdigit():
            return int(value)
    if "PMIX_RANK" in os.environ:  # PMIx says the rank, not the size: ask MPI
        from mpi4py import MPI

        return MPI.COMM_WORLD.Get_size()
    return 1


def world():
    """``MPI.COMM_WORLD`` when the command runs on more than one rank, else None."""
    if launched_size() <= 1:
        return None
    from mpi4py import MPI

    return MPI.COMM_WORLD if MPI.COMM_WORLD.Get_size() > 1 else None


def rank(comm=None) -> int:
    """This process's rank in ``comm`` (0 for a serial run, ``comm`` None)."""
    return 0 if comm is None else comm.Get_rank()


def size(comm=None) -> int:
    """Ranks in ``comm`` (1 for a serial run)."""
    return 1 if comm is None else comm.Get_size()


def cores() -> int:
    """Cores this process may run on (its CPU affinity)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def gauss_point_threads() -> int:
    """Threads an engine shares a batch's Gauss points on when none are asked for: the
    cores this process may use, capped by numba's thread count (:func:`set_numba_threads`
    sets it per MPI rank, so ranks x threads <= cores on a node)."""
    import numba

    return max(1, min(cores(), numba.get_num_threads()))


def threads_per_rank(comm) -> int:
    """Threads each rank may use so that ranks x threads <= cores on every node (>= 1)."""
    from mpi4py import MPI

    node = comm.Split_type(MPI.COMM_TYPE_SHARED)
    try:
        on_node = node.Get_size()
    finally:
        node.Free()
    return max(1, cores() // on_node)


def set_numba_threads(n: int) -> None:
    """Use ``n`` numba threads in this process (before or after numba is imported)."""
    import sys

    numba = sys.modules.get("numba")
    if numba is None:  # read by numba at import: its thread pool is sized from it
        os.environ["NUMBA_NUM_THREADS"] = str(n)
        return
    numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))


def quiet_wait(request) -> None:
    """Wait for a non-blocking MPI request, sleeping between tests (no busy wait)."""
    while not request.Test():
        time.sleep(_POLL)


def share_outcome(comm, error: Exception | None, root: int = 0) -> None:
    """Raise on every rank what ``root`` raised (its ``error``), or return on every rank.

    For work only ``root`` does (writing a checkpoint): the other ranks must not
    carry on into the next collective while ``root`` stops.  ``root`` re-raises
    its own exception; the others a rebuilt one of the same class and message.
    """
    if comm is None:
        if error is not None:
            raise error
        return
    mine = comm.Get_rank() == root
    payload = None if error is None else (type(error), str(error))
    shared = comm.bcast(payload if mine else None, root=root)
    if shared is None:
        return
    if mine:
        raise error
    cls, message = shared
    try:
        raise cls(message)
    except TypeError:  # a class whose constructor takes other arguments
        raise RuntimeError(f"{cls.__name__}: {message}") from None


def agree_exit_code(comm, code: int) -> int:
    """The largest exit code over the ranks (each rank waits quietly for the others).

    Rank 0 alone writes the outputs, so only it knows whether that worked;
    with this every rank ends with the same code.
    """
    import numpy as np
    from mpi4py import MPI

    send = np.array([code], dtype=np.int64)
    recv = np.empty_like(send)
    quiet_wait(comm.Iallreduce(send, recv, op=MPI.MAX))
    return int(recv[0])


INTERRUPT_GRACE = 3.0
"""Seconds rank 0's main thread has after a Ctrl-C to clean up and abort every rank;
past them (it waits in a collective, or in a long C call) its watchdog aborts."""

PEER_GRACE = 20.0
"""Seconds the other ranks wait after a Ctrl-C for rank 0 to abort them; past them (rank
0 got no SIGINT) they abort every rank themselves."""

INTERRUPTED = 130
"""The exit code of an interrupted run (128 + SIGINT)."""

_told = threading.Event()
_WAKEUP: list = []


def say_interrupted(comm=None) -> None:
    """``twoscale: interrupted`` on stderr, once, from rank 0."""
    if rank(comm) == 0 and not _told.is_set():
        _told.set()
        sys.stderr.write("twoscale: interrupted\n")
        sys.stderr.flush()


_BEFORE_ABORT: list = []


def before_abort(cleanup) -> object:
    """Have :func:`abort` call ``cleanup()`` first (e.g. remove a lock file); returns a
    function that undoes this."""
    _BEFORE_ABORT.append(cleanup)
    return lambda: _BEFORE_ABORT.remove(cleanup) if cleanup in _BEFORE_ABORT else None


def abort(comm, code: int = INTERRUPTED) -> None:
    """End every rank of ``comm`` now with exit code ``code`` (``MPI_Abort``), after the
    :func:`before_abort` cleanups; MPICH's own abort message is silenced (the caller has
    said what happened)."""
    for cleanup in list(_BEFORE_ABORT):
        try:
            cleanup()
        except Exception:  # best effort: the abort must happen
            pass
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os.dup2(os.open(os.devnull, os.O_WRONLY), 2)
    comm.Abort(code)


def end_interrupted(comm) -> None:
    """After a KeyboardInterrupt has cleaned up on this rank: rank 0 aborts every rank;
    another rank waits for that (it would otherwise leave rank 0 in a collective), and
    aborts every rank itself after :data:`PEER_GRACE`.  Serially: nothing to do."""
    if comm is None:
        return
    if rank(comm) != 0:
        time.sleep(PEER_GRACE)
    abort(comm, INTERRUPTED)


def end_every_rank_on_interrupt(comm) -> None:
    """Under MPI: one Ctrl-C ends every rank, exit 130 (module docstring).

    The signal wakes a watchdog thread (``signal.set_wakeup_fd``: written by the C
    signal handler even while the main thread waits inside MPI); after
    :data:`INTERRUPT_GRACE` (rank 0) or :data:`PEER_GRACE` (the others) it says so and
    aborts every rank, unless the main thread's KeyboardInterrupt has done it first
    (:func:`end_interrupted`).  Serially, or off the main thread: nothing changes.
    """
    if comm is None or threading.current_thread() is not threading.main_thread():
        return
    reader, writer = socket.socketpair()
    writer.setblocking(False)
    signal.set_wakeup_fd(writer.fileno(), warn_on_full_buffer=False)
    grace = INTERRUPT_GRACE if rank(comm) == 0 else PEER_GRACE

    def watch():
        while signal.SIGINT not in reader.recv(64):
            pass
        time.sleep(grace)
        say_interrupted(comm)
        abort(comm, INTERRUPTED)

    _WAKEUP[:] = [reader, writer]  # they live as long as the process, as the thread
    threading.Thread(target=watch, name="twoscale-interrupt", daemon=True).start()


__all__ = [
    "abort",
    "before_abort",
    "end_every_rank_on_interrupt",
    "end_interrupted",
    "say_interrupted",
    "agree_exit_code",
    "cores",
    "launched_size",
    "quiet_wait",
    "rank",
    "gauss_point_threads",
    "set_numba_threads",
    "share_outcome",
    "size",
    "threads_per_rank",
    "world",
]
