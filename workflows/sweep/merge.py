"""``twoscale sweep --merge``: the finished tasks as the speed/accuracy table of a scene.

Writes into ``OUT`` (each file atomically):

* ``sweep.csv``: one row per configuration (the grid axes but the replicate one):
  runs, failed runs, cost (median, min and max of the run's wall time without
  writing outputs [s]: the median, because the first run of a process also pays
  numba's start) and per output (SI units) mean, se, spread, bias, bias_se,
  one_run_error (fractions; :mod:`workflows.sweep.stats`);
* ``runs.csv``: one row per finished task (its axes, status, cost, outputs);
* ``sweep.md``: the recommendation lines, then the same tables in display units;
* ``sweep.png``: each output (mean +- se) and its one-run error against the cost;
* ``run.json``: the sweep, the reference, the recommendations, provenance;
* ``missing_tasks.txt``: "index key" of each task not finished (absent when none is).

Outputs of FAILED runs (stopped before full load) are left out of the statistics of
the other outputs, which they do not have at full load; only the limit load comes
from them.
"""

from __future__ import annotations

import csv
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coupler.atomic_files import atomic_write, write_json, write_text
from coupler.provenance import provenance
from workflows.studies.tasks import read_result_h5, result_path, split_finished
from workflows.sweep.runner import frozen_sweep
from workflows.sweep.scenes import adapter
from workflows.sweep.stats import Summary, bias, finite, one_run_error, summarise


@dataclass(frozen=True)
class OutputStats:
    summary: Summary
    bias: float
    bias_se: float
    one_run: float


@dataclass(frozen=True)
class Row:
    """One configuration: its axis values, runs and statistics."""

    config: dict
    runs: tuple
    failed: int
    cost: float
    cost_range: tuple
    outputs: dict
    is_reference: bool


@dataclass(frozen=True)
class MergeReport:
    rows: list
    missing: list
    recommendations: list
    files: list


def read_runs(out, finished) -> list[dict]:
    """Per finished task: key, axes, status, solve_s, seconds, outputs (SI)."""
    runs = []
    for t in finished:
        r = read_result_h5(result_path(out, t))
        values = {k: float(v) for k, v in r.arrays.items()}
        runs.append(
            {
                "key": t.key,
                "axes": t.params["axes"],
                "status": r.attrs.get("status", ""),
                "solve_s": values.pop("solve_s"),
                "seconds": float(r.attrs.get("seconds", math.nan)),
                "values": values,
            }
        )
    return runs


def group_rows(sweep, runs: list[dict], outputs) -> list[Row]:
    """The configurations, in grid order, with their statistics against the reference."""
    axes = sweep.config_axes
    groups: dict = {}
    for r in runs:
        groups.setdefault(tuple(_token(r["axes"][a]) for a in axes), []).append(r)
    order = {a: [_token(v) for v in sweep.grid[a]] for a in axes}
    keys = sorted(groups, key=lambda k: [order[a].index(v) for a, v in zip(axes, k, strict=True)])
    ref_key = tuple(_token(sweep.reference[a]) for a in axes)
    ref_runs = groups.get(ref_key, [])
    rows = []
    for key in keys:
        members = groups[key]
        ok = [r for r in members if r["status"] == "completed"]
        stats = {}
        for o in outputs:
            source = members if o.name == "limit_load" else ok
            ref_source = ref_runs if o.name == "limit_load" else _completed(ref_runs)
            ref = summarise(r["values"][o.name] for r in ref_source)
            values = [r["values"][o.name] for r in source]
            s = summarise(values)
            b, b_se = bias(s, ref, is_reference=key == ref_key)
            stats[o.name] = OutputStats(s, b, b_se, one_run_error(values, ref))
        rows.append(
            Row(
                config={a: members[0]["axes"][a] for a in axes},
                runs=tuple(r["key"] for r in members),
                failed=len(members) - len(ok),
                cost=_median(r["solve_s"] for r in members),
                cost_range=_range(r["solve_s"] for r in members),
                outputs=stats,
                is_reference=key == ref_key,
            )
        )
    return rows


def _median(values) -> float:
    a = finite(values)
    return float(np.median(a)) if len(a) else math.nan


def _range(values) -> tuple:
    a = finite(values)
    return (float(a.min()), float(a.max())) if len(a) else (math.nan, math.nan)


def _completed(runs):
    return [r for r in runs if r["status"] == "completed"]


def _token(v) -> str:
    return repr(v)


def config_text(config: dict) -> str:
    return ", ".join(f"{a} = {v}" for a, v in config.items()) or "the single configuration"


def seconds_text(s: float) -> str:
    return "–" if not math.isfinite(s) else f"{s:.3g} s"


def pct(v: float) -> str:
    return "–" if not math.isfinite(v) else f"{100 * v:.2g} %"


def recommendations(rows: list[Row], recommend: dict, outputs) -> list[str]:
    """One line per ``[recommend]`` entry: the cheapest configuration whose one-run error
    is within the target; else the closest, and the cheapest whose mean over its RVEs is."""
    label = {o.name: o.label for o in outputs}
    lines = []
    for name, eps in ((n, e) for n, targets in recommend.items() for e in targets):
        have = [
            r for r in rows if r.outputs[name].summary.n and math.isfinite(r.outputs[name].one_run)
        ]
        target = f"{100 * eps:g} % {label[name]} error"
        if not have:
            lines.append(f"for {target}: no finished run has a {label[name]}")
            continue
        good = [r for r in have if r.outputs[name].one_run <= eps]
        if good:
            r = min(good, key=lambda r: (r.cost, r.outputs[name].one_run))
            st = r.outputs[name]
            spread = ""
            if st.summary.n > 1:
                spread = f", spread between its RVEs {pct(st.summary.spread)}"
            lines.append(
                f"for {target} use {config_text(r.config)}, at {seconds_text(r.cost)} "
                f"per run (one-run error {pct(st.one_run)}{spread})"
            )
            continue
        # equal errors (to round-off: load steps of a path-independent scene): the cheapest
        best = min(have, key=lambda r: (round(r.outputs[name].one_run, 9), r.cost))
        line = (
            f"for {target}: no configuration reaches it in one run; the closest is "
            f"{config_text(best.config)} ({pct(best.outputs[name].one_run)} at "
            f"{seconds_text(best.cost)} per run)"
        )
        means = [
            r
            for r in have
            if not r.is_reference
            and r.outputs[name].summary.n > 1
            and abs(r.outputs[name].bias) + 2 * r.outputs[name].bias_se <= eps
        ]
        if means:
            m = min(means, key=lambda r: r.cost * r.outputs[name].summary.n)
            st = m.outputs[name]
            line += (
                f"; the mean of {st.summary.n} RVEs of {config_text(m.config)} is within it "
                f"by 2 standard errors ({pct(st.bias)} +- {pct(st.bias_se)}, "
                f"{seconds_text(m.cost * st.summary.n)} for the {st.summary.n} runs)"
            )
        else:
            ref = next((r for r in rows if r.is_reference), None)
            ref_se = ref.outputs[name].summary.se if ref is not None else math.nan
            ref_mean = ref.outputs[name].summary.mean if ref is not None else math.nan
            line += (
                "; nor is any mean over a configuration's RVEs shown to be within it by 2 "
                f"standard errors (the reference mean's own is {pct(ref_se / abs(ref_mean))})"
            )
        lines.append(line)
    return lines


# ------------------------------------------------------------------ tables


def _columns(outputs) -> list[str]:
    cols = []
    for o in outputs:
        u = o.unit.replace("/", "_per_")
        cols += [f"{o.name}_mean_{u}", f"{o.name}_se_{u}", f"{o.name}_spread", f"{o.name}_bias",
                 f"{o.name}_bias_se", f"{o.name}_one_run_error"]  # fmt: skip
    return cols


def write_csv(path, sweep, rows: list[Row], outputs) -> Path:
    head = [*sweep.config_axes, "reference", "runs", "failed", "cost_median_s", "cost_min_s"]
    head += ["cost_max_s"]
    head += _columns(outputs)

    def write(tmp):
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(head)
            for r in rows:
                line = [r.config[a] for a in sweep.config_axes]
                line += [int(r.is_reference), len(r.runs), r.failed, r.cost, *r.cost_range]
                for o in outputs:
                    st = r.outputs[o.name]
                    line += [st.summary.mean, st.summary.se, st.summary.spread, st.bias,
                             st.bias_se, st.one_run]  # fmt: skip
                w.writerow([repr(v) if isinstance(v, float) else v for v in line])

    return atomic_write(path, write)


def write_runs_csv(path, sweep, runs: list[dict], outputs) -> Path:
    axes = list(sweep.grid)
    head = ["key", *axes, "status", "solve_s", "task_s"]
    head += [f"{o.name}_{o.unit.replace('/', '_per_')}" for o in outputs]

    def write(tmp):
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(head)
            for r in runs:
                line = [r["key"], *(r["axes"][a] for a in axes), r["status"]]
                line += [r["solve_s"], r["seconds"], *(r["values"][o.name] for o in outputs)]
                w.writerow([repr(v) if isinstance(v, float) else v for v in line])

    return atomic_write(path, write)


def _shown(v: float, o) -> str:
    return "–" if not math.isfinite(v) else f"{v / o.scale:.4g}"


def markdown(sweep, rows: list[Row], outputs, recs: list[str], missing: list, n_tasks: int) -> str:
    axes = sweep.config_axes
    lines = [f"# Sweep: {sweep.scene}", ""]
    if sweep.description:
        lines += [sweep.description, ""]
    lines += [
        f"{n_tasks - len(missing)} of {n_tasks} tasks finished"
        + (f" ({len(missing)} missing: see missing_tasks.txt)." if missing else "."),
        f"Reference: {config_text(sweep.reference)}."
        + (
            f" Statistics over {sweep.replicate} (mean ± standard error)."
            if sweep.replicate
            else ""
        ),
        "Cost: the run's wall time without writing its outputs, median (range) over its runs.",
        "",
        *[f"- {line}" for line in recs],
        "",
        "Spread: sample std / |mean| between the runs of a configuration; bias: (mean − "
        "reference mean) / |reference mean| ± its standard error; one run: RMS error of a "
        "single run against the reference mean (docs/study.md, workflows/sweep/stats.py).",
    ]
    head = "| " + " | ".join(axes) + " |" if axes else "|"
    rule = "|" + "---:|" * len(axes)
    for o in outputs:
        if not any(r.outputs[o.name].summary.n for r in rows):
            if o.name == "limit_load":
                lines += ["", "Limit load: every run reached full load (no limit load below it)."]
            continue
        lines += [
            "",
            f"## {o.label} [{o.display}]",
            "",
            f"{head} runs | cost per run [s]: median (range) | mean ± se [{o.display}] | "
            "spread | bias ± se | one run |",
            f"{rule}---:|---:|---:|---:|---:|---:|",
        ]
        for r in rows:
            st = r.outputs[o.name]
            cells = [str(r.config[a]) + (" (ref)" if r.is_reference and a == axes[-1] else "")
                     for a in axes]  # fmt: skip
            runs = f"{st.summary.n}" + (f" ({r.failed} failed)" if r.failed else "")
            lines.append(
                "| "
                + " | ".join(
                    [
                        *cells,
                        runs,
                        f"{r.cost:.3g} ({r.cost_range[0]:.2g}–{r.cost_range[1]:.2g})",
                        f"{_shown(st.summary.mean, o)} ± {_shown(st.summary.se, o)}",
                        pct(st.summary.spread),
                        f"{pct(st.bias)} ± {pct(st.bias_se)}",
                        pct(st.one_run),
                    ]
                )
                + " |"  # fmt: skip
            )
    return "\n".join(lines) + "\n"


def merge(out, *, sweep=None, log=None) -> MergeReport:
    """Tables, figure and recommendation from whichever tasks are finished.

    ``sweep`` (checked to have the folder's tasks) gives the reference and the
    recommendation targets; by default the frozen sweep's."""
    from workflows.sweep.plots import plot_sweep

    log = sys.stderr if log is None else log
    out = Path(out)
    t0 = time.perf_counter()
    tasks, frozen = frozen_sweep(out)
    sweep = frozen if sweep is None else sweep
    outputs = adapter(sweep.scene).outputs
    finished, missing = split_finished(out, tasks)
    index = {t.key: k for k, t in enumerate(tasks)}
    missing_file = out / "missing_tasks.txt"
    if missing:
        text = "".join(f"{index[t.key]} {t.key}\n" for t in missing)
        write_text(missing_file, text)
        print(f"merge: {len(missing)} of {len(tasks)} tasks missing", file=log, flush=True)
    else:
        missing_file.unlink(missing_ok=True)
    runs = read_runs(out, finished)
    rows = group_rows(sweep, runs, outputs)
    recs = recommendations(rows, sweep.recommend, outputs)
    files = [
        write_csv(out / "sweep.csv", sweep, rows, outputs),
        write_runs_csv(out / "runs.csv", sweep, runs, outputs),
        write_text(out / "sweep.md", markdown(sweep, rows, outputs, recs, missing, len(tasks))),
    ]
    if rows:
        files.append(plot_sweep(out / "sweep.png", sweep, rows, outputs))
    write_json(
        out / "run.json",
        {
            "kind": "sweep merge",
            "sweep": sweep.frozen(),
            "n_tasks": len(tasks),
            "finished": [t.key for t in finished],
            "missing": [t.key for t in missing],
            "recommendations": recs,
            "task_seconds": {r["key"]: r["seconds"] for r in runs},
            "solve_seconds_total": float(sum(finite(r["solve_s"] for r in runs))),
            "timings": {"merge_s": time.perf_counter() - t0},
            "provenance": provenance(),
            "files": [str(f) for f in files],
        },
    )
    for line in recs:
        print(line, file=log, flush=True)
    print(f"merge: {len(finished)} of {len(tasks)} tasks -> {out}", file=log, flush=True)
    return MergeReport(rows, missing, recs, files)
