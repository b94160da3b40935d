"""Newton history tables of a slope run: ``newton.csv``, ``newton.md`` and
``table2.md`` in the layout of the paper's Table 2.

Step numbering (the one used in every output, docs/theory.md §6): load step
k = ``StepData.index``, 0 = the dead-load (gravity) step, k = 1..20 the footing
steps at load factor k/20.  The paper counts the dead load as its step 1, so
its step s is our step s - 1: its Table 2 columns 2, 6, 10, 15, 18 are our
steps 1, 5, 9, 14, 17, and the tables label them so, with the paper's number
in a row of its own.
"""

from __future__ import annotations

import csv
import io

import numpy as np

PAPER_TABLE2_STEPS = (2, 6, 10, 15, 18)

# The paper's Table 2 (relative energy norm per iteration), for comparison only.
PAPER_TABLE2 = {
    2: (1.000e00, 1.318e-02, 1.947e-04, 1.492e-07, 5.846e-13, 3.057e-26),
    6: (1.000e00, 3.341e-04, 2.308e-08, 7.110e-16, 3.441e-26),
    10: (1.000e00, 3.940e-04, 1.503e-08, 7.415e-16, 5.014e-26),
    15: (1.000e00, 1.322e-03, 1.999e-07, 6.114e-14, 4.023e-26),
    18: (1.000e00, 4.817e-03, 3.816e-06, 7.276e-12, 5.932e-24),
}


def sci(value: float) -> str:
    """Scientific notation as in the paper's tables, e.g. ``1.318E-02``."""
    return f"{value:.3E}"


def paper_step_to_index(paper_step: int) -> int:
    """StepData.index of the paper's load step ``paper_step`` (see module docstring)."""
    return paper_step - 1


def index_to_paper_step(index: int) -> int:
    """The paper's number of our load step ``index`` (inverse of :func:`paper_step_to_index`)."""
    return index + 1


def table2_steps(run) -> dict:
    """``{"step k": StepData}`` (our numbering) for the Table 2 steps present in the run."""
    by_index = {st.index: st for st in run.steps if not st.limit_state}
    out = {}
    for s in PAPER_TABLE2_STEPS:
        st = by_index.get(paper_step_to_index(s))
        if st is not None:
            out[f"step {st.index}"] = st
    return out


def paper_energy_norm(label: str):
    """The paper's Table 2 column of our step ``label`` ("step k"), or None."""
    return PAPER_TABLE2.get(index_to_paper_step(int(label.split()[-1])))


def _wide_table(columns: dict, header0: str = "iter") -> list[str]:
    """Markdown table: iteration rows, one column per ``{name: e_k sequence}``."""
    n = max((len(e) for e in columns.values()), default=0)
    lines = ["| " + " | ".join([header0, *columns]) + " |", "|" + "---:|" * (len(columns) + 1)]
    for k in range(n):
        cells = [sci(e[k]) if k < len(e) else "" for e in columns.values()]
        lines.append("| " + " | ".join([str(k + 1), *cells]) + " |")
    return lines


def table2_markdown(run) -> str:
    """``table2.md``: the relative energy norm of steps 2, 6, 10, 15, 18 (paper's Table 2)."""
    cols = table2_steps(run)
    missing = [s - 1 for s in PAPER_TABLE2_STEPS if f"step {s - 1}" not in cols]
    lines = [
        "# Table 2: convergence behaviour of the relative energy norm",
        "",
        "e_k = |du_k . R_k| / |du_1 . R_1| per Newton iteration k (docs/theory.md (23)). "
        "Steps are numbered as in every output of the run: step 0 is the dead load, steps "
        "1-20 the footing steps (load factor k/20). The paper counts the dead load as its "
        "step 1, so its Table 2 steps 2, 6, 10, 15, 18 are our steps 1, 5, 9, 14, 17.",
        "",
    ]
    lines += _wide_table({name: st.energy_norm for name, st in cols.items()})
    lines += [
        "",
        "| | " + " | ".join(cols) + " |",
        "|---|" + "---:|" * len(cols),
        "| paper's step | "
        + " | ".join(str(index_to_paper_step(st.index)) for st in cols.values())
        + " |",
        "| load factor | " + " | ".join(f"{st.load_factor:.3g}" for st in cols.values()) + " |",
        "| step cuts | " + " | ".join(str(st.cuts) for st in cols.values()) + " |",
    ]
    if missing:
        lines += ["", "Not in this run: " + ", ".join(f"step {s}" for s in missing) + "."]
    lines += ["", "The paper's Table 2, for comparison (labelled with our step numbers):", ""]
    lines += _wide_table({f"step {paper_step_to_index(s)}": e for s, e in PAPER_TABLE2.items()})
    return "\n".join(lines) + "\n"


def newton_csv(run) -> str:
    """``newton.csv``: one row per (step, iteration)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    branches = any(branch_changes(st) is not None for st in run.steps)
    w.writerow(
        ["step", "load_factor", "iteration", "energy_norm", "cuts"]
        + (["branch_changes"] if branches else [])
    )
    for st in run.steps:
        changes = branch_changes(st)
        for k, e in enumerate(st.energy_norm, start=1):
            row = [st.index, repr(float(st.load_factor)), k, repr(float(e)), st.cuts]
            if branches:
                row.append("" if changes is None else changes[k - 1])
            w.writerow(row)
    return buf.getvalue()


def branch_changes(step) -> list | None:
    """Per macro iteration of a step, the Gauss points whose micro branch (contact set,
    stick/slip set) changed from the previous iterate; None where not recorded (affine)."""
    changes = (step.micro or {}).get("branch_changes")
    return None if changes is None or len(changes) != len(step.energy_norm) else changes


def within_branch_order(step, round_off: float | None = None) -> tuple:
    """``(order, clean)``: the observed order of the step's tail (:func:`convergence_order`)
    and whether no Gauss point changed its branch in the iterations it is read from
    (the last three above round-off; quadratic convergence holds within a branch)."""
    round_off = ROUND_OFF if round_off is None else round_off
    order = convergence_order(step.energy_norm, round_off)
    changes = branch_changes(step)
    if changes is None:
        return order, True
    e = np.asarray(step.energy_norm, float)
    tail = np.flatnonzero(e > round_off)[-3:]
    return order, not any(changes[k] for k in tail[1:])


def newton_summary_rows(run) -> list[str]:
    """Markdown rows: step, load factor, iterations, last e_k, the tail's order, cuts, wall
    time; relaxed runs add the Gauss points that changed their micro branch (contact set,
    stick/slip set) per iteration, and mark an order read over such a change."""
    branches = any(branch_changes(st) is not None for st in run.steps)
    head = "| step | load factor | iterations | last e_k | order | cuts | wall time [s] |"
    rule = "|---:|---:|---:|---:|---:|---:|---:|"
    if branches:
        head += " branch changes per iteration |"
        rule += "---|"
    lines = [head, rule]
    for st in run.steps:
        last = sci(st.energy_norm[-1]) if len(st.energy_norm) else "-"
        order, clean = within_branch_order(st)
        p = "-" if order is None else f"{order:.2f}" + ("" if clean else " (branch changed)")
        row = (
            f"| {st.index} | {st.load_factor:.3g} | {len(st.energy_norm)} | {last} | {p} | "
            f"{st.cuts} | {st.wall_time:.2f} |"
        )
        if branches:
            changes = branch_changes(st)
            row += " " + ("-" if changes is None else " ".join(map(str, changes))) + " |"
        lines.append(row)
    return lines


def newton_markdown(run, *, per_table: int = 7) -> str:
    """``newton.md``: a summary per step, then e_k of every step (7 steps per table)."""
    lines = [
        "# Newton history of every load step",
        "",
        "Step 0 is the dead-load (gravity) step; steps 1.. apply the footing force.",
        "",
    ]
    lines += newton_summary_rows(run)
    steps = list(run.steps)
    for a in range(0, len(steps), per_table):
        chunk = {f"step {st.index}": st for st in steps[a : a + per_table]}
        lines += [
            "",
            f"Relative energy norm e_k, steps {steps[a].index}-"
            f"{steps[min(a + per_table, len(steps)) - 1].index}:",
            "",
        ]
        lines += _wide_table({name: st.energy_norm for name, st in chunk.items()})
    return "\n".join(lines) + "\n"


#: e_k at or below this is at round-off (the solver's default tolerance; the paper's
#: and our last iterations end near 1e-26 .. 1e-28, where e no longer measures the order)
ROUND_OFF = 1e-20


def convergence_order(energy_norm, round_off: float = ROUND_OFF) -> float | None:
    """Observed order p from the last three e_k above round-off:
    log(e_k+1/e_k) / log(e_k/e_k-1) (docs/theory.md (23)).

    About 2 for quadratic convergence.  Iterations with ``e_k <= round_off``
    are left out: there e_k is round-off, and an order from it means nothing.
    None with fewer than three values left.
    """
    e = np.asarray(energy_norm, float)
    e = e[e > round_off]
    if len(e) < 3:
        return None
    a, b, c = np.log(e[-3:])
    return float((c - b) / (b - a)) if b != a else None
