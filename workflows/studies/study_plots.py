"""Figures of the RVE study, in the style of the paper's Figs. 4 and 5.

One panel per load case, one colour per set size, mean +- standard
deviation over the RVEs of a set as error bars; sigma11 solid, sigma22
dashed and (shear panels) sigma12 dotted.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coupler.atomic_files import atomic_write
from coupler.units import stress_scale
from workflows.studies.study_cases import LOAD_CASES

STYLES = {
    "s11": ("-", r"$\sigma_{11}$"),
    "s22": ("--", r"$\sigma_{22}$"),
    "s12": (":", r"$\sigma_{12}$"),
}
INDEX = {"s11": (0, 0), "s22": (1, 1), "s12": (0, 1)}
N_ERRORBARS = 10


def _components(case: str) -> tuple[str, ...]:
    return ("s11", "s22", "s12") if case.startswith("shear") else ("s11", "s22")


def _panel(ax, curves, case, colours, n_missing, kinematics=None):
    """Draw one load case; returns the RVE counts shown per size.

    ``kinematics`` (a row of a figure with several) goes into the panel title.
    """
    lc = LOAD_CASES[case]
    here = [c for c in curves if c.case == case]
    scale, unit = stress_scale(max((np.nanmax(np.abs(c.mean)) for c in here), default=0.0))
    step = None
    for c in here:
        n = len(c.x)
        step = max(1, (n - 1) // N_ERRORBARS)
        offset = (sorted(colours).index(c.size) * max(1, step // len(colours))) % step
        for comp in _components(case):
            i, j = INDEX[comp]
            std = np.where(np.isfinite(c.mean[:, i, j]), np.nan_to_num(c.std[:, i, j]), np.nan)
            ax.errorbar(
                c.x,
                c.mean[:, i, j] / scale,
                yerr=std / scale,
                color=colours[c.size],
                ls=STYLES[comp][0],
                lw=1.4,
                elinewidth=0.9,
                capsize=2.5,
                errorevery=(offset, step),
            )
    ax.axhline(0.0, color="0.6", lw=0.6, zorder=0)
    if lc.end < lc.start:
        ax.invert_xaxis()  # loading runs left to right
    ax.set_xlabel(f"${lc.symbol[0]}_{{{lc.symbol[1:]}}}$ [-]")
    ax.set_ylabel(f"Cauchy stress [{unit}] (tension > 0)")
    title = lc.title if kinematics is None else f"{lc.title}, {kinematics}"
    title += f"  ({n_missing} task(s) missing)" if n_missing else ""
    ax.set_title(title)
    ax.grid(True, lw=0.3, alpha=0.6)
    if not here:
        ax.text(
            0.5,
            0.5,
            "no finished tasks",
            ha="center",
            va="center",
            transform=ax.transAxes,
            color="0.4",
        )
    return {c.size: len(c.members) for c in here}


def plot_figure(path, curves, cases, *, study: dict, missing) -> Path:
    """Write one figure (PNG) with a panel per load case in ``cases``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    sizes = sorted({c.size for c in curves})
    palette = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    colours = {s: palette[k % len(palette)] for k, s in enumerate(sizes)}
    rows = list(study.get("kinematics", ["affine"]))
    fig, axes = plt.subplots(
        len(rows),
        len(cases),
        figsize=(5.6 * len(cases), 4.6 * len(rows)),
        constrained_layout=True,
        squeeze=False,
    )
    counts: dict = {}
    for r, kin in enumerate(rows):
        for ax, case in zip(axes[r], cases, strict=True):
            n_missing = sum(
                t.params.get("case") == case and t.params.get("kinematics", "affine") == kin
                for t in missing
            )
            here = [c for c in curves if c.kinematics == kin]
            label = kin if len(rows) > 1 else None
            for s, n in _panel(ax, here, case, colours, n_missing, label).items():
                counts.setdefault(s, {}).setdefault(kin, set()).add(n)
    size_handles = [
        Line2D(
            [],
            [],
            color=colours[s],
            lw=2,
            label=f"{s} particles ({_counts_text(counts.get(s, {}), rows)})",
        )
        for s in sizes
    ]
    comps = ("s11", "s22", "s12") if any(c.startswith("shear") for c in cases) else ("s11", "s22")
    style_handles = [
        Line2D([], [], color="k", ls=STYLES[c][0], lw=1.4, label=STYLES[c][1]) for c in comps
    ]
    axes[0][0].legend(handles=size_handles, loc="best", fontsize=8, title="set", title_fontsize=8)
    axes[0][-1].legend(handles=style_handles, loc="best", fontsize=9)
    if rows == ["affine"]:
        kin_text = "affine/Taylor"
    else:
        kin_text = ", ".join(
            {"affine": "affine/Taylor", "relaxed": "relaxed"}[k]
            + (f" ({where})" if len(rows) > 1 else "")
            for k, where in zip(rows, ("top", "bottom"), strict=False)
        )
    note = (
        "\nrelaxed: followed increment by increment, the relaxed state committed after each"
        if "relaxed" in rows
        else ""
    )
    fig.suptitle(
        f"Mean ± standard deviation over the RVEs of each set "
        f"(engine: {study.get('engine', '?')}, {kin_text}){note}",
        fontsize=10,
    )

    def write(tmp):
        fig.savefig(tmp, dpi=150, format="png")

    try:
        return atomic_write(Path(path), write)
    finally:
        plt.close(fig)


def _counts_text(by_kin: dict, rows: list) -> str:
    """``5 RVEs`` (one row), or ``affine 5, relaxed 2/5 RVEs`` (a row per kinematics)."""
    if len(rows) == 1:
        return _count_text(by_kin.get(rows[0], set()))
    parts = [f"{k} {_count_text(by_kin.get(k, set())).removesuffix(' RVEs')}" for k in rows]
    return ", ".join(parts) + " RVEs"


def _count_text(ns: set) -> str:
    if not ns:
        return "none"
    ns = sorted(ns)
    text = "/".join(str(n) for n in ns)
    return f"{text} RVE" + ("s" if ns[-1] != 1 else "")


def _size_axis(ax, sizes) -> None:
    """Log x axis with a plain tick at each set size."""
    from matplotlib.ticker import NullLocator

    ax.set_xscale("log")
    ax.set_xticks(sizes)
    ax.set_xticklabels([str(n) for n in sizes])
    ax.xaxis.set_minor_locator(NullLocator())
    ax.set_xlim(min(sizes) / 1.4, max(sizes) * 1.4)
    ax.set_xlabel("particles per RVE")


KIN_STYLE = {"affine": ("o", "-", "C0"), "relaxed": ("s", "--", "C3")}


def plot_moduli(path, moduli, *, study: dict) -> Path:
    """Bulk and shear moduli at F = I per set size, mean +- standard error, per kinematics.

    Panels: K [MPa], G [MPa] (log scale: relaxed shear is a few percent of
    affine) and the relaxed/affine ratio of the set means (when both are there).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kins = [k for k in KIN_STYLE if any(m.kinematics == k for m in moduli)]
    both = len(kins) == 2
    fig, axes = plt.subplots(
        1, 3 if both else 2, figsize=(4.6 * (3 if both else 2), 4.0), constrained_layout=True
    )
    for ax, field, name in (
        (axes[0], "bulk", "bulk modulus K"),
        (axes[1], "shear", "shear modulus G"),
    ):
        for kin in kins:
            ms = sorted((m for m in moduli if m.kinematics == kin), key=lambda m: m.size)
            sizes = [m.size for m in ms]
            s = [m.summary() for m in ms]
            mean = np.array([v[f"{field}_mean_Pa"] for v in s]) / 1e6
            se = np.nan_to_num(np.array([v[f"{field}_se_Pa"] for v in s])) / 1e6
            mk, ls, col = KIN_STYLE[kin]
            ax.errorbar(sizes, mean, yerr=se, marker=mk, ls=ls, color=col, capsize=3, label=kin)
            for m in ms:
                ax.plot(
                    [m.size] * len(m.members), getattr(m, field) / 1e6, ".", color=col, alpha=0.35
                )
        _size_axis(ax, sorted({m.size for m in moduli}))
        if field == "shear":
            ax.set_yscale("log")
        ax.set_ylabel(f"{name} [MPa]")
        ax.set_title(f"{name} at F = I (mean ± SE; dots: RVEs)", fontsize=9)
        ax.grid(True, which="both", lw=0.3, alpha=0.6)
        ax.legend(fontsize=8)
    if both:
        ax = axes[2]
        for field, mk, name in (("bulk", "o", "K"), ("shear", "s", "G")):
            aff = {m.size: m for m in moduli if m.kinematics == "affine"}
            rel = {m.size: m for m in moduli if m.kinematics == "relaxed"}
            sizes = sorted(set(aff) & set(rel))
            ratio, err = [], []
            for n in sizes:
                names = sorted(set(aff[n].members) & set(rel[n].members))
                ra = np.array(
                    [
                        getattr(rel[n], field)[rel[n].members.index(k)]
                        / getattr(aff[n], field)[aff[n].members.index(k)]
                        for k in names
                    ]
                )
                ratio.append(ra.mean())
                err.append(ra.std(ddof=1) / np.sqrt(len(ra)) if len(ra) > 1 else 0.0)
            ax.errorbar(
                sizes, ratio, yerr=err, marker=mk, capsize=3, label=f"{name} relaxed / affine"
            )
        _size_axis(ax, sorted({m.size for m in moduli}))
        ax.set_yscale("log")
        ax.set_ylabel("ratio [-]")
        ax.set_title("relaxed / affine, per RVE (mean ± SE)", fontsize=9)
        ax.grid(True, which="both", lw=0.3, alpha=0.6)
        ax.legend(fontsize=8)
    fig.suptitle(
        f"Moduli of the Cauchy tangent at F = I (the generator's confining state), "
        f"engine: {study.get('engine', '?')}",
        fontsize=10,
    )

    def write(tmp):
        fig.savefig(tmp, dpi=120, format="png")

    try:
        return atomic_write(Path(path), write)
    finally:
        plt.close(fig)
