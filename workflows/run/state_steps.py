"""The load steps whose committed micro states go into ``results.h5`` (a scene's
``[output] states``, docs/scenes.md; issue 12 item 4).

A path-dependent micro law (relaxed kinematics, docs/relaxed.md) keeps a state per
Gauss point; ``results.h5`` gets ``/steps/<k>/micro_state/<field>`` on the last
converged step always, and on every step the scene names::

    [output]
    states = ["gravity", 5, "footing:10", "last"]

A name is one of

* an integer k >= 0: load step k, as numbered in ``results.h5`` (``/steps/<k>``) and
  in the progress lines (the slope: 0 is the dead load, 1..n the footing steps);
* ``"last"``: the last converged step (always written; a FAILED run's last
  converged (sub-)increment);
* ``"all"``: every step;
* a stage name of the schedule (the slope: ``"gravity"``, ``"footing"``): the
  stage's last step, the state at the end of that stage;
* ``"STAGE:J"``: the stage's J-th step, J = 1 .. the stage's step count.

A name that fits no step is a one-line :class:`~coupler.errors.InputError` listing
the names there are, whatever the kinematics.  Affine kinematics keep no state: the
names are then checked but nothing is written, and the run says so (a progress line
and a line in report.md, :func:`unwritten_note`), so that one scene file serves
``--kinematics affine`` and ``--kinematics relaxed`` alike.
"""

from __future__ import annotations

from coupler.errors import InputError

KEY = "output.states"
"""The scene key (section ``[output]``, key ``states``)."""

DEFAULT = ("last",)
"""Today's behaviour: the last converged step only."""

LAST, ALL = "last", "all"


def check_names(value, where: str) -> None:
    """One-line InputError unless ``value`` is a list of integers and strings."""
    ok = isinstance(value, list | tuple) and all(
        isinstance(v, str) or (isinstance(v, int) and not isinstance(v, bool)) for v in value
    )
    if not ok:
        raise InputError(
            f"{where}: must be a list of load steps (integers, 'last', 'all', stage names "
            f"or 'STAGE:J'), got {value!r}"
        )


def unwritten_note(names, stateful: bool) -> str | None:
    """The note of a run whose micro law keeps no state (affine kinematics) while
    ``names`` name steps besides "last"; None where there is nothing to say."""
    named = [n for n in names if n != LAST]
    if stateful or not named:
        return None
    return (
        f"output.states names {', '.join(repr(n) for n in named)}, but affine kinematics "
        "keep no micro state: none is written"
    )


def run_note(run) -> str | None:
    """:func:`unwritten_note` of a finished run (its scene's ``[output] states``; a
    stateful run has ``micro`` on its steps)."""
    names = ((run.scene or {}).get("output") or {}).get("states") or []
    return unwritten_note(names, any(st.micro is not None for st in run.steps))


def _known(stages) -> str:
    last = sum(int(s.steps) for s in stages) - 1
    words = [f"the steps 0..{last}", repr(LAST), repr(ALL)]
    words.append("a stage (" + ", ".join(repr(s.name) for s in stages) + ")")
    words.append("STAGE:J (" + ", ".join(f"{s.name}:1..{int(s.steps)}" for s in stages) + ")")
    return ", ".join(words)


def state_steps(names, stages, where: str) -> frozenset[int]:
    """The load-step indices ``names`` pick in the schedule ``stages`` (module docstring).

    ``"last"`` picks none here: the run loop writes the last converged step's states
    whatever the names.  Raises a one-line InputError naming what fits.
    """
    check_names(names, where)
    first, ends = {}, {}
    k = 0
    for stage in stages:
        first[stage.name], ends[stage.name] = k, k + int(stage.steps) - 1
        k += int(stage.steps)
    n = k
    out: set[int] = set()
    for name in names:
        if isinstance(name, int):
            if not 0 <= name < n:
                raise InputError(
                    f"{where}: step {name} is not in the schedule (known: {_known(stages)})"
                )
            out.add(name)
        elif name == LAST:
            continue
        elif name == ALL:
            out.update(range(n))
        elif name in ends:
            out.add(ends[name])
        else:
            stage, sep, j = name.rpartition(":")
            if not sep or stage not in first or not j.strip().isdigit():
                raise InputError(f"{where}: {name!r} names no load step (known: {_known(stages)})")
            j, count = int(j), ends[stage] - first[stage] + 1
            if not 1 <= j <= count:
                raise InputError(f"{where}: {name!r}: stage {stage!r} has steps 1..{count}")
            out.add(first[stage] + j - 1)
    return frozenset(out)


def check_states(data: dict, src: str, stages) -> None:
    """A scene's ``[output] states`` (``data["output"]["states"]``) against its schedule
    ``stages``, at load (before any work)."""
    state_steps(data["output"]["states"], stages, f"{src}: {KEY}")


__all__ = [
    "ALL",
    "DEFAULT",
    "KEY",
    "LAST",
    "check_names",
    "check_states",
    "run_note",
    "state_steps",
    "unwritten_note",
]
