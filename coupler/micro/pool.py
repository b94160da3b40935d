"""A pool of engine instances sharing one batch's Gauss points, one thread each.

An engine whose evaluation is a pure function of F (the affine LAMMPS engine,
docs/lammps_engine.md), or of (F, committed state) (the relaxed LAMMPS engine), gives
the same bits for a Gauss point whichever instance evaluates it, so a batch can be cut
into contiguous blocks, one per instance, each evaluated in its own thread and the
responses joined in batch order.  This pays only
where the evaluation releases the GIL: LAMMPS library calls through ctypes do, and
so do the engine's compiled kernels (``nogil=True``).

The first block runs in the calling thread on the engine itself (the primary), the
others on helpers made on the first batch that needs them.  A block that fails
raises in the caller; with several failing blocks the first block's error, with
``F[k]`` in its message renumbered to the index in the whole batch (as a single
instance says).
"""

from __future__ import annotations

import re
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from coupler.errors import InputError
from coupler.micro.engine import MicroResponse

_BATCH_INDEX = re.compile(r"\bF\[(\d+)\]")


def check_threads(threads, engine: str) -> int | None:
    """``threads`` as an int (None stays None); anything but a positive integer is a
    one-line InputError naming ``engine``."""
    if threads is None:
        return None
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise InputError(f"{engine}: threads must be a positive integer, got {threads!r}")
    return int(threads)


def block_bounds(M: int, parts: int) -> np.ndarray:
    """``parts + 1`` bounds cutting ``M`` Gauss points into contiguous blocks of equal
    counts (the first ones one longer)."""
    return np.linspace(0, M, parts + 1).round().astype(np.int64)


def _reindexed(exc: BaseException, offset: int) -> BaseException:
    """``exc`` with ``F[k]`` in its message read as ``F[offset + k]`` (same class)."""
    message = str(exc)
    if offset == 0 or not _BATCH_INDEX.search(message):
        return exc
    try:
        return type(exc)(_BATCH_INDEX.sub(lambda m: f"F[{offset + int(m.group(1))}]", message))
    except Exception:  # a class whose constructor takes other arguments
        return exc


def join_responses(parts: list[MicroResponse]) -> MicroResponse:
    """One response from the responses of consecutive blocks, in batch order."""
    tangent = None if parts[0].tangent is None else np.concatenate([p.tangent for p in parts])
    return MicroResponse(
        np.concatenate([p.energy for p in parts]),
        np.concatenate([p.first_piola for p in parts]),
        tangent,
        np.concatenate([p.contacts for p in parts]),
    )


def pool_size(threads: int | None, engine: str) -> int:
    """Instances of a LAMMPS pool: ``threads``, default ``parallel.gauss_point_threads()``;
    more than one needs MPI_THREAD_MULTIPLE (each instance calls MPI from its own thread):
    refused in one line when asked for, 1 by default."""
    from mpi4py import MPI

    from coupler.parallel import gauss_point_threads

    size = gauss_point_threads() if threads is None else threads
    if size > 1 and MPI.Query_thread() < MPI.THREAD_MULTIPLE:
        if threads is not None:
            raise InputError(
                f"{engine}: threads={threads} needs MPI_THREAD_MULTIPLE; this MPI was "
                "initialised with less (use threads = 1)"
            )
        return 1
    return size


def own_self_communicator():
    """A duplicate of ``MPI.COMM_SELF`` for one helper instance (MPI forbids concurrent
    collectives of several threads on one communicator); the caller frees it."""
    from mpi4py import MPI

    return MPI.COMM_SELF.Dup()


class InstancePool:
    """``size`` instances of one engine: the primary and ``size - 1`` helpers.

    Parameters
    ----------
    primary : engine
        Evaluates the first block, in the calling thread.
    make_helper : callable
        ``make_helper()``: a new single-instance engine like the primary (with ``close()``).
    size : int
        Instances (threads) sharing a batch, >= 2.
    evaluate : str, optional
        Name of the engines' single-instance batch method, ``method(F, tangent=...)``,
        for :meth:`evaluate`.
    """

    def __init__(self, primary, make_helper, size: int, evaluate: str | None = None):
        self.primary = primary
        self.make_helper = make_helper
        self.size = int(size)
        self.method = evaluate
        self.helpers: list = []
        self._executor: ThreadPoolExecutor | None = None

    def _start(self) -> None:
        """The helpers and their threads, made once (in the calling thread)."""
        while len(self.helpers) < self.size - 1:
            self.helpers.append(self.make_helper())
        if self._executor is None:
            self._executor = ThreadPoolExecutor(self.size - 1, thread_name_prefix="lammps-pool")

    def map_blocks(self, M: int, block, *, renumber: bool = True) -> list:
        """``[block(instance, a, b) for each block a:b]`` of M Gauss points, the blocks in
        threads; the first failing block's error is raised (``renumber``: with ``F[k]``
        read as the index in the whole batch)."""
        parts = min(self.size, M)
        bounds = block_bounds(M, parts)
        self._start()
        engines = [self.primary, *self.helpers[: parts - 1]]
        futures = [
            self._executor.submit(block, engines[b], int(bounds[b]), int(bounds[b + 1]))
            for b in range(1, parts)
        ]
        results: list = [None] * parts
        errors: list = [None] * parts
        try:
            results[0] = block(self.primary, 0, int(bounds[1]))
        except Exception as exc:
            errors[0] = exc
        for b, future in enumerate(futures, start=1):
            try:
                results[b] = future.result()
            except Exception as exc:
                errors[b] = exc
        for b, exc in enumerate(errors):
            if exc is None:
                continue
            renumbered = _reindexed(exc, int(bounds[b])) if renumber else exc
            if renumbered is exc:
                raise exc
            raise renumbered from exc
        return results

    def evaluate(self, F: np.ndarray, *, tangent: bool) -> MicroResponse:
        """The response of the checked batch F (M, d, d), blocks shared by the instances."""

        def block(engine, a, b):
            return getattr(engine, self.method)(F[a:b], tangent=tangent)

        return join_responses(self.map_blocks(len(F), block))

    def close(self) -> None:
        """Close the helpers and stop their threads (idempotent)."""
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None
        helpers, self.helpers = self.helpers, []
        for helper in helpers:
            helper.close()
