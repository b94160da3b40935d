"""The generic ``report.md`` and ``run.json`` of a run (any scene), and the table
pieces a scene's own report reuses (the slope: workflows/scenes/slope/report.py).

The generic report: status (completed, STOPPED on purpose, or FAILED with where, the last converged
load factors and why), a short reading (largest von Mises stress, smallest
singular value of F, contacts, Newton iterations, cross-check, global balance of
reactions and loads), the load steps, the schedule, the rigid bodies' motion and
load, parameters, provenance, versions, timings, files.  No comparison with a
paper: that belongs to a scene.
"""

from __future__ import annotations

import json

import numpy as np

from coupler.tensors import smallest_singular_value
from workflows.output.fields import von_mises_gauss
from workflows.output.results import to_json


def flatten(d: dict, prefix: str = "") -> dict:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}`` (lists kept as values)."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def kv_table(d: dict, head=("quantity", "value")) -> list[str]:
    """A two-column markdown table of ``d`` (floats to 4 digits)."""
    lines = [f"| {head[0]} | {head[1]} |", "|---|---|"]
    for k, v in d.items():
        lines.append(f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |")
    return lines


def provenance_rows(run) -> dict:
    """Git commit, date, host, command line and the RVE's name and SHA-256."""
    p = run.provenance
    rve = p.get("rve", {})
    return {
        "git commit": p.get("git_commit", "unknown"),
        "date (UTC)": p.get("date", "unknown"),
        "host": p.get("host", "unknown"),
        "command": "`" + " ".join(p.get("argv", [])) + "`",
        "RVE": rve.get("name", str(run.rve_path) or "none (continuum material)"),
        "RVE SHA-256": rve.get("sha256", "unknown"),
    }


def global_balance(st) -> dict:
    """Sum of support reactions against the sum of external loads (with what the
    rigid bodies transmit) of one step [N/m]: at equilibrium they cancel."""
    reactions = np.asarray(st.reactions).sum(axis=0)
    external = np.asarray(st.external).sum(axis=0)
    scale = max(np.abs(np.asarray(st.reactions)).sum(), np.abs(np.asarray(st.external)).sum())
    return {
        "reactions_sum": reactions.tolist(),
        "external_sum": external.tolist(),
        "relative_imbalance": float(np.linalg.norm(reactions + external) / scale)
        if scale > 0
        else 0.0,
    }


def reading(run) -> dict:
    """The numbers of the generic report (final step)."""
    st = run.steps[-1]
    vm = von_mises_gauss(st)
    d = np.shape(st.F)[-1]
    gp = np.asarray(run.gauss_points).reshape(-1, d)
    smin = smallest_singular_value(np.asarray(st.F).reshape(-1, d, d))
    contacts = np.asarray(st.contacts).reshape(-1)
    devs = [s.crosscheck_deviation for s in run.steps if s.crosscheck_deviation is not None]
    return {
        "final_step": int(st.index),
        "final_load": dict(st.load),
        "max_displacement": float(np.linalg.norm(np.asarray(st.displacement), axis=1).max()),
        "max_von_mises": float(vm.max()),
        "max_von_mises_at": gp[int(np.argmax(vm))],
        "min_sigma_F": float(smin.min()),
        "min_sigma_F_at": gp[int(np.argmin(smin))],
        "min_contacts": int(contacts.min()),
        "zero_contact_points": int(np.sum(contacts == 0)),
        "gauss_points": int(contacts.size),
        "iterations_total": int(sum(len(s.energy_norm) for s in run.steps)),
        "total_cuts": int(sum(s.cuts for s in run.steps)),
        "crosscheck_max": max(devs) if devs else None,
        "crosscheck_steps": len(devs),
        "bodies": {k: list(v) for k, v in st.bodies.items()},
        "body_loads": {k: list(v) for k, v in st.body_loads.items()},
        "balance": global_balance(st),
    }


def _factors(load: dict) -> str:
    return ", ".join(f"{k} {v:.6g}" for k, v in load.items()) or "none"


def stopped_lines(run) -> list[str]:
    """The first lines of the report of a run stopped on purpose (``run.stopped``: a wall
    limit or a signal, workflows/run/stop.py): STOPPED with where, never FAILED."""
    s = run.stopped
    if s["reason"] == "signal":
        why = f"signal {s.get('signal', '')}".strip()
    else:
        why = f"wall limit {s['wall_limit']:g} s"
    why += f", after {s['elapsed']:.0f} s"
    line = (
        f"**Status: STOPPED** ({why}) at step {s['step']} of {s['last_step']}, load factor "
        f"{s['load_factor']:.6g} ({_factors(s['load'])}): not a failure, the run was stopped "
        "on purpose."
    )
    if s.get("abandoned"):
        line += f" The step in progress ({s['step'] + 1}) was abandoned."
    kept = (
        f"Every converged step (0-{s['step']}) is below and in every file of this folder; "
        "`--restart` with the same --out continues the run from its checkpoint "
        "(checkpoint.h5) bitwise as if it had not stopped."
    )
    return [line, "", kept, ""]


def status_lines(run) -> list[str]:
    """The first lines of a generic report: completed, or FAILED with where and why, or
    STOPPED (:func:`stopped_lines`)."""
    f = run.failure
    if f is None and getattr(run, "stopped", None) is not None:
        return stopped_lines(run)
    if f is None:
        last = run.steps[-1].index
        return [f"**Status: completed** (every load step converged: steps 0-{last}).", ""]
    stage = f" ({f['stage']})" if "stage" in f else ""
    line = f"**Status: FAILED** at load step {f['step']} of {f['last_step']}{stage}"
    if "target" in f:
        moving = ", ".join(f"{n} {f['target'][n]:.6g}" for n in f.get("moving", f["target"]))
        line += (
            f": load factor {moving} not reached after {f['cuts']} step cuts. Last converged "
            f"load factors: {_factors(f['last_converged'])} (the limit-load estimate of this "
            f"run). Why: {f['reason']}."
        )
    else:
        line += f": {f['message']}."
    kept = "The converged steps below and in every file of this folder"
    if "limit_state_step" in f:
        what = (
            "starting state (the reference state: no load beyond it converged)"
            if f.get("limit_state_start")
            else "largest converged load of the limit-load search"
            if "limit_search" in f
            else "last converged sub-increment"
        )
        kept += (
            f"; so is step {f['limit_state_step']}, the failed step's {what} "
            "(not its target): the state at the limit-load estimate"
        )
    else:
        kept += "; the failed step is not"
    return [line, "", kept + ".", "", *limit_search_lines(f)]


def limit_search_lines(f: dict, values=None, label=None) -> list[str]:
    """The limit-load search of a failure record (``failure.limit_search``): the bracket
    [converged, failed] of each moving factor and one table row per bisection trial
    (none without a search).  ``values(name, a, b)`` may add what the factors mean
    (the slope: the footing force); ``label(name)`` names a factor (default
    ``"load factor <name>"``)."""
    s = f.get("limit_search")
    if s is None:
        return []
    a, b = s["converged"], s["failed"]
    parts = []
    for n in s["moving"]:
        extra = "" if values is None else values(n, a.get(n, 0.0), b.get(n, 0.0))
        name = f"load factor {n}" if label is None else label(n)
        parts.append(f"{name} in [{a.get(n, 0.0):.8g}, {b.get(n, 0.0):.8g}]{extra}")
    trials = s["trials"]
    done = sum(t["converged"] for t in trials)
    lines = [
        f"**Limit load (bisection of the load factor):** {'; '.join(parts)}: width "
        f"{s['width']:.3g} (tolerance {s['tolerance']:.3g}). The lower end converged, the "
        f"upper end failed, each tried in one Newton attempt from the last converged "
        f"(committed) state; {len(trials)} trial{'s' if len(trials) != 1 else ''}, "
        f"{done} converged.",
        "",
    ]
    if trials:
        lines += ["| trial | " + " | ".join(s["moving"]) + " | result |", "|---:|"]
        lines[-1] += "---:|" * len(s["moving"]) + "---|"
        for k, t in enumerate(trials, 1):
            got = (
                f"converged ({t['iterations']} iterations)"
                if t["converged"]
                else f"failed: {t['reason']}".replace("|", "\\|")  # a table cell
            )
            row = [str(k), *(f"{t['load'].get(n, 0.0):.8g}" for n in s["moving"]), got]
            lines.append("| " + " | ".join(row) + " |")
        lines.append("")
    return lines


def steps_table(run) -> list[str]:
    """One row per step: load factors, iterations, cuts, bodies, stress, contacts."""
    names = list(dict.fromkeys(n for st in run.steps for n in st.load))
    bodies = list(dict.fromkeys(b for st in run.steps for b in st.bodies))
    head = ["step", *names, "iterations", "cuts"]
    three = bool(run.steps) and np.shape(run.steps[0].displacement)[-1] == 3
    head += [f"{b} {BODY_HEAD_3D if three else BODY_HEAD}" for b in bodies]
    head += ["max σ_vM [kPa]", "min contacts", "cross-check dev.", "wall time [s]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---:|" * len(head)]
    for st in run.steps:
        dev = "-" if st.crosscheck_deviation is None else f"{st.crosscheck_deviation:.2e}"
        mark = " (limit state)" if st.limit_state else ""
        row = [f"{st.index}{mark}", *(f"{st.load.get(n, 0.0):.4g}" for n in names)]
        row += [str(len(st.energy_norm)), str(st.cuts)]
        for b in bodies:
            row.append(body_cell(st.bodies.get(b), three))
        row += [f"{von_mises_gauss(st).max() / 1e3:.4g}", str(int(np.min(st.contacts))), dev]
        row.append(f"{st.wall_time:.2f}")
        lines.append("| " + " | ".join(row) + " |")
    return lines


BODY_HEAD = "u_x, u_y [m], θ [°]"
BODY_HEAD_3D = "u_x, u_y, u_z [m], ψ_x, ψ_y, ψ_z [°]"


def body_cell(q, three: bool = False) -> str:
    """A rigid body's motion in a table cell: its displacements [m], then its rotation
    (2D: theta; 3D: the rotation vector psi) in degrees."""
    n = 3 if three else 1
    q = (np.nan,) * (n + 3 if three else 3) if q is None else q
    u, rot = q[: len(q) - n], q[len(q) - n :]
    return ", ".join([*(f"{v:.4g}" for v in u), *(f"{np.degrees(v):.3g}" for v in rot)])


def _reading_text(run, r) -> list[str]:
    lines = [
        f"- Final step {r['final_step']} (load factors {_factors(r['final_load'])}): largest "
        f"displacement {r['max_displacement']:.4g} m.",
        f"- Largest von Mises stress: {r['max_von_mises'] / 1e3:.4g} kPa at the Gauss point "
        f"({', '.join(f'{c:.3g}' for c in r['max_von_mises_at'])}) m; smallest "
        f"singular value of F: {r['min_sigma_F']:.3f}.",
        f"- Contacts: at least {r['min_contacts']} per RVE; {r['zero_contact_points']} of "
        f"{r['gauss_points']} Gauss points have lost every contact.",
        f"- Newton: {r['iterations_total']} iterations in all, {r['total_cuts']} step cuts.",
    ]
    for b, Q in r["body_loads"].items():
        if len(Q) == 6:  # 3D: force [N] and moment [N m] about the pole
            lines.append(
                f"- Rigid body {b}: transmits Q = ({', '.join(f'{v:.4e}' for v in Q[:3])}) N, "
                f"M = ({', '.join(f'{v:.4e}' for v in Q[3:])}) N m."
            )
            continue
        lines.append(
            f"- Rigid body {b}: transmits Q = ({Q[0]:.4e}, {Q[1]:.4e}) N/m, M = {Q[2]:.4e} N m/m."
        )
    if r["crosscheck_max"] is not None:
        lines.append(
            f"- Cross-check with the partner engine: largest relative deviation of P "
            f"{r['crosscheck_max']:.2e} over {r['crosscheck_steps']} steps."
        )
    b = r["balance"]
    lines.append(
        f"- Equilibrium: |Σ reactions + Σ external loads| (the residual left at the free "
        f"unknowns) = {b['relative_imbalance']:.1e} of the loads."
    )
    return lines


def parameters(run) -> dict:
    """The generic parameters of a run."""
    return {
        "scene type": run.kind,
        "engine": run.engine,
        "rve": str(run.rve_path) or "none (continuum material)",
        ("kn [N/m]" if is_3d(run) else "kn [N/m^2]"): run.kn,
        "elements": len(run.cells),
        "nodes": len(run.nodes),
        "load steps": len(run.steps),
    }


def run_sections(run, timings: dict, params: dict, files: list[str]) -> list[str]:
    """Steps, parameters, scene, provenance, versions, timings, files."""
    stages = [f"{s['name']}: {s['steps']} step(s) to {_factors(s['factors'])}" for s in run.stages]
    return [
        "## Load steps", "", *steps_table(run), "",
        "## Schedule", "", *(f"- {s}" for s in stages), "",
        "## Parameters", "", *kv_table(params), "", "Scene as loaded:", "",
        *kv_table(flatten(json.loads(to_json(run.scene))), ("scene key", "value")), "",
        "## Provenance", "", *kv_table(provenance_rows(run)), "",
        "## Versions", "", *kv_table(dict(run.versions), ("package", "version")), "",
        "## Timings", "",
        *kv_table({f"{k} [s]": float(v) for k, v in timings.items()}, ("phase", "wall time")),
        "", "Timings are wall-clock on a shared machine and noisy; `output` covers the files "
        "before this report.", "",
        "## Files", "", *files, "",
    ]  # fmt: skip


def generic_files(run) -> list[str]:
    """The Files section's lines of results.h5, the XDMF series and run.json."""
    k = run.kind
    return [
        "- `results.h5`: full record (layout in `workflows/output/results.py`)",
        f"- `{k}.xdmf` (mesh) and `{k}_gauss.xdmf` (Gauss points) + `{k}.h5`: ParaView "
        "series over the steps",
        "- `run.json`: parameters, provenance, versions, timings and the numbers above",
    ]


def note_lines(run) -> list[str]:
    """Lines under the status: what the scene asked for that the run could not write
    (steps named in ``[output] states`` under affine kinematics, workflows/run/state_steps.py)."""
    from workflows.run.state_steps import run_note

    note = run_note(run)
    return [] if note is None else [f"Note: {note} (docs/scenes.md).", ""]


def is_3d(run) -> bool:
    """Whether the run's mesh is three-dimensional (hexahedra, nodes (n, 3))."""
    return np.shape(run.nodes)[-1] == 3


def units_line(run) -> str:
    """The report's line on the units: plane strain per unit thickness, or 3D."""
    if is_3d(run):
        return "Three-dimensional (stresses in Pa, forces in N; docs/theory.md, Units)."
    return ("Plane strain, per unit thickness (stresses in Pa, forces in N/m; docs/theory.md, "
            "Units).")  # fmt: skip


def report_markdown(run, output_time: float, title: str | None = None) -> str:
    """The text of a generic ``report.md``."""
    timings = dict(run.timings)
    timings.setdefault("output", output_time)
    title = title or f"Two-scale FE x DEM-RVE run: {run.kind}"
    lines = [
        f"# {title}", "", *status_lines(run), *note_lines(run),
        units_line(run), "",
        "## Reading", "", *_reading_text(run, reading(run)), "",
        *run_sections(run, timings, parameters(run), generic_files(run)),
    ]  # fmt: skip
    return "\n".join(lines)


def run_json(run, output_time: float, extra: dict | None = None) -> str:
    """The text of a generic ``run.json``."""
    timings = dict(run.timings)
    timings.setdefault("output", output_time)
    obj = {
        "status": run.status,
        "failure": run.failure,
        **({} if run.stopped is None else {"stopped": run.stopped}),
        "kind": run.kind,
        "parameters": parameters(run),
        "stages": run.stages,
        "scene": run.scene,
        "versions": run.versions,
        "provenance": run.provenance,
        "timings": timings,
        "reading": reading(run),
        "steps": [
            {
                "index": st.index,
                "load": st.load,
                "limit_state": bool(st.limit_state),
                "iterations": len(st.energy_norm),
                "cuts": int(st.cuts),
                "bodies": st.bodies,
                "body_loads": st.body_loads,
                "max_von_mises": float(von_mises_gauss(st).max()),
                "min_contacts": int(np.min(st.contacts)),
                "crosscheck_deviation": st.crosscheck_deviation,
                "wall_time": float(st.wall_time),
            }
            for st in run.steps
        ],
        **(extra or {}),
    }
    return json.dumps(json.loads(to_json(obj)), indent=2) + "\n"
