"""Load-settlement curves and convergence tables of relaxed footing runs (docs/relaxed.md,
"Through rearrangements").

Reads the ``results.h5`` of finished (or FAILED, or STOPPED by a wall limit or a signal:
workflows/run/stop.py) ``twoscale run footing`` or slope folders and
writes a figure of footing force against settlement, one curve per folder, and a
Markdown table per run: per load step the settlement, the force, the Newton iterations
of the converged (sub-)increment, cuts, whether the step was retried following its
iterates (``solver.rearrangements = "commit"``) and its forced commits, the Gauss points
that jumped, and whether the last iterations were quadratic.

Quadratic: e_k <= 100 e_{k-1}^2 for every iteration with e_{k-1} < 1e-2 except the last
(which stops at the round-off of R), over at least two such iterations ("yes"); "no"
otherwise ("-": too few iterations to tell).  "Within a branch": the same test over the
iterations whose iterate kept every Gauss point's branch (contact set) of the one before
(``branch_changes`` 0): where Newton is quadratic once no contact opens or closes.

A run still going (or stopped) has no ``results.h5`` yet: ``LABEL=FILE.log`` reads its
progress lines instead (the curve, and per step iterations, cuts, followed and forced
commits; no e_k or jump counts).  ``LABEL=FILE.csv`` draws a reference curve (columns
settlement [m], force [N/m], one header line; e.g. benchmarks/footing_continuum_fit.py's
continuum footings) as a line without markers and no table.

Usage::

    python benchmarks/footing_rearrangements.py --out DIR LABEL=RUN_DIR [LABEL=RUN_DIR ...]
        [--prandtl LABEL=P ...]   # horizontal lines at forces P [N/m], e.g. p0 (N_q - 1) B
        [--zoom F]                 # a second panel up to the force F [N/m]
        [--plateau S]              # summary of each curve from the settlement S [m] on

The plateau summary (``--plateau S``; ``summary.md``): per curve, over the points with
settlement >= S, the mean, smallest and largest force [N/m] and the least-squares slope
[N/m per m of settlement] with the rise it implies over that range, relative to the mean
(a saw-tooth about a flat mean reads a small rise, a locked mesh a large one).
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np

from coupler.atomic_files import write_text
from workflows.output.results import read_results
from workflows.scenes.footing.problem import BODY


def quadratic(e, changes=None) -> str:
    """The verdict "yes", "no" or "-" for an e_k history (module docstring); with
    ``changes`` (per iteration, the Gauss points whose branch changed) only over the
    iterations without."""
    tail = [k for k in range(1, len(e) - 1) if e[k - 1] < 1e-2]
    if changes is not None:
        tail = [k for k in tail if k < len(changes) and changes[k] == 0]
    if len(tail) < 2:
        return "-"
    return "yes" if all(e[k] <= 100.0 * e[k - 1] ** 2 for k in tail) else "no"


def curve(run) -> tuple[np.ndarray, np.ndarray]:
    """Settlement [m] and footing force [N/m] (both positive downwards) from the reference
    state through every converged step (a limit state included)."""
    s = [0.0] + [-st.bodies[BODY][1] for st in run.steps]
    f = [0.0] + [-st.body_loads[BODY][1] for st in run.steps]
    return np.array(s), np.array(f)


def plateau(s: np.ndarray, f: np.ndarray, start: float) -> dict:
    """Mean, min, max [N/m], slope [N/m per m] and relative rise of f over s >= start."""
    m = s >= start - 1e-12
    slope = float(np.polyfit(s[m], f[m], 1)[0]) if m.sum() >= 2 else float("nan")
    mean = float(f[m].mean())
    rise = slope * float(s[m].max() - s[m].min()) / mean
    return {"n": int(m.sum()), "mean": mean, "min": float(f[m].min()), "max": float(f[m].max()),
            "slope": slope, "rise": rise}  # fmt: skip


def table(run) -> str:
    """The Markdown table of a run (module docstring)."""
    lines = [
        "| step | settlement [m] | force [N/m] | iterations | cuts | followed | forced "
        "commits | jumped GPs | e_k, last four | branch changes, last four | quadratic "
        "| within a branch |",
        "|---:|---:|---:|---:|---:|:---:|---:|---:|---|---|:---:|:---:|",
    ]
    for st in run.steps:
        micro = st.micro or {}
        changes = micro.get("branch_changes")
        e4 = " ".join(f"{e:.0e}" for e in st.energy_norm[-4:])
        c4 = " ".join(str(c) for c in (changes or [])[-4:])
        lines.append(
            f"| {st.index}{' (limit)' if st.limit_state else ''} | {-st.bodies[BODY][1]:.4f} "
            f"| {-st.body_loads[BODY][1]:.4g} | {len(st.energy_norm)} | {st.cuts} "
            f"| {'yes' if micro.get('followed') else ''} | {len(micro.get('commits', []))} "
            f"| {micro.get('jumped', '')} | {e4} | {c4} | {quadratic(st.energy_norm)} "
            f"| {quadratic(st.energy_norm, changes) if changes else '-'} |"
        )
    return "\n".join(lines) + "\n"


_LINE = re.compile(
    r"^step +(\d+)/\d+ .* it +(\d+) .* cuts (\d+) +(followed, forced commits (\d+))?"
    r".*footing u=\(([-+.\d]+), ([-+.\d]+)\) m .* Q_y=([-+.\de]+) N/m"
)


def log_curve(path: Path) -> tuple[np.ndarray, np.ndarray, str]:
    """Settlement [m], force [N/m] and a Markdown table from a run's progress lines."""
    s, f = [0.0], [0.0]
    lines = [
        "| step | settlement [m] | force [N/m] | iterations | cuts | followed | forced commits |",
        "|---:|---:|---:|---:|---:|:---:|---:|",
    ]
    for line in Path(path).read_text().splitlines():
        m = _LINE.match(line)
        if m is None:
            continue
        k, it, cuts, followed, commits, _, uy, qy = m.groups()
        s.append(-float(uy))
        f.append(-float(qy))
        lines.append(
            f"| {k} | {-float(uy):.3f} | {-float(qy):.4g} | {it} | {cuts} "
            f"| {'yes' if followed else ''} | {commits or 0} |"
        )
    return np.array(s), np.array(f), "\n".join(lines) + "\n"


def _summary_row(label: str, s, f, start) -> str | None:
    if start is None or not np.any(s >= start - 1e-12):
        return None
    p = plateau(np.asarray(s), np.asarray(f), start)
    return (f"| {label} | {p['n']} | {p['mean']:.4g} | {p['min']:.4g} | {p['max']:.4g} "
            f"| {p['slope']:.3g} | {p['rise']:.3f} |")  # fmt: skip


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="LABEL=RUN_DIR")
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--prandtl", action="append", default=[], help="LABEL=force [N/m]")
    ap.add_argument("--zoom", type=float, default=None, help="second panel's top [N/m]")
    ap.add_argument("--title", default="relaxed footing, example RVE")
    ap.add_argument("--plateau", type=float, default=None, help="summary from S [m] on")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    args.out.mkdir(parents=True, exist_ok=True)
    panels = 1 if args.zoom is None else 2
    fig, axes = plt.subplots(1, panels, figsize=(6.0 * panels + 1.0, 4.8), squeeze=False)
    axes = axes[0]
    text = []
    summary = [
        "| curve | points | mean [N/m] | min | max | slope [N/m per m] | rise / mean |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for item in args.runs:
        label, _, folder = item.partition("=")
        if folder.endswith(".csv"):
            s, f = np.loadtxt(folder, delimiter=",", skiprows=1, unpack=True)
            for ax in axes:
                ax.plot(s, f / 1e3, ls="--", lw=1.2, label=f"{label} (to {s[-1]:.3f} m)")
            summary.append(_summary_row(label, s, f, args.plateau))
            continue
        if folder.endswith(".log"):
            s, f, rows = log_curve(Path(folder))
            status = "progress lines"
        else:
            run = read_results(Path(folder) / "results.h5")
            (s, f), rows = curve(run), table(run)
            status = "FAILED" if run.failure else "STOPPED" if run.stopped else "done"
        for ax in axes:
            ax.plot(s, f / 1e3, marker="o", ms=3, label=f"{label} ({status}, to {s[-1]:.3f} m)")
        text += [f"## {label} ({folder}, {status})", "", rows]
        summary.append(_summary_row(label, s, f, args.plateau))
    for item, ls in zip(args.prandtl, ("--", ":", "-."), strict=False):
        label, _, value = item.rpartition("=")
        for ax in axes:
            ax.axhline(float(value) / 1e3, color="k", ls=ls, lw=1, label=label)
    for k, ax in enumerate(axes):
        ax.set_xlabel("settlement of the footing [m]")
        ax.set_ylabel("footing force [kN/m]")
        ax.grid(alpha=0.3)
        ax.set_title(args.title if k == 0 else f"the same, up to {args.zoom / 1e3:g} kN/m")
        if k == 1:
            ax.set_ylim(-0.1 * args.zoom / 1e3, args.zoom / 1e3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.out / "load_settlement.png", dpi=120)
    write_text(args.out / "tables.md", "\n".join(text))
    if args.plateau is not None:
        summary = [f"From a settlement of {args.plateau} m on:", ""] + summary
        summary = [row for row in summary if row is not None]
        write_text(args.out / "summary.md", "\n".join(summary) + "\n")
        print("\n".join(summary))
    print(f"wrote {args.out / 'load_settlement.png'} and {args.out / 'tables.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
