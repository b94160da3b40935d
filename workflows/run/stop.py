"""Stopping a run on purpose: a wall-clock limit or a signal (SIGTERM), not a failure.

A researcher on a cluster gives the job's time (``--wall-limit SECONDS``, counted from
the command's start) or lets the scheduler send SIGTERM at the job's end.  Either way the
run ends *cleanly*: every converged load step is written (results.h5, the figures,
report.md, run.json), its checkpoint is kept for ``--restart`` (which continues bitwise
as an uninterrupted run would), the reports say ``STOPPED``, never ``FAILED``, and the
command exits with :data:`STOPPED` (3).

When it stops:

* the wall limit is checked before every load step: a step that starts before the limit
  is finished (the step that crosses it), no step starts after it.  ``--restart
  --wall-limit 0`` therefore solves nothing and writes the checkpoint's steps again
  (the figures and the report of a kept record, e.g. with newer writers);
* SIGTERM serially abandons the load step in progress at once (its iterations are lost,
  the converged steps before it are not: schedulers kill soon after SIGTERM, and a step
  of a relaxed frictional RVE slope takes up to 20 min); one that arrives while a step
  is being committed or its checkpoint written stops the run after that, as does every
  SIGTERM under MPI (the ranks agree on it at the next step boundary, so none is left in
  a collective).

``StopRule.record`` is what the run keeps (``Run.stopped``: reason, the signal's name,
the limit and the elapsed wall time [s]); ``workflows/run/runner.py`` adds where.
"""

from __future__ import annotations

import contextlib
import signal
import time

STOPPED = 3
"""The exit code of a run stopped by its wall limit or a signal (resumable)."""


class _Abandon(BaseException):
    """Raised by the signal handler inside a load step (a BaseException, as
    KeyboardInterrupt, so that no ``except Exception`` of the solver swallows it)."""


class StopRule:
    """When a run stops on purpose (module docstring).

    Parameters
    ----------
    wall_limit : float or None
        Seconds of wall-clock time after ``start`` past which no load step starts [s].
    clock : callable
        Returns the time [s] (``time.monotonic``; tests give a counter).
    start : float or None
        The clock's reading the limit counts from (None: now).
    """

    def __init__(self, wall_limit=None, clock=time.monotonic, start=None):
        self.wall_limit = None if wall_limit is None else float(wall_limit)
        self.clock = clock
        self.start = clock() if start is None else float(start)
        self.signal = None  # the name of the signal received ("SIGTERM")
        self.record = None
        self._abandonable = False

    def elapsed(self) -> float:
        """Wall time since ``start`` [s]."""
        return float(self.clock() - self.start)

    def due(self, comm=None) -> bool:
        """At a step boundary: whether the run stops now (sets :attr:`record`).

        Under MPI rank 0 decides (its clock and every rank's signal) and tells every rank."""
        reason = self._reason()
        if comm is not None:
            from coupler import parallel

            got = comm.allgather(self.signal)
            self.signal = next((s for s in got if s is not None), None)
            reason = comm.bcast(self._reason() if parallel.rank(comm) == 0 else None, root=0)
        if reason is not None:
            self.record = self._make_record(reason)
        return reason is not None

    def _reason(self) -> str | None:
        if self.signal is not None:
            return "signal"
        if self.wall_limit is not None and self.elapsed() >= self.wall_limit:
            return "wall limit"
        return None

    def _make_record(self, reason: str) -> dict:
        rec = {"reason": reason, "elapsed": self.elapsed()}
        if self.signal is not None:
            rec["signal"] = self.signal
        if self.wall_limit is not None:
            rec["wall_limit"] = self.wall_limit
        return rec

    def arm(self, comm=None) -> None:
        """The solve of a load step begins: serially, a signal now abandons it."""
        self._abandonable = comm is None

    def disarm(self) -> None:
        """The step is solved (its commit and checkpoint follow): a signal waits."""
        self._abandonable = False

    def abandoned(self, exc: BaseException) -> bool:
        """Whether ``exc`` is the abandon of a step by a signal (then :attr:`record`
        says so: reason "signal", ``abandoned``)."""
        if not isinstance(exc, _Abandon):
            return False
        self._abandonable = False
        self.record = {**self._make_record("signal"), "abandoned": True}
        return True

    def on_signal(self, signum, frame=None) -> None:
        """The handler of SIGTERM (:func:`handling_signals`)."""
        self.signal = signal.Signals(signum).name
        if self._abandonable:
            self._abandonable = False
            raise _Abandon

    @property
    def stopped(self) -> bool:
        return self.record is not None


@contextlib.contextmanager
def handling_signals(rule: StopRule, signals=(signal.SIGTERM,)):
    """Route ``signals`` to ``rule`` while the block runs (main thread only), then put
    the previous handlers back."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield rule
        return
    before = {s: signal.signal(s, rule.on_signal) for s in signals}
    try:
        yield rule
    finally:
        for s, h in before.items():
            signal.signal(s, h)


class RunStopped(Exception):
    """A run that stopped on purpose after writing its converged steps (exit 3).

    ``run`` is the run record (``run.stopped`` says why and where)."""

    def __init__(self, message: str, run=None):
        super().__init__(message)
        self.run = run


def stop_message(stopped: dict) -> str:
    """One line: ``stopped (wall limit 3600 s) at step 7 of 20, load factor 0.35``."""
    why = stopped["reason"]
    if why == "signal":
        why = f"signal {stopped.get('signal', '')}".strip()
    elif "wall_limit" in stopped:
        why = f"wall limit {stopped['wall_limit']:g} s"
    where = (
        f"at step {stopped['step']} of {stopped['last_step']}, "
        f"load factor {stopped['load_factor']:.6g}"
        if stopped.get("step") is not None
        else "before any load step converged"
    )
    return f"stopped ({why}) {where}"


__all__ = ["STOPPED", "RunStopped", "StopRule", "handling_signals", "stop_message"]
