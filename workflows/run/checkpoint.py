"""Checkpoint and restart of a run of any scene (docs/mpi.md, "Checkpoint and restart").

After every converged load step rank 0 writes the run's checkpoint
*beside* its ``--out`` folder, as the hidden ``.<out>.checkpoint.h5``
(:func:`running_checkpoint_path`), atomically (a temporary file renamed into
place, ``coupler/atomic_files.py``), so a kill at any moment leaves the last
complete checkpoint, and ``--out`` itself always holds one consistent run
(the earlier one, until the new run's folder is swapped in whole; issue 9
item 10).  With the outputs, the checkpoint moves into the new folder as
``run.checkpoint.h5`` (:func:`checkpoint_path`): a finished run keeps its last one.
``twoscale slope --restart`` reads the interrupted run's checkpoint beside
``--out`` when there is one, else the finished run's in it
(:func:`restart_checkpoint_path`), refuses it (one line,
exit 2) unless the scene, the RVE file's SHA-256, the package version and
the cross-check sampler agree with the run being started, re-evaluates the
stored unknowns z at the stored load (the engines are pure functions of F,
so this reproduces the converged state bitwise) and carries on with the next
load step.  The number of ranks may differ.

Layout::

    attrs: format ("granular-twoscale slope checkpoint 1"), version (package),
        git_commit, date, ranks (of the run that wrote it), kind (the scene type),
        engine, scene (JSON), bodies (JSON: rigid-body names), rve_name, rve_sha256,
        step (last converged load step), last_step (the schedule's last),
        evaluations (JSON: Gauss-point evaluations so far, "tangent" and "stress"),
        timings (JSON, this process's so far)
    /state/z        (n_unknowns,)  reduced unknowns of the converged step [m; a body's theta: rad]
    /state/load     (m,)           load factors [-], attrs names (JSON: their names, in order)
    /crosscheck     attrs seed, next_step, next_rng_state (JSON): the sampler of step k
                    is numpy's default_rng(seed + k) (workflows/run/runner.py), so it carries
                    no state from step to step; the generator state step + 1 will start
                    from is kept to refuse a numpy whose generator differs
    /steps/<kkk>    every converged step so far, in results.h5's layout
                    (workflows/output/results.py)
    path-dependent micro laws (relaxed kinematics) only:
    /micro_state/<field>  (M, ...)  the committed state of every Gauss point (M = 4 x
                    elements, the engine's batch order): fluctuation (M, N, d) [m],
                    rattler (M, N), contact_digest (M, 16), energy (M,) [Pa], contacts
                    (sum C, 2 + d) with contacts@counts (M,) (state.stack_states)
    /state/P, /state/A, /state/contacts  the converged step's micro response (M, d, d)
                    [Pa], (M, d, d, d, d) [Pa] (not after the last step, whose closing
                    evaluation has no tangent), (M,): a restart starts the next step
                    from it (a re-evaluation would relax once more from the committed
                    state, and not bitwise to the same numbers)
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coupler.atomic_files import write_h5
from coupler.errors import InputError
from coupler.macro.kinematics import deformation_gradient
from coupler.macro.schedule import LoadState
from coupler.macro.system import MacroSystem, Response, State
from coupler.micro.state.engine import restore_states
from coupler.micro.state.store import stack_states, unstack_states
from coupler.provenance import git_commit, package_version, rve_record, utc_now
from coupler.units import ONE, PA
from workflows.output.results import _write_step, read_steps, step_key, to_json

CHECKPOINT_NAME = "checkpoint.h5"
FORMAT = "granular-twoscale slope checkpoint 1"


@dataclass
class Checkpoint:
    """What ``run.checkpoint.h5`` holds (module docstring), read back."""

    path: Path
    version: str
    git_commit: str
    ranks: int
    engine: str
    scene: dict
    rve_name: str
    rve_sha256: str
    step: int
    last_step: int
    z: np.ndarray
    load: LoadState
    evaluations: dict
    crosscheck_seed: int
    next_rng_state: dict
    steps: list
    micro_state: dict | None = None
    response: dict | None = None


def checkpoint_path(out_dir) -> Path:
    """``<out_dir>/checkpoint.h5``: the last checkpoint of the run the folder holds."""
    return Path(out_dir) / CHECKPOINT_NAME


def running_checkpoint_path(out_dir) -> Path:
    """``<parent>/.<out>.checkpoint.h5``: the checkpoint of a run still writing ``out_dir``."""
    out = Path(out_dir)
    return out.parent / f".{out.name}.{CHECKPOINT_NAME}"


def restart_checkpoint_path(out_dir) -> Path:
    """What ``--restart`` resumes: an interrupted run's checkpoint, else the folder's own."""
    running = running_checkpoint_path(out_dir)
    return running if running.is_file() else checkpoint_path(out_dir)


def rng_state(seed: int, step: int) -> dict:
    """The state the cross-check sampler of ``step`` starts from (JSON-able)."""
    return np.random.default_rng(seed + step).bit_generator.state


def _scene_json(scene_data: dict) -> dict:
    return json.loads(json.dumps(scene_data))


def _settings(scene):
    """The :class:`~workflows.run.settings.RunSettings` of a scene (or the settings themselves)."""
    return getattr(scene, "settings", scene)


def write_checkpoint(
    path,
    run,
    state: State,
    scene,
    *,
    evaluations: dict,
    timings: dict,
    ranks: int = 1,
    last_step: int | None = None,
    micro_states=None,
) -> Path:
    """Write the checkpoint after ``run.steps[-1]`` (converged ``state``) atomically.

    ``scene`` is the run's :class:`~workflows.run.settings.RunSettings` (or a scene that
    has them); ``last_step`` the index of the schedule's last load step.
    ``evaluations`` and ``timings`` are the macro system's so far;
    ``micro_states`` (one :class:`~coupler.micro.state.store.MicroState` per Gauss point)
    the committed states of a path-dependent engine.
    """

    settings = _settings(scene)
    last = run.steps[-1].index
    n = int(last if last_step is None else last_step)
    seed = int(settings.crosscheck_seed)

    def fill(f):
        a = f.attrs
        a["format"] = FORMAT
        a["version"] = package_version()
        a["git_commit"] = run.provenance.get("git_commit", "unknown")
        a["date"] = utc_now()
        a["ranks"] = int(ranks)
        a["engine"] = run.engine
        a["kind"] = run.kind
        a["scene"] = json.dumps(_scene_json(settings.data))
        a["bodies"] = to_json(sorted({b for st in run.steps for b in st.bodies}))
        rve = run.provenance.get("rve", {})
        a["rve_name"] = str(rve.get("name", ""))
        a["rve_sha256"] = str(rve.get("sha256", ""))
        a["step"] = int(last)
        a["last_step"] = n
        a["evaluations"] = json.dumps({k: int(v) for k, v in evaluations.items()})
        a["timings"] = json.dumps({k: float(v) for k, v in timings.items()})
        g = f.create_group("state")
        # free nodal displacements [m], then each rigid body's free u_x, u_y [m], theta [rad]
        z = g.create_dataset("z", data=np.asarray(state.z, dtype=np.float64))
        z.attrs["units"] = "m (a rigid body's theta: rad)"
        load = g.create_dataset("load", data=np.array(list(state.load.values()), dtype=float))
        load.attrs["units"] = ONE
        load.attrs["names"] = json.dumps(list(state.load))
        x = f.create_group("crosscheck")
        x.attrs["seed"] = seed
        x.attrs["next_step"] = int(last) + 1
        x.attrs["next_rng_state"] = json.dumps(rng_state(seed, int(last) + 1))
        steps = f.create_group("steps", track_order=True)
        for step in run.steps:
            _write_step(steps.create_group(step_key(step.index, n)), step)
        if micro_states is not None:
            _write_micro(f, g, state, micro_states)

    write_h5(path, fill, track_order=True)
    return Path(path)


def _write_micro(f, g, state: State, micro_states) -> None:
    """The committed states and the converged response (module docstring)."""
    from workflows.output.results import STATE_UNITS

    resp = state.response
    d = resp.F.shape[-1]
    M = int(np.prod(resp.F.shape[:-2]))
    ms = f.create_group("micro_state")
    for name, value in stack_states(micro_states).items():
        ms.create_dataset(name, data=value).attrs["units"] = STATE_UNITS.get(name, ONE)
    g.create_dataset("P", data=resp.P.reshape(M, d, d)).attrs["units"] = PA
    if resp.A is not None:  # the last step's closing evaluation asks for P alone
        g.create_dataset("A", data=resp.A.reshape(M, d, d, d, d)).attrs["units"] = PA
    g.create_dataset("contacts", data=resp.contacts.reshape(M).astype(np.int64))
    g["contacts"].attrs["units"] = ONE


def _stored_response(system: MacroSystem, z: np.ndarray, load: LoadState, stored: dict):
    """The converged step's Response from the checkpoint (u, F and the rigid-body motions
    recomputed from z and the load, as ``MacroSystem.respond`` computes them)."""
    u = system.expand(z, load)
    F = deformation_gradient(system.gg, u)
    shape = F.shape[:2]
    return Response(
        z.copy(),
        u,
        F,
        np.asarray(stored["P"], dtype=np.float64).reshape(F.shape),
        None
        if "A" not in stored
        else np.asarray(stored["A"], dtype=np.float64).reshape(shape + F.shape[-1:] * 4),
        np.asarray(stored["contacts"]).reshape(shape),
        load,
        {b.name: system.body_motion(z, b, load) for b in system.bodies},
    )


def read_checkpoint(path) -> Checkpoint:
    """Read ``run.checkpoint.h5``; a missing or foreign file is an :class:`InputError`."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise InputError(f"--restart: no checkpoint to resume from ({path} does not exist)")
    try:
        with h5py.File(path, "r") as f:
            a = f.attrs
            if a.get("format") != FORMAT:
                raise InputError(f"--restart: {path} is not a slope checkpoint ({FORMAT!r})")
            _check_finite(f, path)
            x = f["crosscheck"].attrs
            steps = read_steps(f)
            names = json.loads(f["state/load"].attrs["names"])
            load = LoadState(dict(zip(names, (float(v) for v in f["state/load"][()]), strict=True)))
            return Checkpoint(
                path=path,
                version=str(a["version"]),
                git_commit=str(a["git_commit"]),
                ranks=int(a["ranks"]),
                engine=str(a["engine"]),
                scene=json.loads(a["scene"]),
                rve_name=str(a["rve_name"]),
                rve_sha256=str(a["rve_sha256"]),
                step=int(a["step"]),
                last_step=int(a["last_step"]),
                z=f["state/z"][()],
                load=load,
                evaluations=json.loads(a["evaluations"]),
                crosscheck_seed=int(x["seed"]),
                next_rng_state=json.loads(x["next_rng_state"]),
                steps=steps,
                micro_state=(
                    {k: v[()] for k, v in f["micro_state"].items()} if "micro_state" in f else None
                ),
                response=(
                    {k: f["state"][k][()] for k in ("P", "A", "contacts") if k in f["state"]}
                    if "micro_state" in f
                    else None
                ),
            )
    except (OSError, KeyError, ValueError, TypeError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"--restart: {path} cannot be read as a checkpoint ({exc})") from None


MAY_BE_NAN = ("crosscheck_deviation",)
"""Datasets where NaN has a meaning (no cross-check in that step, workflows/output/results.py)."""


def _check_finite(f, path) -> None:
    """A NaN or infinity in any other number of a checkpoint is a corrupt file (a run
    writes only converged, finite states): one-line InputError naming the file and the
    dataset, instead of a restart that evaluates it (it read as "det F = -inf")."""
    import h5py

    def visit(name, obj):
        if not isinstance(obj, h5py.Dataset) or obj.dtype.kind not in "fc":
            return None
        if name.rsplit("/", 1)[-1] in MAY_BE_NAN or np.all(np.isfinite(obj[()])):
            return None
        return name

    bad = f.visititems(visit)
    if bad is not None:
        raise InputError(
            f"--restart: {path} is corrupt: /{bad} holds a non-finite value (NaN or inf)"
        )


def _first_difference(old: dict, new: dict, prefix: str = "") -> str | None:
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key), new.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            found = _first_difference(a, b, f"{prefix}{key}.")
            if found:
                return found
        elif a != b:
            return f"{prefix}{key} is {a!r} in the checkpoint, {b!r} now"
    return None


RESTART_MAY_CHANGE = (("solver", "limit_load_tolerance"),)
"""Scene keys a restart may set anew: they act only on a load step that fails (the
limit-load search, coupler/macro/limit_load.py), never on the converged steps a
checkpoint holds (``twoscale slope --restart --limit-load TOL`` brackets the limit of
a failed run without repeating its converged steps)."""


def _comparable(scene: dict) -> dict:
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in scene.items() if k != "source"}
    for section, key in RESTART_MAY_CHANGE:
        if isinstance(out.get(section), dict):
            out[section].pop(key, None)
    return out


def check_restart(ckpt: Checkpoint, scene) -> None:
    """Refuse (InputError, one line) a checkpoint the run cannot resume bitwise."""
    settings = _settings(scene)
    where = f"--restart: {ckpt.path} was written by a different run"
    diff = _first_difference(_comparable(ckpt.scene), _comparable(_scene_json(settings.data)))
    if diff:
        raise InputError(f"{where}: scene {diff}")
    # a continuum material (rve_path None) has no RVE: the checkpoint's SHA-256 is ""
    sha = "" if settings.rve_path is None else rve_record(settings.rve_path)["sha256"]
    if sha != ckpt.rve_sha256:
        raise InputError(
            f"{where}: the RVE {settings.rve_path} has SHA-256 {sha[:12]}..., "
            f"the checkpoint's {ckpt.rve_sha256[:12]}..."
        )
    version = package_version()
    if version != ckpt.version:
        raise InputError(f"{where}: granular-twoscale {ckpt.version}, this is {version}")
    state = rng_state(ckpt.crosscheck_seed, ckpt.step + 1)
    if json.loads(json.dumps(state)) != ckpt.next_rng_state:
        raise InputError(f"{where}: this numpy's cross-check sampler starts from another state")


def resume(system: MacroSystem, run, ckpt: Checkpoint) -> tuple[State, int]:
    """The converged state of the checkpoint's last step and the next step's index.

    ``run.steps`` gets the checkpoint's steps; the evaluation counts are the
    checkpoint's (the re-evaluation here repeats the one that ended that step).
    """
    run.steps[:] = ckpt.steps
    z = np.asarray(ckpt.z, dtype=np.float64)
    if ckpt.micro_state is None:
        state = system.evaluate(z, ckpt.load)
    else:  # path-dependent: the committed states and the stored response, as they were
        restore_states(system.engine, unstack_states(ckpt.micro_state))
        state = system.assemble(_stored_response(system, z, ckpt.load, ckpt.response), ckpt.load)
    system.evaluations.update({k: int(v) for k, v in ckpt.evaluations.items()})
    return state, ckpt.step + 1


def describe(ckpt: Checkpoint) -> str:
    """One progress line about the checkpoint a run resumes from."""
    commit = "" if ckpt.git_commit == git_commit() else f", git {ckpt.git_commit}"
    return (
        f"restart: steps 0..{ckpt.step} of {ckpt.last_step} from {ckpt.path} "
        f"({ckpt.ranks} rank{'s' if ckpt.ranks != 1 else ''}{commit}); resuming at step "
        f"{ckpt.step + 1}"
    )


__all__ = [
    "CHECKPOINT_NAME",
    "restart_checkpoint_path",
    "running_checkpoint_path",
    "Checkpoint",
    "check_restart",
    "checkpoint_path",
    "describe",
    "read_checkpoint",
    "resume",
    "rng_state",
    "write_checkpoint",
]
