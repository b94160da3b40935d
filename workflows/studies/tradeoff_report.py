"""Tables and the figure of the speed/accuracy trade (:mod:`workflows.studies.tradeoff`)."""

from __future__ import annotations

import csv
import os
import sys
import time
from pathlib import Path

import numpy as np

from coupler import atomic_files as atomic
from coupler.atomic_files import atomic_write, write_json
from coupler.provenance import provenance
from coupler.units import create_dataset
from workflows.studies.tasks import (
    Task,
    read_result_h5,
    result_path,
    split_finished,
)
from workflows.studies.tradeoff_cases import FD_HEADLINE, FD_STEPS, QUANTITIES

TIMINGS = (
    "generation_s",
    "native_stress_s",
    "native_tangent_s",
    "native_fd_tangent_s",
    "native_batch_stress_s",
    "native_batch_tangent_s",
    "lammps_setup_s",
    "lammps_stress_s",
    "lammps_tangent_s",
    "lammps_fd_tangent_s",
    "lammps_batch_stress_s",
    "lammps_batch_tangent_s",
    "native_batch_fd_tangent_s",
    "lammps_batch_fd_tangent_s",
)
LABELS = {
    "s11": "σ11",
    "s22": "σ22",
    "s12_shear": "σ12 (shear)",
    "A1111": "A1111",
    "A2222": "A2222",
    "A1122": "A1122",
    "A1212": "A1212",
}


def spread(values: np.ndarray) -> float:
    """Sample standard deviation (ddof=1) over |mean|; NaN with fewer than two values."""
    values = np.asarray(values, dtype=float)
    if len(values) < 2:
        return float("nan")
    return float(values.std(ddof=1) / abs(values.mean()))


def standard_error(values: np.ndarray) -> float:
    """Standard error of the mean, sample std (ddof=1) / sqrt(n); NaN below two values."""
    values = np.asarray(values, dtype=float)
    if len(values) < 2:
        return float("nan")
    return float(values.std(ddof=1) / np.sqrt(len(values)))


#: a bias counts as measured when it exceeds this many standard errors (about 95 %)
RESOLVED_SE = 2.0


def relative_bias(mean: float, se: float, mean_ref: float, se_ref: float) -> tuple[float, float]:
    """``mean / mean_ref - 1`` and its standard error (independent sets, first order)."""
    ratio = mean / mean_ref
    return ratio - 1.0, float(abs(ratio) * np.hypot(se / mean, se_ref / mean_ref))


def bias_rows(rows: list[dict]) -> list[dict]:
    """Per size below the largest: each quantity's bias of the mean against the largest
    size, its standard error, and whether it can be told from zero (> 2 SE)."""
    ref = rows[-1]
    out = []
    for r in rows[:-1]:
        row = {"size": r["size"], "rves": r["rves"], "reference": ref["size"]}
        for q in QUANTITIES:
            b, se = relative_bias(r[f"mean_{q}"], r[f"se_{q}"], ref[f"mean_{q}"], ref[f"se_{q}"])
            row[q] = {"bias": b, "se": se, "resolved": bool(abs(b) > RESOLVED_SE * se)}
        out.append(row)
    return out


def bias_table(rows: list[dict]) -> str:
    """Bias of the mean vs the largest size, ± one standard error, in %; ``(0)`` marks a
    bias that cannot be told from zero (|bias| <= 2 SE)."""
    if len(rows) < 2:
        return ""
    head = ["N", "RVEs"] + [f"{LABELS[q]} [%]" for q in QUANTITIES] + ["resolved"]
    body = []
    for b in bias_rows(rows):
        cells = []
        for q in QUANTITIES:
            v = b[q]
            text = f"{100 * v['bias']:+.1f} ± {100 * v['se']:.1f}"
            cells.append(text if v["resolved"] else f"{text} (0)")
        n_res = sum(b[q]["resolved"] for q in QUANTITIES)
        body.append([str(b["size"]), str(b["rves"]), *cells, f"{n_res} of {len(QUANTITIES)}"])
    return _table(head, body)


def size_rows(out_dir, finished: list[Task]) -> list[dict]:
    """One row per RVE size: spreads, means, median timings, FD accuracy."""
    by_size: dict = {}
    for t in finished:
        by_size.setdefault(t.params["size"], []).append(read_result_h5(result_path(out_dir, t)))
    rows = []
    h_index = FD_STEPS.index(FD_HEADLINE)
    for n in sorted(by_size):
        rs = by_size[n]
        row = {
            "size": n,
            "rves": len(rs),
            "generator": rs[0].attrs["generator"],
            "contacts": float(np.mean([r.attrs["contacts"] for r in rs])),
        }
        for q in QUANTITIES:
            vals = np.array([r.attrs[q] for r in rs])
            row[f"mean_{q}"] = float(vals.mean())
            row[f"se_{q}"] = standard_error(vals)
            row[f"spread_{q}"] = spread(vals)
        # one steadier number per size: 5 RVEs give each spread only to about +-35 %
        row["spread_rms"] = float(np.sqrt(np.mean([row[f"spread_{q}"] ** 2 for q in QUANTITIES])))
        for key in TIMINGS:
            if key in rs[0].attrs:
                row[key] = float(np.median([r.attrs[key] for r in rs]))
        fd = np.array([r.arrays["fd_rel_error"] for r in rs])
        row["fd_error_median"] = float(np.median(fd[:, h_index]))
        row["fd_error_max"] = float(fd[:, h_index].max())
        row["fd_error_best_h"] = float(FD_STEPS[int(np.argmin(np.median(fd, axis=0)))])
        if "lammps_vs_native_tangent" in rs[0].attrs:
            row["lammps_vs_native_tangent"] = float(
                max(r.attrs["lammps_vs_native_tangent"] for r in rs)
            )
        rows.append(row)
    return rows


def write_csv(path, rows: list[dict]) -> Path:
    keys = list(dict.fromkeys(k for r in rows for k in r))

    def write(tmp):
        with open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=keys)
            w.writeheader()
            for r in rows:
                w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})

    return atomic_write(path, write)


def _ms(row, key):
    return f"{1e3 * row[key]:.3g}" if key in row else "–"


def _ratio(row, num, den):
    return f"{row[num] / row[den]:.2g}" if num in row and den in row else "–"


def _table(head: list[str], body: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(cells) + " |" for cells in body]
    return "\n".join(lines) + "\n"


def cost_table(rows: list[dict]) -> str:
    """Cost per RVE size: generation, one Gauss point (P + A), FD vs analytic tangent."""
    head = [
        "N",
        "RVEs",
        "contacts",
        "generate [s]",
        "native P+A, 1 GP [ms]",
        "native P+A per GP, batch 64 [ms]",
        "LAMMPS P+A, 1 GP [ms]",
        "LAMMPS P+A per GP, batch 64 [ms]",
        "FD/analytic time: native 1 GP",
        "native batch",
        "LAMMPS 1 GP",
        f"FD error (h={FD_HEADLINE:g}) median / max",
    ]
    body = [
        [
            str(r["size"]),
            str(r["rves"]),
            f"{r['contacts']:.0f}",
            f"{r['generation_s']:.3g}",
            _ms(r, "native_tangent_s"),
            _ms(r, "native_batch_tangent_s"),
            _ms(r, "lammps_tangent_s"),
            _ms(r, "lammps_batch_tangent_s"),
            _ratio(r, "native_fd_tangent_s", "native_tangent_s"),
            _ratio(r, "native_batch_fd_tangent_s", "native_batch_tangent_s"),
            _ratio(r, "lammps_fd_tangent_s", "lammps_tangent_s"),
            f"{r['fd_error_median']:.1e} / {r['fd_error_max']:.1e}",
        ]
        for r in rows
    ]
    return _table(head, body)


def spread_table(rows: list[dict]) -> str:
    """Spread (std/|mean|, %) of the stress and the moduli per RVE size, and their means."""
    head = ["N", "RVEs"] + [f"{LABELS[q]} [%]" for q in QUANTITIES] + ["RMS of the 7 [%]"]
    body = [
        [str(r["size"]), str(r["rves"])]
        + [f"{100 * r[f'spread_{q}']:.2g}" for q in QUANTITIES]
        + [f"{100 * r['spread_rms']:.2g}"]
        for r in rows
    ]
    means = (
        [
            ["mean, largest N", str(rows[-1]["rves"])]
            + [f"{rows[-1][f'mean_{q}'] / 1e6:.4g} MPa" for q in QUANTITIES]
            + [""]
        ]
        if rows
        else []
    )
    return _table(head, body + means)


def markdown_table(rows: list[dict]) -> str:
    """The spread, bias and cost tables, as Markdown."""
    bias = bias_table(rows)
    if bias:
        bias = (
            f"\nBias of the mean against N = {rows[-1]['size']}, mean_N / mean_ref - 1, ± one "
            "standard error (SE of each mean: sample std / sqrt(RVEs)); (0): within "
            f"{RESOLVED_SE:g} SE, cannot be told from zero\n\n" + bias
        )
    return (
        "Spread over seeds, std/|mean| (sample std), at F11 = 0.95 "
        "(σ12: simple shear F12 = 0.05)\n\n"
        + spread_table(rows)
        + bias
        + "\nCost (wall time on one core, best of repeats, median over seeds)\n\n"
        + cost_table(rows)
    )


def write_h5(path, out_dir, finished: list[Task]) -> Path:
    """Per-RVE raw values: one group per task with its attributes and arrays."""

    def fill(f):
        f.attrs["fd_steps"] = np.array(FD_STEPS)
        for t in finished:
            r = read_result_h5(result_path(out_dir, t))
            g = f.create_group(t.key)
            for k, v in r.attrs.items():
                g.attrs[k] = v
            for k, v in r.arrays.items():
                create_dataset(g, k, v, r.units[k])

    return atomic.write_h5(path, fill)


def summarise(out_dir, tasks: list[Task], *, study: dict, log=None) -> list[dict]:
    """Table (CSV, Markdown), raw data (HDF5), figure and run.json from the finished tasks."""
    from workflows.studies.tradeoff_plots import plot_tradeoff

    log = sys.stderr if log is None else log
    out_dir = Path(out_dir)
    t0 = time.perf_counter()
    finished, missing = split_finished(out_dir, tasks)
    if missing:
        print("tradeoff: missing " + ", ".join(t.key for t in missing), file=log)
    rows = size_rows(out_dir, finished)
    table = markdown_table(rows)
    files = [
        write_csv(out_dir / "tradeoff.csv", rows),
        atomic_write(out_dir / "tradeoff.md", lambda tmp: tmp.write_text(table)),
        write_h5(out_dir / "tradeoff.h5", out_dir, finished),
        plot_tradeoff(out_dir / "tradeoff.png", rows, out_dir, finished),
    ]
    write_json(
        out_dir / "run.json",
        {
            "kind": "tradeoff",
            "study": study,
            "finished": [t.key for t in finished],
            "missing": [t.key for t in missing],
            "load_average": os.getloadavg(),
            "cpu_count": os.cpu_count(),
            "provenance": provenance(),
            "timings": {
                "summarise_s": time.perf_counter() - t0,
                "task_s": {
                    t.key: float(read_result_h5(result_path(out_dir, t)).attrs["seconds"])
                    for t in finished
                },
            },
            "files": [str(f) for f in files],
        },
    )
    print(table, file=log)
    return rows
