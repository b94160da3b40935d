"""Everything a run writes, for every scene (issue 11 item 2), from a :class:`Run`.

``write_all(out_dir, run)`` writes, each file atomically:

* ``results.h5`` (the full record, ``workflows/output/results.py``);
* ``<kind>.xdmf``, ``<kind>_gauss.xdmf`` + ``<kind>.h5`` (ParaView; the slope: ``slope.*``);
* the scene's own files (a :class:`SceneWriter`: the slope's figures, Newton and
  Table 2 tables, ``workflows/scenes/slope/output.py``);
* ``report.md`` and ``run.json`` (the scene writer's: the generic ones of
  ``workflows/output/report.py`` unless a scene has its own).

A run that lists its outputs (``Run.outputs``, a scene's ``outputs = [...]``)
gets results.h5, report.md, run.json and those of the others it lists only.

``write_run_folder(out_dir, run)`` is what the commands use: it writes
the same files into a fresh staging folder beside ``out_dir`` and swaps it in
when all are written (``coupler.atomic_files.atomic_folder``), so ``out_dir`` is
always one whole run: the previous one (after an interrupt or a kill) or the
new one, never a mix.  ``check_out_folder`` refuses, before any work, an
``out_dir`` that holds files other than a run's: those would be lost.
A run's checkpoint (``workflows/run/checkpoint.py``), written beside ``out_dir``
after each of its steps, goes into the new folder with the outputs as
``run.checkpoint.h5``.
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import numpy as np

from coupler.atomic_files import atomic_folder, remove_leftovers, write_text
from coupler.errors import InputError
from workflows.output.results import write_results
from workflows.output.xdmf import write_xdmf, xdmf_names
from workflows.run.checkpoint import CHECKPOINT_NAME, checkpoint_path, running_checkpoint_path

ALWAYS = ("results.h5", "report.md", "run.json")
"""What every run folder holds, whatever outputs a scene lists."""

CARRIED_NAMES = (CHECKPOINT_NAME,)
"""Files of a run folder written during the run, not by ``write_all``: the last
checkpoint (workflows/run/checkpoint.py) goes into the new folder with the outputs."""


class SceneWriter:
    """A scene's own outputs; this base writes none and the generic report.

    Attributes
    ----------
    names : tuple of str
        The files :meth:`write` may write (figures, tables).
    """

    names: tuple = ()
    #: the key of the scene's summary in what :meth:`write` returns: run.json gets it
    #: under that key and report.md its :meth:`summary_lines` before "## Reading"
    summary_key: str | None = None
    #: report.md's title (None: the generic one)
    title: str | None = None

    def write(self, out: Path, run, engine_factory, note, wanted) -> dict:
        """Write the scene's files into ``out`` (``note(path)`` each, only those with
        ``wanted(name)``); returns what the report needs of them."""
        return {}

    def drawn_points(self, run) -> list[tuple[int, int]]:
        """The (element, gauss) pairs whose contact networks the scene draws (this base:
        none); results.h5 gets their per-contact record at every step with a committed
        frictional state (:func:`contact_records`)."""
        return []

    def summary_lines(self, summary) -> list[str]:
        """report.md lines of the scene's summary (``extras[summary_key]``)."""
        return []

    def report(self, run, extras: dict, output_time: float) -> str:
        from workflows.output.report import report_markdown

        if self.summary_key is None:
            return report_markdown(run, output_time)
        text = report_markdown(run, output_time, title=self.title)
        head, sep, rest = text.partition("## Reading")
        lines = self.summary_lines(extras[self.summary_key])
        return head + "\n".join(lines) + "\n" + sep + rest

    def run_json(self, run, extras: dict, output_time: float) -> str:
        from workflows.output.report import run_json

        if self.summary_key is None:
            return run_json(run, output_time)
        key = self.summary_key
        return run_json(run, output_time, extra={key: extras[key]})


def writer_for(kind: str) -> SceneWriter:
    """The writer of scene type ``kind`` (``workflows.scenes``), else the generic one."""
    from workflows.scenes.registry import scene_writer

    return scene_writer(kind) or SceneWriter()


def output_names(kind: str, writer: SceneWriter | None = None) -> tuple:
    """Every file a run of ``kind`` may write."""
    writer = writer or writer_for(kind)
    return ALWAYS + xdmf_names(kind) + tuple(writer.names)


def _known_names() -> set:
    from workflows.scenes.registry import SCENES

    names = set(output_names("scene", SceneWriter()))
    for kind in SCENES:
        names |= set(output_names(kind))
    return names


def _is_run_file(name: str, names) -> bool:
    # an earlier run's file, or a temporary file an earlier, killed writer left
    return (
        name in names or name in CARRIED_NAMES or (name.startswith(".") and name.endswith(".tmp"))
    )


def check_out_folder(out_dir, names=None) -> Path:
    """Refuse (InputError) an ``out_dir`` that a run folder must not replace.

    Accepted: a path that does not exist yet, an empty folder, or a folder
    holding nothing but an earlier run's files (``names``; default: those of
    every scene type) and temporary files a killed writer left.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a folder")
    real = Path(os.path.realpath(out))
    if Path.cwd() == real or real in Path.cwd().parents:
        raise InputError(
            f"--out {out}: is the current folder or one above it; the run replaces the whole "
            "folder, so give a folder of its own"
        )
    if out.is_dir():
        names = _known_names() if names is None else set(names)
        other = sorted(p.name for p in out.iterdir() if not _is_run_file(p.name, names))
        if other:
            raise InputError(
                f"--out {out}: the folder holds files that are not a run's "
                f"({', '.join(other[:3])}{', ...' if len(other) > 3 else ''}); the run replaces "
                "the whole folder, so give a new one or an earlier run's"
            )
    return out


def _mount_points() -> set | None:
    """The mount points of this process's mount namespace (Linux: /proc/self/mountinfo,
    bind mounts included), or None where it cannot be read."""
    import re

    try:
        text = Path("/proc/self/mountinfo").read_text()
    except OSError:
        return None
    octal = re.compile(r"\\([0-7]{3})")  # a space is \040 there
    fields = (line.split() for line in text.splitlines())
    return {octal.sub(lambda m: chr(int(m.group(1), 8)), f[4]) for f in fields if len(f) > 4}


def is_mount_point(path) -> bool:
    """Whether the folder ``path`` is a mount point (a bind mount too), which no rename
    can replace."""
    real = os.path.realpath(path)
    points = _mount_points()
    return os.path.ismount(real) or (points is not None and real in points)


def write_run_folder(out_dir, run, *, engine_factory=None, progress=None, writer=None) -> dict:
    """``write_all`` into a staging folder beside ``out_dir``, then swap it in.

    Returns ``write_all``'s dict with the final paths.  On any exception (or
    Ctrl-C) ``out_dir`` is left as it was and the staging folder removed.
    """
    writer = writer or writer_for(run.kind)
    out = check_out_folder(out_dir, _known_names() | set(output_names(run.kind, writer)))
    for path in remove_leftovers(out):
        if progress is not None:
            progress(f"removed {path.name}, left beside {out} by a killed run")
    with atomic_folder(out) as stage:
        result = write_all(
            stage, run, engine_factory=engine_factory, progress=progress, writer=writer
        )
        # this run's checkpoint, written beside out_dir as it ran; none when a restart
        # converged no new step: then the folder's own is this run's (not a new run's,
        # whose first step failed: the folder's is an earlier run's)
        running = running_checkpoint_path(out)
        source = running if running.is_file() else checkpoint_path(out)
        if not running.is_file() and "restart" not in run.provenance:
            source = None
        if source is not None and source.is_file():
            _carry(source, stage / CHECKPOINT_NAME)
    running.unlink(missing_ok=True)  # out_dir now holds it
    result["files"] = [out / p.name for p in result["files"]]
    return result


def _carry(src: Path, dst: Path) -> None:
    """``src`` into the staging folder: a hard link (the checkpoint is only ever
    replaced by a rename, never rewritten in place), a copy where links fail."""
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def default_engine_factory(run):
    """A native engine on the run's RVE (with the run's kn): pure function of F,
    so its contact sets are those of the run whichever engine solved it.

    The RVE is the one embedded in the run (``results.h5:/rve``) where there is
    one, else the file ``run.rve_path``."""
    from coupler.micro import make_engine
    from coupler.rve import RVE, load_rve

    rve = run.rve if run.rve is not None else load_rve(run.rve_path)
    if not np.isclose(rve.kn, run.kn, rtol=1e-12):
        rve = RVE(rve.positions, rve.radii, rve.cell, run.kn, rve.metadata)
    return lambda: make_engine("native", rve)


def contact_networks(step, points, engine_factory, rve=None, law=None) -> tuple:
    """Contact sets of the Gauss points ``points`` ((element, gauss) pairs) of a step:
    one engine, one F each; no other Gauss point's network is computed.

    A step with committed micro states (relaxed kinematics: ``step.micro_state`` with
    its ``fluctuation``) draws each point's committed network instead
    (:func:`committed_networks`): no engine, no relaxation.  ``rve`` is the run's RVE
    (with the run's kn; None: the engine's), ``law`` its contact law where frictional
    (:func:`run_law`).

    Returns the RVE and, per point, a dict with "F", "contacts" (ContactSet),
    "count" (contacts of the set) and "count_run" (StepData.contacts there); drawn
    from a committed state also "rve" (the RVE with the relaxed centres pulled
    back, ``X + F^-1 w``, so that ``F X'`` are the relaxed positions).
    """
    if step.micro_state is not None and "fluctuation" in step.micro_state:
        if rve is None:
            with engine_factory() as engine:
                rve = engine.rve
        return rve, committed_networks(step, points, rve, law)
    panels = []
    with engine_factory() as engine:
        rve = engine.rve
        for element, gauss in points:
            F = np.asarray(step.F[element, gauss], dtype=float)
            cs = engine.contacts(F)
            panels.append(
                {
                    "F": F,
                    "contacts": cs,
                    "count": len(cs),
                    "count_run": int(step.contacts[element, gauss]),
                }
            )
    return rve, panels


def run_rve(run, *, load: bool = False):
    """The run's RVE with the run's kn: the one embedded in the run (results.h5:/rve), else
    with ``load`` the file ``run.rve_path``; None where there is none to take."""
    from coupler.rve import RVE, load_rve

    rve = run.rve
    if rve is None and load:
        rve = load_rve(run.rve_path)
    if rve is None or rve.kn == run.kn:
        return rve
    return RVE(rve.positions, rve.radii, rve.cell, run.kn, rve.metadata)


def run_law(run):
    """The run's frictional contact law (its scene's ``[contact]`` table), or None."""
    from coupler.micro.contact import ContactLaw

    table = (run.scene or {}).get("contact", {})
    if not table.get("mu"):
        return None
    law = ContactLaw(run.kn, mu=table["mu"], kt=table.get("kt"))
    return law if law.frictional else None


def committed_networks(step, points, rve, law=None) -> list[dict]:
    """The contact networks of the committed micro states of ``points`` ((element, gauss)
    pairs) of ``step``: each point's contacts at its F and committed fluctuation w
    (:func:`coupler.micro.state.engine.relaxed_contact_set`, docs/theory.md (12)-(13)),
    the state the run converged to, not a new relaxation; the panels of
    :func:`contact_networks`."""
    from coupler.micro.state.engine import relaxed_contact_set

    ms = step.micro_state
    frictional = law is not None and "history" in ms
    panels = []
    for element, gauss in points:
        F = np.asarray(step.F[element, gauss], dtype=float)
        panel = {"F": F, "count_run": int(step.contacts[element, gauss])}
        if frictional:
            from coupler.micro.relaxed.frictional_engine import frictional_contact_set

            drawn, cs, panel["rotation"] = frictional_contact_set(
                rve, law, F, _state_at(ms, element, gauss)
            )
        else:
            drawn, cs = relaxed_contact_set(rve, F, ms["fluctuation"][element, gauss])
        panel.update(contacts=cs, count=len(cs), rve=drawn)
        panels.append(panel)
    return panels


def contact_records(run, points) -> dict:
    """The per-contact record of the Gauss points ``points`` ((element, gauss) pairs) at
    every step of a frictional run that has committed micro states (issue 23 item 5).

    Returns ``{step index: [(element, gauss, record), ...]}``, empty for a frictionless
    run; each record holds, per contact of the committed state (rows of its contact set):
    ``i``, ``j``, ``image`` (C, 2), ``normal_force`` (C,) kn eps [N/m] (compression > 0),
    ``tangential_force`` (C,) kt xi [N/m] along t (docs/theory.md (36)), ``force`` (C, 2)
    the force on i from j [N/m], ``sliding`` (C,) and ``dissipation`` (C,) the work the
    slider dissipated in the step, kt xi (xi_tr - xi) >= 0 [J/m]; and per disc
    ``rotation`` (N,) [rad].  Read from the states, no relaxation.
    """
    law = run_law(run)
    if law is None or not points:
        return {}
    from coupler.micro.relaxed.frictional_engine import frictional_contact_set

    rve = run_rve(run, load=True)
    out = {}
    for step in run.steps:
        ms = step.micro_state
        if ms is None or "history" not in ms:
            continue
        rows = []
        for element, gauss in points:
            state = _state_at(ms, element, gauss)
            F = np.asarray(step.F[element, gauss], dtype=float)
            _, cs, rotation = frictional_contact_set(rve, law, F, state)
            C = len(cs.i)
            dissipation = state["dissipation"] if "dissipation" in state else np.zeros(C)
            sliding = cs.sliding if cs.sliding is not None else np.zeros(C, dtype=bool)
            record = {
                "i": np.asarray(cs.i, dtype=np.int64),
                "j": np.asarray(cs.j, dtype=np.int64),
                "image": np.asarray(cs.image, dtype=np.int64),
                "normal_force": law.kn * np.asarray(cs.overlap, dtype=float),
                "tangential_force": law.kt * np.asarray(state["history"], dtype=float),
                "force": np.asarray(cs.force, dtype=float),
                "sliding": np.asarray(sliding, dtype=bool),
                "dissipation": np.asarray(dissipation, dtype=float).reshape(-1),
                "rotation": np.asarray(rotation, dtype=float),
            }
            rows.append((int(element), int(gauss), record))
        out[int(step.index)] = rows
    return out


def _state_at(micro_state: dict, element: int, gauss: int):
    """The committed MicroState of one Gauss point from a step's stacked ``micro_state``
    (ragged fields split by their ``@counts``)."""
    from coupler.micro.state.store import RAGGED, MicroState

    ne, ng = np.asarray(micro_state["fluctuation"]).shape[:2]
    k = element * ng + gauss
    out = {}
    for name, value in micro_state.items():
        if name.endswith(RAGGED):
            continue
        value = np.asarray(value)
        counts = micro_state.get(name + RAGGED)
        if counts is None:
            out[name] = value.reshape(ne * ng, *value.shape[2:])[k]
        else:
            ends = np.cumsum(np.asarray(counts).reshape(-1))
            start = 0 if k == 0 else int(ends[k - 1])
            out[name] = value[start : int(ends[k])]
    return MicroState(**out)


def write_all(out_dir, run, *, engine_factory=None, progress=None, writer=None) -> dict:
    """Write every output of a run into ``out_dir``.

    Parameters
    ----------
    out_dir : path
        Output folder (created if missing).
    run : Run
        The finished run; its last step is the one the figures draw.
    engine_factory : callable, optional
        ``engine_factory()`` -> a micro engine (context manager) for the contact
        networks the scene draws; default: native engine on the run's RVE.
    progress : callable, optional
        Called with a one-line message after each file.
    writer : SceneWriter, optional
        The scene's own outputs (default: the one registered for ``run.kind``).

    Returns
    -------
    dict
        ``{"files": [paths], "output_time": seconds, **the writer's extras}``.
    """
    if not run.steps:
        raise InputError("run has no load steps: nothing to write")
    writer = writer or writer_for(run.kind)
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = []

    def note(path):
        files.append(Path(path))
        if progress is not None:
            progress(f"wrote {Path(path).name}")

    def wanted(name: str) -> bool:
        return run.outputs is None or name in run.outputs or name in ALWAYS

    networks = contact_records(run, writer.drawn_points(run))
    note(write_results(out / "results.h5", run, networks=networks))
    if wanted(xdmf_names(run.kind)[0]):
        for path in write_xdmf(out, run):
            note(path)
    factory = engine_factory or default_engine_factory(run)
    extras = writer.write(out, run, factory, note, wanted)
    output_time = time.perf_counter() - t0
    note(write_text(out / "report.md", writer.report(run, extras, output_time)))
    note(write_text(out / "run.json", writer.run_json(run, extras, output_time)))
    return {"files": files, "output_time": output_time, **extras}


def main(argv=None) -> int:
    """``python -m workflows.output.writer RESULTS_H5 OUT_DIR``: redraw every output of any
    scene from a ``results.h5`` (contact networks from the native engine)."""
    import argparse

    from workflows.output.results import read_results

    p = argparse.ArgumentParser(prog="python -m workflows.output.writer", description=main.__doc__)
    p.add_argument("results", help="results.h5 of a run")
    p.add_argument("out", help="output folder")
    args = p.parse_args(argv)
    if not Path(args.results).is_file():
        p.error(f"{args.results}: no such file")
    try:
        check_out_folder(args.out)
    except InputError as exc:
        p.error(str(exc))
    from workflows import out_lock

    try:
        with out_lock.holding(args.out):  # not while a run writes the folder
            write_run_folder(args.out, read_results(args.results), progress=print)
    except InputError as exc:
        p.error(str(exc))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
