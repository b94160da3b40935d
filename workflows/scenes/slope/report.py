"""``report.md`` and ``run.json`` of a slope run: the figures and tables with
a short reading generated from the numbers, parameters, versions, timings, and
the comparison with the paper (§5, Figs. 6-7, Table 2), which only the slope has.
The table pieces are the generic report's (workflows/output/report.py).
"""

from __future__ import annotations

import json
import re

import numpy as np

from coupler.citation import citation_line
from coupler.micro.registry import partner
from coupler.tensors import smallest_singular_value
from workflows.output.fields import von_mises_gauss
from workflows.output.report import (
    flatten,
    kv_table,
    limit_search_lines,
    note_lines,
    provenance_rows,
    stopped_lines,
)
from workflows.output.results import to_json
from workflows.scenes.slope import tables as slope_tables
from workflows.scenes.slope.points import footing_numbers

__all__ = ["balance", "flatten", "mesh_area", "report_markdown", "run_json", "status_lines"]


def gravity_factor(st) -> float:
    """The step's gravity factor (1 but in a limit state inside the dead-load step)."""
    return float((st.load or {}).get("gravity", 1.0))


def kinematics(run) -> str:
    """ "affine" or "relaxed": the scene's solver.kinematics (``engine.kinematics`` in a
    results.h5 written before every scene type took solver.kinematics)."""
    scene = run.scene or {}
    for section in ("solver", "engine"):
        value = (scene.get(section) or {}).get("kinematics")
        if value is not None:
            return str(value)
    return "affine"


def _step_row(run, st) -> dict:
    vm = von_mises_gauss(st)
    foot = footing_numbers(run, st)
    return {
        "index": st.index,
        "load_factor": float(st.load_factor),
        "limit_state": bool(st.limit_state),
        "iterations": len(st.energy_norm),
        "cuts": int(st.cuts),
        "footing_u_y": foot["u_y"],
        "tilt_deg": foot["tilt_deg"],
        "max_von_mises": float(vm.max()),
        "min_contacts": int(np.min(st.contacts)),
        "crosscheck_deviation": st.crosscheck_deviation,
        "wall_time": float(st.wall_time),
        **({} if gravity_factor(st) == 1.0 else {"gravity_factor": gravity_factor(st)}),
        **({} if st.micro is None else {"micro": st.micro}),
    }


def mesh_area(run) -> float:
    """Reference area of the mesh (shoelace formula per element) [m^2]."""
    c = np.asarray(run.nodes)[np.asarray(run.cells)]
    x, y = c[..., 0], c[..., 1]
    return float(0.5 * np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y))


def balance(run, st) -> dict:
    """Global equilibrium of one step from the support reactions alone.

    The confining traction P(I) N has zero resultant (docs/theory.md §5), so the
    reactions must carry the weight ``rho g A`` and the footing force:
    ``sum R = (0, rho g A - lambda F_y)`` [N/m].
    """
    total = np.asarray(st.reactions).sum(axis=0)
    weight = run.rho * run.gravity * mesh_area(run) * gravity_factor(st)
    expected = np.array([0.0, weight])
    expected[1] -= float(st.load_factor) * float(run.footing["force"])
    # no load at all (a limit state at the reference state): relative to the reactions
    scale = float(np.linalg.norm(expected)) or float(np.linalg.norm(total))
    off = float(np.linalg.norm(total - expected))
    return {
        "reactions_sum": total.tolist(),
        "expected": expected.tolist(),
        "relative_imbalance": off / scale if scale > 0 else 0.0,
    }


def reading(run, points) -> dict:
    """The numbers the report's text is made of (final step unless noted)."""
    st = run.steps[-1]
    vm = von_mises_gauss(st)
    k_vm = int(np.argmax(vm))
    smin = smallest_singular_value(np.asarray(st.F).reshape(-1, 2, 2))
    contacts = np.asarray(st.contacts).reshape(-1)
    footing_steps = [s for s in run.steps if s.index > 0] or run.steps
    iters = [len(s.energy_norm) for s in footing_steps]
    devs = [s.crosscheck_deviation for s in run.steps if s.crosscheck_deviation is not None]
    gp = np.asarray(run.gauss_points).reshape(-1, 2)
    return {
        "final_step": int(st.index),
        "final_load_factor": float(st.load_factor),
        "footing": footing_numbers(run, st),
        "max_settlement_at": np.asarray(run.nodes)[footing_numbers(run, st)["max_settlement_node"]],
        "max_von_mises": float(vm.max()),
        "max_von_mises_at": gp[k_vm],
        "min_sigma_F": float(smin.min()),
        "min_sigma_F_at": gp[int(np.argmin(smin))],
        "min_contacts": int(contacts.min()),
        "zero_contact_points": int(np.sum(contacts == 0)),
        "gauss_points": int(contacts.size),
        "iterations_min": min(iters),
        "iterations_max": max(iters),
        "iterations_total": int(sum(len(s.energy_norm) for s in run.steps)),
        "total_cuts": int(sum(s.cuts for s in run.steps)),
        "orders": [
            slope_tables.convergence_order(s.energy_norm, _round_off(run)) for s in footing_steps
        ],
        "round_off": _round_off(run),
        "crosscheck_max": max(devs) if devs else None,
        "crosscheck_engine": partner(run.engine),
        "table2_iterations": {
            k: len(v.energy_norm) for k, v in slope_tables.table2_steps(run).items()
        },
        "crosscheck_steps": len(devs),
        "balance": balance(run, st),
        "panel_counts_agree": all(p["count"] == p["count_run"] for p in points),
    }


def _round_off(run) -> float:
    """The e_k below which an iteration counts as round-off: the run's Newton tolerance."""
    solver = (run.scene.get("solver") or {}) if isinstance(run.scene, dict) else {}
    tol = solver.get("tolerance")
    return float(tol) if isinstance(tol, (int, float)) and tol > 0 else slope_tables.ROUND_OFF


def _reading_text(r) -> list[str]:
    f = r["footing"]
    orders = [o for o in r["orders"] if o is not None]
    sense = "clockwise" if f["tilt_deg"] < 0 else "counter-clockwise"
    lines = [
        f"- Final step {r['final_step']} (load factor {r['final_load_factor']:.3g}): the footing "
        f"settles by {-f['u_y']:.4g} m and moves {f['u_x']:.4g} m horizontally; it tilts by "
        f"{f['tilt_deg']:.3g}° ({sense}).",
        f"- Largest settlement in the mesh: {f['max_settlement']:.4g} m at node "
        f"({r['max_settlement_at'][0]:.2f}, {r['max_settlement_at'][1]:.2f}) m.",
        f"- Largest von Mises stress: {r['max_von_mises'] / 1e3:.4g} kPa at the Gauss point "
        f"({r['max_von_mises_at'][0]:.2f}, {r['max_von_mises_at'][1]:.2f}) m; smallest singular "
        f"value of F: {r['min_sigma_F']:.3f} at ({r['min_sigma_F_at'][0]:.2f}, "
        f"{r['min_sigma_F_at'][1]:.2f}) m.",
        f"- Contacts: at least {r['min_contacts']} per RVE; {r['zero_contact_points']} of "
        f"{r['gauss_points']} Gauss points have lost every contact.",
        f"- Newton: {r['iterations_min']}–{r['iterations_max']} iterations per footing step "
        f"({r['iterations_total']} in all, {r['total_cuts']} step cuts).",
    ]
    if orders:
        lines.append(
            f"- Observed convergence order from the last three iterations above round-off: median "
            f"{np.median(orders):.2f} over {len(orders)} footing steps (2 = quadratic; "
            f"iterations with e_k <= {r['round_off']:.0e}, the solver's tolerance, are left "
            "out: there e_k is round-off)."
        )
    it = r["table2_iterations"]
    if it:
        ours = ", ".join(f"{k}: {n}" for k, n in it.items())
        paper = ", ".join(f"{k}: {len(slope_tables.paper_energy_norm(k))}" for k in it)
        lines.append(f"- Iterations of the Table 2 steps: {ours} (paper, same steps: {paper}).")
    if r["crosscheck_max"] is not None:
        lines.append(
            f"- Cross-check with the {r['crosscheck_engine']} engine: largest relative deviation "
            f"of P {r['crosscheck_max']:.2e} over {r['crosscheck_steps']} steps."
        )
    b = r["balance"]
    lines.append(
        f"- Equilibrium: Σ support reactions = ({b['reactions_sum'][0]:.4e}, "
        f"{b['reactions_sum'][1]:.4e}) N/m against weight ρgA plus footing force "
        f"(0, {b['expected'][1]:.4e}) N/m: relative deviation {b['relative_imbalance']:.1e}."
    )
    if not r["panel_counts_agree"]:
        lines.append(
            "- WARNING: the contact counts of the RVE panels differ from the run's counts."
        )
    return lines


def _steps_table(run) -> list[str]:
    lines = [
        "| step | load factor | iterations | cuts | footing u_y [m] | tilt [°] | "
        "max σ_vM [kPa] | min contacts | cross-check dev. | wall time [s] |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for st in run.steps:
        r = _step_row(run, st)
        dev = "-" if r["crosscheck_deviation"] is None else f"{r['crosscheck_deviation']:.2e}"
        mark = " (limit state)" if r["limit_state"] else ""
        lines.append(
            f"| {r['index']}{mark} | {r['load_factor']:.3g} | {r['iterations']} | {r['cuts']} | "
            f"{r['footing_u_y']:.4g} | {r['tilt_deg']:.3g} | "
            f"{r['max_von_mises'] / 1e3:.4g} | {r['min_contacts']} | {dev} | "
            f"{r['wall_time']:.2f} |"
        )
    return lines


def _micro_section(run) -> list[str]:
    """Relaxed RVEs: per load step the Gauss points that jumped to another minimum, and
    how the macro Newton coped (line-search dampings, step cuts)."""
    steps = [st for st in run.steps if st.micro is not None]
    if not steps:
        return []
    lines = [
        "## Micro states and rearrangements (relaxed RVEs)", "",
        "Each Gauss point keeps its committed fluctuations w_n; every Newton evaluation "
        "relaxes from them, and a converged (sub-)increment commits (docs/relaxed.md). A "
        "Gauss point *jumped* to another minimum in a step when the contact set of its "
        "committed state changed and its energy W dropped "
        "(`coupler/micro/state/rearrangements.py`; "
        "an upper estimate: an elastic unloading that opens a contact counts too). A jump "
        "that spoils a Newton step shows as line-search dampings (α < 1) and step cuts.", "",
        "| step | load factor | jumped | contact set changed | energy dropped | "
        "damped Newton steps | cuts | RVE Newton iterations (max) |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]  # fmt: skip
    for st in steps:
        m = st.micro
        mark = " (limit state)" if st.limit_state else ""
        its = "-" if m.get("micro_iterations_max") is None else m["micro_iterations_max"]
        load = f"{st.load_factor:.3g}"
        if gravity_factor(st) < 1.0:
            load = f"gravity {gravity_factor(st):.4g}"
        lines.append(
            f"| {st.index}{mark} | {load} | {m['jumped']} | {m['contact_set_changed']} | "
            f"{m['energy_dropped']} | {m['damped']} | {st.cuts} | {its} |"
        )
    total = sum(st.micro["jumped"] for st in steps)
    n = int(np.prod(np.shape(steps[-1].contacts)))
    lines += ["", f"{total} jumps in all over {len(steps)} steps and {n} Gauss points.", ""]
    if run.failure is not None or run.stopped is not None:
        into = "the failing step was running into" if run.failure else "forming at the stop"
        lines += [
            "![mechanism](mechanism.png)", "",
            "The last converged state and its incremental displacement (from the step "
            f"before it): the mechanism {into}.", "",
        ]  # fmt: skip
    return lines


def _points_table(points) -> list[str]:
    lines = [
        "| panel | chosen as | element | Gauss point | X [m] | contacts | σ_vM [kPa] |",
        "|---|---|---:|---:|---|---:|---:|",
    ]
    for p in points:
        lines.append(
            f"| {p['label']} | {p['reason']} | {p['element']} | {p['gauss']} | "
            f"({p['X'][0]:.2f}, {p['X'][1]:.2f}) | {p['count']} | "
            f"{p['von_mises'] / 1e3:.4g} |"
        )
    return lines


def _parameters(run) -> dict:
    f = run.footing
    return {
        "engine": run.engine,
        "kinematics": kinematics(run),
        "rve": str(run.rve_path),
        "kn [N/m^2]": run.kn,
        "rho [kg/m^3]": run.rho,
        "g [m/s^2]": run.gravity,
        "elements": len(run.cells),
        "nodes": len(run.nodes),
        "load steps": len(run.steps),
        "footing [m]": f"x = {f['x0']:g} .. {f['x1']:g} (width {f['x1'] - f['x0']:g})",
        "load point x [m]": f["load_x"],
        "eccentricity [m]": float(f["load_x"] - np.asarray(f["centre"])[0]),
        "footing force [N/m]": f["force"],
    }


def _figure_sections(run, points) -> list[str]:
    table2 = slope_tables.table2_markdown(run).split("\n", 2)[2]
    lines = [
        "## Mesh and boundary conditions (Fig. 6)", "",
        "![mesh and boundary conditions](mesh_bc.png)", "",
        "Bottom fixed, sides on vertical rollers; the confining traction P(I)·N acts on the "
        "whole boundary (docs/theory.md §5); the rigid footing carries the eccentric force.", "",
        "## von Mises stress and RVE force networks (Fig. 7)", "",
        "![von Mises stress and RVEs](von_mises.png)", "",
        "Contact force networks of the deformed RVEs (cell F·H, particles to scale, line "
        "width ∝ contact force with one scale for all four panels):", "",
        *_points_table(points), "",
        "## Newton convergence (Table 2)", "", "![Newton convergence](newton.png)", "",
        table2.strip(), "", "Every step: [newton.md](newton.md), [newton.csv](newton.csv).", "",
    ]  # fmt: skip
    return [line for line in lines if _written(run, line)]


def _written(run, line: str) -> bool:
    """False for a line that shows or links a file the run's outputs list leaves out."""
    if run.outputs is None:
        return True
    links = re.findall(r"\]\(([^)]+)\)", line)
    return all(name in run.outputs for name in links)


def _run_sections(run, timings: dict) -> list[str]:
    return [
        "## Load steps", "", *_steps_table(run), "",
        "## Parameters", "", *kv_table(_parameters(run)), "", "Scene as loaded:", "",
        *kv_table(flatten(json.loads(to_json(run.scene))), ("scene key", "value")), "",
        "## Provenance", "", *kv_table(provenance_rows(run)), "",
        "## Versions", "", *kv_table(dict(run.versions), ("package", "version")), "",
        "## Timings", "",
        *kv_table({f"{k} [s]": float(v) for k, v in timings.items()}, ("phase", "wall time")),
        "", "Timings are wall-clock on a shared machine and noisy; `output` covers the files "
        "before this report.", "",
        "## Files", "", "- `results.h5`: full record (layout in `workflows/output/results.py`)",
        "- `slope.xdmf` (mesh) and `slope_gauss.xdmf` (Gauss points) + `slope.h5`: ParaView "
        "series over the steps",
        "- `run.json`: parameters, provenance, versions, timings and the numbers above", "",
    ]  # fmt: skip


def _step_range(n: int) -> str:
    return "step 0 is" if n == 1 else f"steps 0-{n - 1} are"  # n >= 1: gravity converged


def _kept_load(f: dict) -> str:
    """What the limit-state step is: a cut sub-increment, the search's converged end, or
    the state a failed first step started from."""
    if f.get("limit_state_start"):
        return "starting state (the reference state: no load beyond it converged)"
    if "limit_search" in f:
        return "largest converged load of the limit-load search, the lower end of its bracket,"
    return "last converged sub-increment"


def status_lines(run) -> list[str]:
    """The first lines of ``report.md``: whether the run reached full load, and if not
    at which load it stopped, the last converged load factor and why."""
    f = run.failure
    if f is None and run.stopped is not None:  # on purpose: a wall limit, a signal
        return stopped_lines(run)
    if f is None:
        n = len(run.steps) - 1
        return [
            f"**Status: completed** (full load reached: the gravity step and {n} footing "
            f"step{'s' if n != 1 else ''}).",
            "",
        ]
    line = [f"**Status: FAILED** at load step {f['step']} of {f['last_step']}"]
    if "target" in f:
        force = float(run.footing["force"])
        reached = f["last_converged"]
        # the dead-load step (its target has gravity 1, footing 0) or a footing step
        what = "gravity" if reached.get("gravity", 1.0) < 1.0 else "footing"
        estimate = (
            f"a footing force of {reached.get('footing', 0.0) * force:.4g} N/m: the limit-load "
            "estimate of this run"
            if what == "footing"
            else f"the slope carried {reached.get('gravity', 1.0):.4g} of its own weight: the "
            "limit-load estimate of the dead load"
        )
        line.append(
            f": the {what} load factor {f['target'].get(what, 0.0):.6g} was not reached after "
            f"{f['cuts']} step cuts. Last converged load: gravity factor "
            f"{reached.get('gravity', 1.0):.6g}, footing factor "
            f"{reached.get('footing', 0.0):.6g} ({estimate}). "
            f"Why: {f['reason']}."
        )
    else:
        line.append(f": {f['message']}.")
    n = len(run.steps) - (1 if "limit_state_step" in f else 0)
    kept = [
        f"The converged {_step_range(n)} below and in every file of this folder"
        if n > 0
        else "No load step converged"
    ]
    if "limit_state_step" in f and f["last_converged"].get("gravity", 1.0) < 1.0:
        kept.append(
            f"; step {f['limit_state_step']} below and in every file of this folder is the "
            f"gravity step's {_kept_load(f)} (gravity factor "
            f"{f['last_converged'].get('gravity', 1.0):.6g}, not its target): the state at the "
            "limit-load estimate of the dead load, drawn in the figures"
        )
    elif "limit_state_step" in f:
        kept.append(
            f"; so is step {f['limit_state_step']}, the failed step's {_kept_load(f)} "
            f"(footing factor {f['last_converged']['footing']:.6g}, not its "
            "target): the state at the limit-load estimate, drawn in the figures"
        )
    else:
        kept.append("; the failed step is not")
    force = float(run.footing["force"])

    def footing_force(name, a, b):
        return f" (a footing force of {a * force:.6g} to {b * force:.6g} N/m)" * (name == "footing")

    return [
        "".join(line),
        "",
        "".join(kept) + ".",
        "",
        *limit_search_lines(f, footing_force, lambda n: f"{n} load factor"),
    ]


def report_markdown(run, points, output_time: float) -> str:
    """The text of ``report.md``; ``points`` as returned for the RVE panels."""
    timings = dict(run.timings)
    timings.setdefault("output", output_time)
    lines = [
        "# Slope stability benchmark: two-scale FE x DEM-RVE", "", *status_lines(run),
        *note_lines(run),
        "Zienkiewicz & Pande (1977) slope under dead load and an eccentric strip footing, "
        "as in §5 of the paper (Figs. 6-7, Table 2). Plane strain, per unit thickness "
        "(stresses in Pa, forces in N/m; docs/theory.md, Units).", "",
        citation_line(), "",
        "## Reading", "", *_reading_text(reading(run, points)), "",
        *_figure_sections(run, points), *_micro_section(run), *_run_sections(run, timings),
    ]  # fmt: skip
    return "\n".join(lines)


def run_json(run, points, output_time: float) -> str:
    """The text of ``run.json``: parameters, versions, timings, steps and the reading."""
    timings = dict(run.timings)
    timings.setdefault("output", output_time)
    obj = {
        "status": run.status,
        "failure": run.failure,
        **({} if run.stopped is None else {"stopped": run.stopped}),
        "parameters": _parameters(run),
        "scene": run.scene,
        "versions": run.versions,
        "provenance": run.provenance,
        "timings": timings,
        "reading": reading(run, points),
        "points_of_interest": points,
        "steps": [_step_row(run, st) for st in run.steps],
    }
    return json.dumps(json.loads(to_json(obj)), indent=2) + "\n"
