"""The figure of the speed/accuracy trade: spread and cost vs size, spread vs cost, FD error."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coupler.atomic_files import atomic_write
from workflows.studies.tasks import read_result_h5, result_path
from workflows.studies.tradeoff_cases import FD_STEPS, QUANTITIES

TIME_SERIES = (
    ("generation_s", "generate one RVE", "k", "o"),
    ("native_tangent_s", "native P+A, one GP", "C0", "s"),
    ("native_batch_tangent_s", "native P+A per GP, batch of 64", "C0", "v"),
    ("native_fd_tangent_s", "native FD tangent (8 P), one GP", "C0", "x"),
    ("native_batch_fd_tangent_s", "native FD tangent per GP, batch of 64", "C0", "+"),
    ("lammps_tangent_s", "LAMMPS P+A, one GP", "C3", "s"),
    ("lammps_batch_tangent_s", "LAMMPS P+A per GP, batch of 64", "C3", "v"),
    ("lammps_fd_tangent_s", "LAMMPS FD tangent (8 P), one GP", "C3", "x"),
    ("lammps_batch_fd_tangent_s", "LAMMPS FD tangent per GP, batch of 64", "C3", "+"),
)
SPREAD_LABELS = {
    "s11": r"$\sigma_{11}$",
    "s22": r"$\sigma_{22}$",
    "s12_shear": r"$\sigma_{12}$ (shear)",
    "A1111": r"$A_{1111}$",
    "A2222": r"$A_{2222}$",
    "A1122": r"$A_{1122}$",
    "A1212": r"$A_{1212}$",
}


def _spread_panel(ax, rows):
    n = np.array([r["size"] for r in rows], dtype=float)
    for k, q in enumerate(QUANTITIES):
        ls = "-" if q.startswith("s") else "--"
        ax.plot(
            n,
            [100 * r[f"spread_{q}"] for r in rows],
            ls=ls,
            marker="o",
            ms=4,
            color=f"C{k}",
            label=SPREAD_LABELS[q],
        )
    ax.plot(
        n,
        [100 * r["spread_rms"] for r in rows],
        color="k",
        lw=2.2,
        marker="D",
        label="RMS of the seven",
    )
    ref = 100 * rows[0]["spread_rms"] * np.sqrt(n[0] / n)
    ax.plot(n, ref, color="0.5", lw=1.0, ls=":", label=r"$\propto N^{-1/2}$")
    ax.set(
        xscale="log",
        yscale="log",
        xlabel="particles per RVE N",
        ylabel="spread std/|mean| over seeds [%]",
        title="(a) spread at F11 = 0.95 (σ12: F12 = 0.05)",
    )
    ax.legend(fontsize=7, ncol=2)


def _time_panel(ax, rows):
    n = np.array([r["size"] for r in rows], dtype=float)
    for key, label, colour, marker in TIME_SERIES:
        if all(key in r for r in rows):
            ax.plot(n, [r[key] for r in rows], color=colour, marker=marker, label=label)
    gen = rows[0]["generator"]
    ax.set(
        xscale="log",
        yscale="log",
        xlabel="particles per RVE N",
        ylabel="wall time [s]",
        title=f"(b) cost on one core (median over seeds; generator: {gen})",
    )
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi * 1e3)  # room for the legend above the curves
    ax.legend(fontsize=7, loc="upper left", ncol=2)


def _trade_panel(ax, rows):
    for key, label, colour in (
        ("native_batch_tangent_s", "native", "C0"),
        ("lammps_batch_tangent_s", "LAMMPS", "C3"),
    ):
        if not all(key in r for r in rows):
            continue
        t = [r[key] for r in rows]
        for q, ls, marker, what in (
            ("spread_rms", "-", "D", "RMS of the seven"),
            ("spread_s12_shear", ":", "o", SPREAD_LABELS["s12_shear"]),
        ):
            ax.plot(
                t,
                [100 * r[q] for r in rows],
                marker=marker,
                color=colour,
                ls=ls,
                label=f"{label}: {what}",
            )
        for r, x in zip(rows, t, strict=True):
            ax.annotate(  # clip off: a label at the plot's edge is drawn whole
                f"N={r['size']}",
                (x, 100 * r["spread_rms"]),
                fontsize=7,
                xytext=(4, 4),
                textcoords="offset points",
                annotation_clip=False,
            )
    ax.set(
        xscale="log",
        yscale="log",
        xlabel="time per Gauss point in a batch of 64, P + A, one core [s]",
        ylabel="spread [%]",
        title="(c) accuracy bought per Gauss-point cost",
    )
    _plain_log_ticks(ax)
    # the legend below the axes: inside, it hid the N labels of the curves' upper ends
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2)


def _fd_panel(ax, rows, out_dir, finished):
    for k, r in enumerate(rows):
        mine = [t for t in finished if t.params["size"] == r["size"]]
        res = [read_result_h5(result_path(out_dir, t)).arrays for t in mine]
        ax.plot(
            FD_STEPS,
            np.median([a["fd_rel_error"] for a in res], axis=0),
            marker="o",
            ms=4,
            color=f"C{k}",
            label=f"N={r['size']} native",
        )
        if all("lammps_fd_rel_error" in a for a in res):
            ax.plot(
                FD_STEPS,
                np.median([a["lammps_fd_rel_error"] for a in res], axis=0),
                marker="x",
                ls="--",
                color=f"C{k}",
                label=f"N={r['size']} LAMMPS",
            )
    ax.set(
        xscale="log",
        yscale="log",
        xlabel="finite-difference step h [-]",
        ylabel=r"$|A_{FD} - A| / |A|$ (median)",
        title="(d) central FD tangent vs analytic, F11 = 0.95",
    )
    ax.legend(fontsize=7, ncol=2)


def _plain_log_ticks(ax):
    """Readable log ticks: y labelled at 1, 2, 5 x 10^k (a short range), x at decades only."""
    from matplotlib.ticker import FuncFormatter, LogFormatterSciNotation, LogLocator, NullFormatter

    ax.yaxis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_major_locator(LogLocator(base=10.0))
    ax.xaxis.set_major_formatter(LogFormatterSciNotation())
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_minor_formatter(NullFormatter())


def plot_tradeoff(path, rows: list[dict], out_dir, finished) -> Path:
    """Write the 2x2 trade figure (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 8.5), constrained_layout=True)
    if rows:
        _spread_panel(axes[0, 0], rows)
        _time_panel(axes[0, 1], rows)
        _trade_panel(axes[1, 0], rows)
        _fd_panel(axes[1, 1], rows, out_dir, finished)
    for ax in axes.flat:
        ax.grid(True, which="both", lw=0.3, alpha=0.5)
    try:
        return atomic_write(Path(path), lambda tmp: fig.savefig(tmp, dpi=140, format="png"))
    finally:
        plt.close(fig)
