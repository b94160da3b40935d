"""The RVE study of the paper's Figs. 4-5: compression and simple shear of the RVE sets.

Every (RVE file, load case) pair is one independent task of the job-array
runner (:mod:`workflows.studies.tasks`).  A task drives its RVE along the load
path ``F(t)`` of the case (Taylor assumption, docs/theory.md (1)) with one engine,
and stores ``P`` (docs/theory.md (9)) and the Cauchy stress ``sigma = P F^T / J``
(docs/theory.md (11)) at every increment.  :func:`merge` groups the finished tasks
by (load case, set size) and writes mean +- standard deviation over the
RVEs of a set, the data (HDF5, CSV) and the figures.

Load cases and their range
--------------------------
The paper's text gives no range.  Adopted here, each in ``n`` equal
increments (default 50):

* ``compression_11`` / ``compression_22``: ``F11`` (``F22``) from 1 down
  to 0.80, the other components those of I: uniaxial (laterally confined)
  compression to 20 % nominal strain;
* ``shear_12`` / ``shear_21``: ``F12`` (``F21``) = gamma from 0 to 0.20:
  simple shear to gamma = 0.2 (principal stretches about 1 +- 0.1).

Why 0.2: in the slope benchmark (700-disc RVE, last load step) the largest
component of ``F - I`` at a Gauss point has median 0.05 and 99th
percentile 0.18 over the 1520 Gauss points; a driven component up to 0.2
covers all but the few points under the footing edge.  Both kinds of
case drive one component of ``F - I`` to the same 0.2.  Under the affine
(Taylor) map, overlaps grow linearly with the strain: at 20 % a contact
along the loading direction overlaps by 20 % of its radius sum, far
beyond the small overlaps of a real grain contact; that is a limit of the
Taylor model (no particle relaxation) which these curves show, not a
reason to stop short of the strains the macro solver asks for.

Kinematics
----------
Each task carries its kinematics (a key of the study, ``kinematics`` in
:func:`prepare`): ``"affine"`` (the Taylor map above; one batched evaluation
of the whole path, path independent) or ``"relaxed"`` (docs/theory.md §7: the
particles relax to a local minimum of the energy at every F).  The relaxed law
is path dependent, so a relaxed task follows its load path increment by
increment and commits the relaxed state after each one (the next increment
relaxes from it); it also stores the Newton iterations and rattlers per
increment.  Every task stores the tangent A (10) or A_rel (16) at F = I, from
which :func:`moduli_of` takes the bulk and shear moduli (docs/study.md).
Affine task keys are those of before (``n70_0__compression_11``), relaxed
ones end in ``__relaxed``; affine arrays are bitwise those of before.

Signs: the Cauchy stress is tension-positive; compression gives sigma < 0.
Units: 2D, per unit thickness: sigma in Pa (= N/m^2).
"""

from __future__ import annotations

import csv
import os
import re
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coupler.atomic_files import atomic_write, write_h5, write_json
from coupler.errors import InadmissibleState, InputError
from coupler.provenance import file_sha256, provenance
from coupler.rve import load_rve
from coupler.tensors import cauchy_from_first_piola, cauchy_tangent
from coupler.units import ONE, PA, create_dataset
from workflows.studies.study_cases import FIGURES, LOAD_CASES, LoadCase
from workflows.studies.tasks import (
    Task,
    TaskResult,
    read_result_h5,
    read_task_list,
    result_path,
    run_task,
    split_finished,
    write_task_list,
)

DEFAULT_INCREMENTS = 50
KINEMATICS = ("affine", "relaxed")
DEFAULT_KINEMATICS = ("affine",)
RVE_FILE = re.compile(r"^n(\d+)_(\d+)\.h5$")


# ------------------------------------------------------------ the tasks


def find_rve_sets(sets_dir: str | os.PathLike) -> list[tuple[int, int, Path]]:
    """(set size N, index k, path) of every ``n{N}_{k}.h5`` in ``sets_dir``, sorted."""
    sets_dir = Path(sets_dir)
    if not sets_dir.is_dir():
        raise InputError(f"{sets_dir}: no such folder of RVE sets")
    found = []
    for p in sets_dir.iterdir():
        m = RVE_FILE.match(p.name)
        if m:
            found.append((int(m.group(1)), int(m.group(2)), p.resolve()))
    return sorted(found)


def parse_kinematics(value) -> tuple[str, ...]:
    """``"affine"``, ``"relaxed"``, ``"affine,relaxed"`` (or a sequence) -> tuple, in
    :data:`KINEMATICS` order; unknown or repeated names are an InputError."""
    names = value.split(",") if isinstance(value, str) else list(value)
    names = [str(n).strip() for n in names]
    bad = [n for n in names if n not in KINEMATICS]
    if bad or not names or len(set(names)) != len(names):
        raise InputError(
            f"kinematics {','.join(names)!r}: give one or both of {', '.join(KINEMATICS)} "
            f"(comma-separated, each once)"
        )
    return tuple(k for k in KINEMATICS if k in names)


def task_key(n: int, k: int, case: str, kinematics: str = "affine") -> str:
    """``n{N}_{k}__{case}`` (affine, the keys of before) or ``...__{kinematics}``."""
    key = f"n{n}_{k}__{case}"
    return key if kinematics == "affine" else f"{key}__{kinematics}"


def task_kinematics(task: Task) -> str:
    """A task's kinematics (task lists from before the key have affine tasks only)."""
    return task.params.get("kinematics", "affine")


def study_tasks(sets_dir, cases=tuple(LOAD_CASES), kinematics=DEFAULT_KINEMATICS) -> list[Task]:
    """One task per (RVE file, load case, kinematics), ordered by set size, RVE index, case."""
    rves = find_rve_sets(sets_dir)
    if not rves:
        raise InputError(f"{sets_dir}: no RVE files named n<N>_<k>.h5")
    return tasks_of(rves, cases, kinematics)


def tasks_of(rves, cases=tuple(LOAD_CASES), kinematics=DEFAULT_KINEMATICS) -> list[Task]:
    """The tasks of ``rves`` = [(N, k, path), ...] (sorted) x ``cases`` x ``kinematics``;
    nothing is read."""
    for c in cases:
        if c not in LOAD_CASES:
            raise InputError(f"unknown load case {c!r}; choose from {', '.join(LOAD_CASES)}")
    kinematics = parse_kinematics(kinematics)
    return [
        Task(
            task_key(n, k, c, kin),
            {"rve": str(path), "size": n, "index": k, "case": c, "kinematics": kin},
        )
        for n, k, path in rves
        for c in cases
        for kin in kinematics
    ]


def study_kinematics(study: dict) -> list[str]:
    """The kinematics of a prepared study (studies from before the key: affine)."""
    return list(study.get("kinematics", DEFAULT_KINEMATICS))


def prepare(
    out_dir,
    sets_dir,
    *,
    engine: str = "native",
    increments: int = DEFAULT_INCREMENTS,
    kinematics=DEFAULT_KINEMATICS,
) -> list[Task]:
    """Write (or check) ``out_dir/tasks.json``; return the frozen task list.

    A study folder keeps the parameters it was prepared with; asking for
    other ones there is an error (use another ``out_dir``).  ``kinematics``:
    one or both of :data:`KINEMATICS` (each engine must have it).
    """
    from coupler.micro.registry import lookup

    kinematics = parse_kinematics(kinematics)
    for kin in kinematics:
        lookup(engine, kin)  # one line where the engine lacks it
    study = {
        "kind": "rve_study",
        "engine": engine,
        "increments": int(increments),
        "sets": str(Path(sets_dir).resolve()),
        "kinematics": list(kinematics),
    }
    try:
        tasks, old = read_task_list(out_dir)
    except InputError:
        tasks = None
    if tasks is not None:
        old = {**old, "kinematics": study_kinematics(old)}
        for k in ("engine", "increments", "sets", "kinematics"):
            if old.get(k) != study[k]:
                raise InputError(
                    f"{out_dir} was prepared with {k}={old.get(k)!r}, not {study[k]!r}; "
                    f"use another --out"
                )
        return tasks
    if increments < 1:
        raise InputError(f"--increments must be >= 1, got {increments}")
    tasks = study_tasks(sets_dir, kinematics=kinematics)
    write_task_list(out_dir, tasks, study)
    return tasks


#: the unit of each array of :func:`load_path_response` (docs/theory.md, Units)
RESPONSE_UNITS = {
    "x": ONE,
    "F": ONE,
    "first_piola": PA,
    "cauchy": PA,
    "contacts": ONE,
    "tangent_identity": PA,
    "iterations": ONE,
    "rattlers": ONE,
}


def load_path_response(engine, case: LoadCase, n_increments: int) -> dict:
    """Drive one engine along a load path; P (docs/theory.md (9)) and sigma (docs/theory.md (11)).

    Returns arrays ``x`` (n+1,), ``F``, ``first_piola``, ``cauchy`` (n+1, 2, 2)
    [Pa] and ``contacts`` (n+1,).
    """
    x, F = case.path(n_increments)
    res = engine.evaluate(F, tangent=False)
    return {
        "x": x,
        "F": F,
        "first_piola": res.first_piola,
        "cauchy": cauchy_from_first_piola(F, res.first_piola),
        "contacts": res.contacts,
    }


def relaxed_path_response(engine, case: LoadCase, n_increments: int) -> tuple[dict, str]:
    """Follow a load path with a path-dependent (relaxed) engine, one increment at a time.

    Increment k relaxes from the state committed at increment k - 1 (the first
    from the engine's initial state, the RVE relaxed at F = I) and is committed
    once evaluated (an increment whose relaxation fails is cut into sub-steps,
    :func:`_relaxed_increment`).  Returns the arrays of :func:`load_path_response` plus
    ``tangent_identity`` (A_rel (16) at increment 0, F = I) and per increment
    ``iterations`` (Newton) and ``rattlers``, and the failure ("" if none): an
    increment whose relaxation fails ends the path, the arrays hold the ones
    before it.
    """
    x, F = case.path(n_increments)
    d = F.shape[1]
    P, nc, its, rat = [], [], [], []
    A0 = np.full((d, d, d, d), np.nan)
    failure = ""
    for k in range(len(F)):
        try:
            res, n_its = _relaxed_increment(engine, F[k - 1] if k else F[0], F[k], k == 0)
        except InadmissibleState as exc:
            failure = f"increment {k} ({case.symbol} = {x[k]:.6g}): {exc}"
            break
        if k == 0:
            A0 = res.tangent[0]
        P.append(res.first_piola[0])
        nc.append(int(res.contacts[0]))
        its.append(n_its)
        rat.append(int(engine.last_rattlers[0]))
    n = len(P)
    P = np.array(P).reshape(n, d, d)
    arrays = {
        "x": x[:n],
        "F": F[:n],
        "first_piola": P,
        "cauchy": cauchy_from_first_piola(F[:n], P) if n else P.copy(),
        "contacts": np.array(nc, dtype=np.int64),
        "tangent_identity": A0,
        "iterations": np.array(its, dtype=np.int64),
        "rattlers": np.array(rat, dtype=np.int64),
    }
    return arrays, failure


#: a relaxed increment that fails is retried in 2, 4, ... sub-steps, at most 2**MAX_CUTS
MAX_CUTS = 3


def _relaxed_increment(engine, F0, F1, tangent: bool):
    """Relax at F1 from the committed state (at F0) and commit; returns (response, iterations).

    Where the relaxation fails (:class:`InadmissibleState`), the increment is
    cut into 2, 4, ... equal sub-steps (each committed), at most ``2**MAX_CUTS``;
    ``iterations`` is the sum over the sub-steps.  The last failure is raised.
    """
    for cut in range(MAX_CUTS + 1):
        n = 2**cut
        try:
            its = 0
            for s in range(1, n + 1):
                res = engine.evaluate((F0 + (s / n) * (F1 - F0))[None], tangent=tangent and s == n)
                its += int(engine.last_iterations[0])
                engine.commit()
            return res, its
        except InadmissibleState:
            engine.discard()
            if cut == MAX_CUTS:
                raise
            # sub-steps committed before the failure stay: the next try starts there
            F0 = F0 + ((s - 1) / n) * (F1 - F0)
    raise AssertionError("unreachable")


def compute_task(task: Task, study: dict) -> TaskResult:
    """Evaluate one (RVE, load case, kinematics) task with the study's engine."""
    from coupler.micro import make_engine

    p = task.params
    kin = task_kinematics(task)
    rve = load_rve(p["rve"])
    t0 = time.perf_counter()
    failure = ""
    with make_engine(study["engine"], rve, kinematics=kin) as engine:
        if kin == "affine":
            arrays = load_path_response(engine, LOAD_CASES[p["case"]], int(study["increments"]))
            d = rve.dimension
            arrays["tangent_identity"] = engine.evaluate(np.eye(d)[None], tangent=True).tangent[0]
        else:
            arrays, failure = relaxed_path_response(
                engine, LOAD_CASES[p["case"]], int(study["increments"])
            )
    attrs = {
        "rve": p["rve"],
        "rve_sha256": file_sha256(p["rve"]),
        "size": p["size"],
        "index": p["index"],
        "case": p["case"],
        "engine": study["engine"],
        "kinematics": kin,
        "failure": failure,
        "n_particles": rve.n_particles,
        "evaluate_s": time.perf_counter() - t0,
    }
    if failure:
        print(f"[{task.key}] FAILED at {failure}", file=sys.stderr, flush=True)
    return TaskResult(arrays, attrs, {k: RESPONSE_UNITS[k] for k in arrays})


def run_tasks(out_dir, indices=None, *, log=None) -> list:
    """Run the tasks ``indices`` (default: all) of a prepared study; finished ones are skipped."""
    tasks, study = read_task_list(out_dir)
    indices = range(len(tasks)) if indices is None else indices
    info = {"study": study}
    return [
        run_task(
            out_dir,
            tasks[k],
            lambda t: compute_task(t, study),
            label=f"task {k}/{len(tasks)} ",
            run_info=info,
            log=log,
        )
        for k in indices
    ]


# ------------------------------------------------------------ the merge


@dataclass(frozen=True)
class SetCurve:
    """Mean and sample standard deviation (ddof=1) of sigma over the finished RVEs of one set.

    ``mean``, ``std`` are (n+1, 2, 2) [Pa]; ``std`` is NaN with one RVE.  A
    relaxed task that failed part-way contributes its converged increments
    only: mean and std at an increment are over the RVEs that reached it
    (``count``), NaN where none did.
    """

    case: str
    size: int
    x: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    members: tuple[str, ...]
    cauchy: np.ndarray  # (R, n+1, 2, 2), the members' curves (NaN beyond a failure)
    kinematics: str = "affine"
    count: np.ndarray | None = None  # (n+1,) RVEs per increment

    @property
    def label(self) -> str:
        """The HDF5 group below the case: ``n<size>`` (affine) or ``n<size>_<kinematics>``."""
        return f"n{self.size}" if self.kinematics == "affine" else f"n{self.size}_{self.kinematics}"


@dataclass(frozen=True)
class MergeReport:
    finished: list
    missing: list
    curves: list
    files: list
    moduli: list = ()
    failed: tuple = ()


def _padded(a: np.ndarray, n: int) -> np.ndarray:
    """``a`` (m, ...) with NaN rows appended up to n rows."""
    if len(a) == n:
        return a
    out = np.full((n,) + a.shape[1:], np.nan)
    out[: len(a)] = a
    return out


def aggregate(out_dir, finished: list[Task]) -> list[SetCurve]:
    """Group finished tasks by (case, size, kinematics) and reduce over the RVEs of each set."""
    groups: dict = {}
    for t in finished:
        r = read_result_h5(result_path(out_dir, t))
        key = (t.params["case"], t.params["size"], task_kinematics(t))
        groups.setdefault(key, []).append((t.key, r.arrays))
    curves = []
    order = sorted(groups.items(), key=lambda g: (KINEMATICS.index(g[0][2]), g[0][1], g[0][0]))
    for (case, size, kin), members in order:
        x = max((a["x"] for _, a in members), key=len)
        for key, a in members:
            m = len(a["x"])
            if m > len(x) or not np.allclose(a["x"], x[:m]):
                raise InputError(f"task {key}: load path differs from the rest of its set")
        sig = np.stack([_padded(a["cauchy"], len(x)) for _, a in members])
        count = np.isfinite(sig[:, :, 0, 0]).sum(axis=0)
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # increments no RVE reached
            mean = np.nanmean(sig, axis=0)
            std = (
                np.nanstd(sig, axis=0, ddof=1) if len(members) > 1 else np.full_like(sig[0], np.nan)
            )
        std[count < 2] = np.nan
        curves.append(
            SetCurve(case, int(size), x, mean, std, tuple(k for k, _ in members), sig, kin, count)
        )
    return curves


# ------------------------------------------------------------ moduli at F = I


def moduli_of(F: np.ndarray, P: np.ndarray, A: np.ndarray) -> tuple[float, float]:
    """2D bulk and shear moduli [Pa] of the Cauchy tangent c = d sigma / d F at (F, P, A).

    With c from :func:`coupler.tensors.cauchy_tangent` (docs/theory.md (10), (11)):

        K = (1/4) sum_{i,k} c_iikk
            (d(tr sigma / 2) / d(tr eps) under an isotropic stretch),
        G = (1/8) (c_1111 + c_2222 - c_1122 - c_2211)
            + (1/8) (c_1212 + c_1221 + c_2112 + c_2121)
            (the shear stiffness d sigma_nt / d gamma averaged over the direction n).

    Both are exact for an isotropic c = lambda I x I + mu (I + I^T) (K = lambda + mu,
    G = mu), and G only sees symmetric strain increments (no spin).
    """
    c = cauchy_tangent(np.asarray(F, float), np.asarray(P, float), np.asarray(A, float))
    K = 0.25 * sum(c[i, i, k, k] for i in range(2) for k in range(2))
    G = 0.125 * (c[0, 0, 0, 0] + c[1, 1, 1, 1] - c[0, 0, 1, 1] - c[1, 1, 0, 0]) + 0.125 * (
        c[0, 1, 0, 1] + c[0, 1, 1, 0] + c[1, 0, 0, 1] + c[1, 0, 1, 0]
    )
    return float(K), float(G)


@dataclass(frozen=True)
class SetModuli:
    """Bulk and shear moduli at F = I of the RVEs of one set and one kinematics [Pa]."""

    size: int
    kinematics: str
    members: tuple[str, ...]  # RVE names n<N>_<k>
    bulk: np.ndarray
    shear: np.ndarray

    @staticmethod
    def _se(v):
        return float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else float("nan")

    def summary(self) -> dict:
        """Mean and standard error (sample std / sqrt(n)) of K and G."""
        return {
            "size": self.size,
            "kinematics": self.kinematics,
            "n_rves": len(self.members),
            "bulk_mean_Pa": float(self.bulk.mean()),
            "bulk_se_Pa": self._se(self.bulk),
            "shear_mean_Pa": float(self.shear.mean()),
            "shear_se_Pa": self._se(self.shear),
        }


def aggregate_moduli(out_dir, finished: list[Task]) -> list[SetModuli]:
    """K, G at F = I per RVE (from the first finished task of each RVE and kinematics).

    Every task of one RVE and kinematics starts from the same state at F = I,
    so any of its tasks gives the same tangent; tasks from before the tangent
    was stored (no ``tangent_identity``) are skipped.
    """
    seen: dict = {}
    for t in finished:
        kin, name = task_kinematics(t), f"n{t.params['size']}_{t.params['index']}"
        if (kin, name) in seen:
            continue
        a = read_result_h5(result_path(out_dir, t)).arrays
        if "tangent_identity" not in a or not np.all(np.isfinite(a["tangent_identity"])):
            continue
        F0, P0 = a["F"][0], a["first_piola"][0]
        seen[(kin, name)] = (int(t.params["size"]), moduli_of(F0, P0, a["tangent_identity"]))
    groups: dict = {}
    for (kin, name), (size, km) in seen.items():
        groups.setdefault((KINEMATICS.index(kin), size, kin), []).append((name, km))
    out = []
    for (_, size, kin), rows in sorted(groups.items()):
        rows.sort()
        out.append(
            SetModuli(
                size,
                kin,
                tuple(r[0] for r in rows),
                np.array([r[1][0] for r in rows]),
                np.array([r[1][1] for r in rows]),
            )
        )
    return out


def write_moduli_csv(path, moduli: list[SetModuli]) -> Path:
    """One row per RVE and kinematics: K, G [Pa]; then one summary row per set (mean, SE)."""

    def write(tmp):
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(
                ["kinematics", "size", "rve", "bulk_Pa", "shear_Pa", "bulk_se_Pa", "shear_se_Pa"]
            )
            for m in moduli:
                for name, K, G in zip(m.members, m.bulk, m.shear, strict=True):
                    w.writerow([m.kinematics, m.size, name, repr(float(K)), repr(float(G)), "", ""])
            for m in moduli:
                s = m.summary()
                w.writerow(
                    [
                        m.kinematics,
                        m.size,
                        f"mean of {s['n_rves']}",
                        repr(s["bulk_mean_Pa"]),
                        repr(s["shear_mean_Pa"]),
                        repr(s["bulk_se_Pa"]),
                        repr(s["shear_se_Pa"]),
                    ]
                )

    return atomic_write(path, write)


COMPONENTS = (("s11", 0, 0), ("s22", 1, 1), ("s12", 0, 1))


def write_merged_h5(path, curves: list[SetCurve], missing: list[Task]) -> Path:
    """``/<case>/n<size>/{x, mean, std, cauchy}`` (+ member names); missing keys as an attribute.

    Relaxed sets go to ``/<case>/n<size>_relaxed`` (attribute ``kinematics``, and
    ``count``: RVEs per increment).
    """

    def fill(f):
        f.attrs["units"] = "sigma: Pa (Cauchy, tension positive); x: F component [-]"
        f.attrs["std"] = "sample standard deviation over the RVEs of a set (ddof=1)"
        f.attrs["missing_tasks"] = [t.key for t in missing] or [""]
        for c in curves:
            g = f.create_group(f"{c.case}/{c.label}")
            for name in ("x", "mean", "std", "cauchy"):
                create_dataset(g, name, getattr(c, name), ONE if name == "x" else PA)
            g.attrs["members"] = list(c.members)
            g.attrs["component"] = LOAD_CASES[c.case].symbol
            if c.kinematics != "affine":  # affine groups as before the kinematics key
                g.attrs["kinematics"] = c.kinematics
                create_dataset(g, "count", c.count, ONE)

    return write_h5(path, fill)


def write_merged_csv(path, curves: list[SetCurve]) -> Path:
    """Long table: case, size, n_rves, increment, F component, mean/std of s11, s22, s12 [Pa].

    Where the study has relaxed sets, a last column ``kinematics`` names each
    row's (an affine-only study's table has the columns of before).
    """
    head = ["case", "size", "n_rves", "increment", "component", "x"]
    for name, _, _ in COMPONENTS:
        head += [f"mean_{name}_Pa", f"std_{name}_Pa"]
    with_kin = any(c.kinematics != "affine" for c in curves)
    if with_kin:
        head.append("kinematics")

    def write(tmp):
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(head)
            for c in curves:
                for n, x in enumerate(c.x):
                    row = [
                        c.case,
                        c.size,
                        len(c.members) if c.count is None else int(c.count[n]),
                        n,
                        LOAD_CASES[c.case].symbol,
                        repr(float(x)),
                    ]
                    for _, i, j in COMPONENTS:
                        row += [repr(float(c.mean[n, i, j])), repr(float(c.std[n, i, j]))]
                    if with_kin:
                        row.append(c.kinematics)
                    w.writerow(row)

    return atomic_write(path, write)


def merge(out_dir, *, log=None) -> MergeReport:
    """Figures, HDF5 and CSV from whichever tasks are finished; lists the missing ones.

    Missing tasks are named on ``log`` (default stderr) and in
    ``out_dir/missing_tasks.txt`` (absent when none is missing); the sets
    they belong to are plotted from the RVEs that are finished.
    """
    from workflows.studies.study_plots import plot_figure

    log = sys.stderr if log is None else log
    out_dir = Path(out_dir)
    t0 = time.perf_counter()
    tasks, study = read_task_list(out_dir)
    finished, missing = split_finished(out_dir, tasks)
    index = {t.key: k for k, t in enumerate(tasks)}
    missing_file = out_dir / "missing_tasks.txt"
    if missing:
        lines = [f"{index[t.key]} {t.key}" for t in missing]
        print(
            f"merge: {len(missing)} of {len(tasks)} tasks missing: "
            + ", ".join(t.key for t in missing),
            file=log,
            flush=True,
        )
        atomic_write(missing_file, lambda tmp: tmp.write_text("\n".join(lines) + "\n"))
    else:
        missing_file.unlink(missing_ok=True)
    curves = aggregate(out_dir, finished)
    failed = _failed_tasks(out_dir, finished)
    for key, why in failed:
        print(f"merge: task {key} FAILED at {why} (its converged increments are kept)", file=log)
    moduli = aggregate_moduli(out_dir, finished)
    files = [
        write_merged_h5(out_dir / "study.h5", curves, missing),
        write_merged_csv(out_dir / "study.csv", curves),
    ]
    for name, cases in FIGURES.items():
        files.append(
            plot_figure(out_dir / f"{name}.png", curves, cases, study=study, missing=missing)
        )
    if moduli:
        from workflows.studies.study_plots import plot_moduli

        files.append(write_moduli_csv(out_dir / "moduli.csv", moduli))
        files.append(plot_moduli(out_dir / "moduli.png", moduli, study=study))
    write_json(
        out_dir / "run.json",
        {
            "kind": "rve_study merge",
            "study": study,
            "n_tasks": len(tasks),
            "finished": [t.key for t in finished],
            "missing": [t.key for t in missing],
            "failed": dict(failed),
            "moduli": [m.summary() for m in moduli],
            "load_cases": {k: vars(c) for k, c in LOAD_CASES.items()},
            "task_seconds": _task_seconds(out_dir, finished),
            "timings": {"merge_s": time.perf_counter() - t0},
            "provenance": provenance(),
            "files": [str(f) for f in files],
        },
    )
    print(f"merge: {len(finished)} of {len(tasks)} tasks -> {out_dir}", file=log, flush=True)
    return MergeReport(finished, missing, curves, files, moduli, tuple(failed))


def _failed_tasks(out_dir, finished: list[Task]) -> list[tuple[str, str]]:
    """(key, where and why) of the finished tasks whose path stopped early."""
    out = []
    for t in finished:
        why = read_result_h5(result_path(out_dir, t)).attrs.get("failure", "")
        if why:
            out.append((t.key, str(why)))
    return out


def _task_seconds(out_dir, finished: list[Task]) -> dict:
    return {
        t.key: float(read_result_h5(result_path(out_dir, t)).attrs.get("seconds", np.nan))
        for t in finished
    }
