"""The micro stability battery of docs/extremes.md (issue 9), as a markdown table.

    python benchmarks/extremes_table.py [--large 4] [--engines native,lammps] [--only LABEL]
    python benchmarks/extremes_table.py --kinematics relaxed [--large 0] [--only lattice]
    python benchmarks/extremes_table.py --friction [--large 0] [--engines native] [--only LABEL]

Cases and checks: :mod:`coupler.validation.extremes`.  The base RVE is the
70-disc example RVE; ``--large k`` adds the default 700-disc RVE tiled k x k
(k = 4: 11 200 discs; 0 to skip); a last row is the default RVE under shear 50.
``--kinematics relaxed``: the native relaxed RVE (coupler/validation/extremes_relaxed.py)
on the same cases; its last row is the default RVE under shear 0.1 x 0.95 I.  A tangent
check across a kink of E reads "not differentiable: ...".  With ``lammps`` in
``--engines`` (the default) each row is also relaxed by the LAMMPS relaxed engine from
the native row's start, and compared with it (coupler/validation/extremes_relaxed_lammps.py).
``--friction``: the native frictional relaxed engine and the two-disc contact law
(coupler/validation/extremes_friction.py); rows of the default RVE unless ``--large 0``;
with ``lammps`` in ``--engines`` each converged row is cross-checked in LAMMPS at its state.
"""

from __future__ import annotations

import argparse

import numpy as np

from coupler.rve import default_rve_path, example_rve_path, load_rve
from coupler.validation.extremes import Case, micro_cases, run_case, shear, tiled


def _cell(row, agreement) -> list[str]:
    if row is None:
        return ["–"] * 4
    if row.refusal:
        return [f"refused: {row.refusal}", "", "", ""]
    ok = "yes" if row.finite else "**no**"
    return [
        f"{row.contacts} ({ok}, {1e3 * row.seconds:.0f} ms)",
        f"{row.objectivity:.1e}",
        f"{row.tangent_fd:.1e}",
        "" if agreement is None else f"{agreement:.1e}",
    ]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--large", type=int, default=4, help="tile the default RVE k x k (0: skip)")
    p.add_argument("--engines", default="native,lammps")
    p.add_argument("--kinematics", choices=("affine", "relaxed"), default="affine")
    p.add_argument("--only", default="", help="only the cases whose label contains this")
    p.add_argument("--friction", action="store_true", help="the frictional battery")
    args = p.parse_args(argv)
    if args.friction:
        return friction_table(args.large > 0, args.only, "lammps" in args.engines.split(","))
    if args.kinematics == "relaxed":
        return relaxed_table(args.large, args.only, "lammps" in args.engines.split(","))
    engines = tuple(args.engines.split(","))
    default = load_rve(default_rve_path())
    large = tiled(default, args.large) if args.large else None
    cases = micro_cases(load_rve(example_rve_path()), large)
    cases.append(Case("default RVE (700 discs), shear gamma = 50", default, shear(50.0)))
    cases = [c for c in cases if args.only in c.label]
    head = (
        "| case | native: contacts (finite, time) | objectivity | A vs FD "
        "| LAMMPS: contacts (finite, time) | objectivity | A vs FD | engines beyond bound |"
    )
    print(head)
    print("|---" * 8 + "|")
    for case in cases:
        r = run_case(case, engines)
        n = _cell(r.native, None)[:3]
        lmp = _cell(r.lammps, r.agreement)
        print("| " + " | ".join([case.label, *n, *lmp]) + " |", flush=True)
    return 0


def _relaxed_cells(r) -> list[str]:
    t = f"{r.seconds:.1f}"
    if r.refusal:
        return [f"failed: {r.refusal}", "", "", "", "", "", "", t]
    ok = "yes" if r.finite else "**no**"
    return [
        r.path,
        f"{r.contacts} ({r.rattlers}; {ok})",
        f"{r.iterations} + {r.fire_steps}",
        f"{r.residual:.0e}",
        f"{r.objectivity:.1e}",
        r.tangent_note or f"{r.tangent_fd:.1e}",
        r.branch_note or f"{r.tangent_fd_branch:.1e}",
        f"{r.energy_ratio:.3g}",
        t,
    ]


def relaxed_table(large_k: int, only: str = "", lammps: bool = True) -> int:
    """The relaxed rows (module docstring)."""
    from coupler.validation import extremes_relaxed_lammps as XL
    from coupler.validation.extremes_relaxed import RelaxedBattery

    default = load_rve(default_rve_path())
    large = tiled(default, large_k) if large_k else None
    cases = micro_cases(load_rve(example_rve_path()), large)
    F = shear(0.1) @ (0.95 * np.eye(2))
    cases.append(Case("default RVE (700 discs), shear 0.1 x 0.95 I", default, F))
    cases = [c for c in cases if only in c.label]
    print(
        "| case | path | contacts (rattlers; finite) | Newton its + FIRE steps | residual "
        "| objectivity | A vs FD | A vs FD (branch) | W_rel / E(F, w_s) | s "
        "| LAMMPS at F: its + FIRE, residual | LAMMPS vs native (same start) "
        "| LAMMPS objectivity | LAMMPS s |"
    )
    print("|---" * 14 + "|")
    battery = RelaxedBattery(lammps=lammps, isolated=True)
    try:
        for case in cases:
            row = battery(case)
            cells = _relaxed_cells(row)
            if len(cells) == 8:  # a failure spans the result columns
                cells = [cells[0], "", "", "", "", "", "", "", cells[-1]]
            lmp = XL.lammps_cells(row.lammps) if lammps else ["not run (--engines)", "", "", ""]
            print("| " + " | ".join([case.label, *cells, *lmp]) + " |", flush=True)
    finally:
        battery.close()
    return 0


def _friction_cells(r) -> list[str]:
    """The cells of a frictional row after its label (a refusal or failure spans them)."""
    t = f"{r.seconds:.1f}"
    if r.refusal:
        return [f"{r.outcome}: {r.refusal}", "", "", "", "", "", "", t]
    if r.kind == "path":
        outcome, its, res, fd = f"path: {r.contacts} touching, {r.sliding} sliding", "–", "–", "–"
    else:
        ok = "yes" if r.finite else "**no**"
        outcome = f"{r.contacts} ({r.sliding}; {r.rattlers}; {ok})"
        its, res = f"{r.iterations} + {r.fire_steps}", f"{r.residual:.0e}"
        fd = f"{r.tangent_fd:.1e}"
        if r.set_changes:
            fd += f" (set changes at {r.set_changes} of 8)"
    obj = f"{r.objectivity:.1e}"
    if r.kind != "path":
        obj = f"P {obj}, A {r.objectivity_tangent:.1e}"
        obj += " (stick/slip set differs)" if r.turned_set_differs else ""
    return [outcome, its, res, obj, fd, r.lammps or "–", r.notes, t]


def friction_table(default_rows: bool = True, only: str = "", lammps: bool = True) -> int:
    """The frictional rows (module docstring)."""
    from coupler.validation.extremes_friction import friction_cases, run

    default = load_rve(default_rve_path()) if default_rows else None
    cases = [c for c in friction_cases(load_rve(example_rve_path()), default) if only in c.label]
    print(
        "| case | contacts (sliding; rattlers; finite) | Newton its + FIRE steps | residual "
        "| objectivity | A vs FD | LAMMPS at the native state | notes | s |"
    )
    print("|---" * 9 + "|")
    for case in cases:
        cells = [case.label, *_friction_cells(run(case, lammps))]
        cells = [c.replace("|", "\\|") for c in cells]  # a "|" in a cell, escaped
        print("| " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
