"""The speed/accuracy trade of frictional relaxed footings (docs/validation.md): the
load-settlement curves of a footing sweep's runs and their plateau force against cost.

Reads a finished (or partly finished) ``twoscale sweep`` folder of the footing scene
(``runs.csv`` from ``--merge``, ``runs/<key>/load_settlement.csv``) and, optionally,
single ``twoscale run footing`` folders (``LABEL=RUN_DIR``: their ``load_settlement.csv``
and ``run.json``; the cost is the run's ``timings.total``; its forces count only where the
run reached the settlement ``--settlement``).

Left: footing force against settlement, one line per run, colour per configuration
(every sweep axis but ``rve.seed``), with horizontal reference lines (``--prandtl
LABEL=P``, N/m).  Right: each run's force against its cost (small markers) and
each configuration's mean +- standard error over its RVEs against its median cost, for
two measures: the force at the last settlement (squares) and the plateau force, the mean
over the second half of the settlement (triangles).  ``OUT.md``: per configuration and
measure n, mean +- se, spread, error of the mean against the reference configuration
(``--reference``, default the last), median cost.  ``--at S``: a third measure, the
force at the settlement S (circles), over every run that reached it, FAILED ones too.

Usage::

    python benchmarks/footing_friction_trade.py SWEEP_DIR OUT.png [--prandtl LABEL=P ...]
        [--extra LABEL=RUN_DIR ...] [--settlement S] [--reference CONFIG] [--at S]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

import numpy as np

from coupler.atomic_files import save_figure, write_text
from workflows.sweep.scenes import plateau_force


def read_curve(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Settlement [m] and force [N/m] of a ``load_settlement.csv``."""
    rows = list(csv.DictReader(open(path)))
    return (np.array([float(r["settlement"]) for r in rows]),
            np.array([float(r["force"]) for r in rows]))  # fmt: skip


def _axis_label(axis: str, value: str) -> str:
    """``rve.size`` 70 -> "70 discs", ``loading.steps`` 3 -> "3 steps", else "key value"."""
    if axis == "rve.size":
        return f"{value} discs"
    if axis == "loading.steps":
        return f"{value} steps"
    return f"{axis.split('.')[-1]} {value}"


def sweep_runs(folder: Path) -> list[dict]:
    """The runs of a merged sweep folder: config label, key, curve, plateau, cost."""
    runs = []
    rows = list(csv.DictReader(open(folder / "runs.csv")))
    axes = [c for c in rows[0] if c not in ("key", "status", "solve_s", "task_s")]
    axes = [a for a in axes if "_" not in a or "." in a]
    for r in rows:
        config = ", ".join(_axis_label(a, r[a]) for a in axes if a != "rve.seed")
        s, f = read_curve(folder / "runs" / r["key"] / "load_settlement.csv")
        runs.append({"config": config, "key": r["key"], "settlement": s, "force": f,
                     "plateau": float(r["plateau_N_per_m"]), "final": float(r["force_N_per_m"]),
                     "reached": r["status"] == "completed",
                     "cost": float(r["solve_s"])})  # fmt: skip
    return runs


def extra_run(label: str, folder: Path, settlement: float) -> dict:
    """A single footing run folder as a run of configuration ``label``."""
    s, f = read_curve(folder / "load_settlement.csv")
    cost = float(json.loads((folder / "run.json").read_text())["timings"]["total"])
    reached = bool(len(s) > 1 and s[-1] >= settlement * (1 - 1e-9))
    nan = math.nan
    plateau = plateau_force(s, f) if reached else nan
    final = float(f[-1]) if reached else nan
    return {"config": label, "key": folder.name, "settlement": s, "force": f,
            "plateau": plateau, "final": final, "reached": reached, "cost": cost}  # fmt: skip


MEASURES = [("final", "force at the last settlement"), ("plateau", "mean over the second half")]


def add_force_at(runs: list[dict], at: float) -> None:
    """``run["at"]``: the force [N/m] at the settlement ``at`` [m] (linear between the
    converged points), for every run whose curve reached it, FAILED ones included."""
    for r in runs:
        s, f = r["settlement"], r["force"]
        r["at"] = float(np.interp(at, s, f)) if s.max() >= at * (1 - 1e-9) else math.nan


def _stats(x) -> tuple[int, float, float, float]:
    """n, mean, standard error, spread (std / |mean|) of the finite values of ``x``."""
    x = np.array([v for v in x if math.isfinite(v)])
    n = len(x)
    mean = float(x.mean()) if n else math.nan
    se = float(x.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    spread = float(x.std(ddof=1) / abs(mean)) if n > 1 else math.nan
    return n, mean, se, spread


def summary(runs: list[dict], reference: str | None) -> tuple[list[dict], str]:
    """Per configuration and measure: n, mean, se, spread, error of the mean against the
    reference configuration's mean; the median cost."""
    configs = list(dict.fromkeys(r["config"] for r in runs))
    rows = []
    for c in configs:
        members = [r for r in runs if r["config"] == c]
        row = {"config": c, "runs": len(members),
               "cost": float(np.median([r["cost"] for r in members]))}  # fmt: skip
        for m, _ in MEASURES:
            row[m] = _stats(r[m] for r in members if r["reached"] or m == "at")
        rows.append(row)
    ref = reference or configs[-1]
    r0 = next(r for r in rows if r["config"] == ref)
    lines = [
        f"Reference: {ref}. Force [MN/m]: mean +- se over the RVEs that reached the last "
        "settlement (n; the force at S: over those that reached S); spread: std / |mean|; "
        "error: (mean - reference mean) / |reference mean|.",
        "",
        "| configuration | runs (reached) | "
        + " | ".join(f"{label}: mean +- se | spread | error" for _, label in MEASURES)
        + " | median cost [s] |",
        "|---|---:|" + "---:|---:|---:|" * len(MEASURES) + "---:|",
    ]
    for r in rows:
        cells = []
        for m, _ in MEASURES:
            n, mean, se, spread = r[m]
            err = (mean - r0[m][1]) / abs(r0[m][1])
            cells.append(f"{mean / 1e6:.3f} +- {se / 1e6:.3f} | {100 * spread:.1f} % | "
                         f"{100 * err:+.1f} %")  # fmt: skip
        n = r["final"][0]
        lines.append(f"| {r['config']} | {r['runs']} ({n}) | " + " | ".join(cells)
                     + f" | {r['cost']:.0f} |")  # fmt: skip
    return rows, "\n".join(lines) + "\n"


def plot(path: Path, runs: list[dict], rows: list[dict], prandtl: list[tuple[str, float]]):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    configs = [r["config"] for r in rows]
    colour = {c: f"C{i}" for i, c in enumerate(configs)}
    fig, (left, right) = plt.subplots(1, 2, figsize=(11.5, 4.6))
    for r in runs:
        left.plot(r["settlement"], r["force"] / 1e6, "-o", ms=2.5, lw=0.9,
                  color=colour[r["config"]], alpha=0.8)  # fmt: skip
    for i, (label, value) in enumerate(prandtl):
        for ax in (left, right):
            ax.axhline(value / 1e6, color="0.4", ls=("--", ":", "-.")[i % 3], lw=0.9,
                       label=label if ax is left else None)  # fmt: skip
    for c in configs:
        left.plot([], [], "-", color=colour[c], label=c)
    left.set_xlabel("settlement [m]")
    left.set_ylabel("footing force [MN/m]")
    left.set_title("load-settlement, one line per run (RVE)")
    markers = {"final": "s", "plateau": "^", "at": "o"}
    for r in runs:
        if not r["reached"]:
            left.plot(r["settlement"][-1], r["force"][-1] / 1e6, "x", ms=9, mew=2,
                      color=colour[r["config"]])  # fmt: skip
    if any(not r["reached"] for r in runs):
        left.plot([], [], "x", color="k", label="FAILED: its last converged step")
    left.legend(fontsize=7, loc="upper left")
    for r in runs:
        for m, _ in MEASURES:
            if not (r["reached"] or m == "at"):
                continue
            right.plot(r["cost"], r[m] / 1e6, markers[m], ms=4, mfc="none",
                       mec=colour[r["config"]], alpha=0.7)  # fmt: skip
    for r in rows:
        for m, label in MEASURES:
            n, mean, se, _ = r[m]
            if n:
                rves = f"{n} RVE" + ("s" if n > 1 else "")
                right.errorbar(r["cost"], mean / 1e6, yerr=se / 1e6 if n > 1 else 0,
                               fmt=markers[m], ms=9, color=colour[r["config"]], capsize=4,
                               mec="k", label=f"{r['config']}, {label} ({rves})")  # fmt: skip
    right.set_xscale("log")
    right.set_xlabel("cost per run [s] (wall, shared 2-core machine)")
    right.set_ylabel("footing force [MN/m]")
    right.set_title("mean +- se over the RVEs (large), each run (small)")
    right.legend(fontsize=6.5, loc="best")
    fig.tight_layout()
    save_figure(fig, path, dpi=130)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("sweep", type=Path)
    p.add_argument("png", type=Path)
    p.add_argument("--prandtl", action="append", default=[], metavar="LABEL=P")
    p.add_argument("--extra", action="append", default=[], metavar="LABEL=RUN_DIR")
    p.add_argument("--settlement", type=float, default=0.15, help="m, of the extra runs")
    p.add_argument("--reference", default=None, help="the reference configuration's label")
    p.add_argument("--at", type=float, default=None,
                   help="m: also the force at this settlement (FAILED runs too)")  # fmt: skip
    a = p.parse_args(argv)
    runs = sweep_runs(a.sweep)
    for item in a.extra:
        label, folder = item.rsplit("=", 1)
        runs.append(extra_run(label, Path(folder), a.settlement))
    if a.at is not None:
        add_force_at(runs, a.at)
        MEASURES.insert(0, ("at", f"force at {a.at:g} m"))
    prandtl = [(lab, float(v)) for lab, v in (x.rsplit("=", 1) for x in a.prandtl)]
    rows, md = summary(runs, a.reference)
    plot(a.png, runs, rows, prandtl)
    write_text(a.png.with_suffix(".md"), md)
    print(md, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
