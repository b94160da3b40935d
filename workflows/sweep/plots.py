"""``sweep.png``: each output of a sweep against its cost, and the error of one run.

Top row: the output's mean ± standard error over the replicates of each configuration
against the cost per run (median), with the reference's mean (dashed) and a ±1 % band.  Bottom
row: the one-run error against the reference (workflows/sweep/stats.py), log scales,
with the ``[recommend]`` target where there is one.  Colour: the first configuration
axis; lines join the values of the second; markers tell the combinations of the rest.
"""

from __future__ import annotations

import math

from coupler.atomic_files import save_figure

MARKERS = "osD^v<>pPX*h"


def _style(rows, axes):
    """Colour per value of axes[0], marker per combination of axes[2:]."""
    import matplotlib.pyplot as plt

    first = list(dict.fromkeys(repr(r.config[axes[0]]) for r in rows)) if axes else [""]
    rest = list(dict.fromkeys(tuple(repr(r.config[a]) for a in axes[2:]) for r in rows))
    cmap = plt.get_cmap("viridis", max(len(first), 2))
    colour = {v: cmap(i / max(len(first) - 1, 1) * 0.85) for i, v in enumerate(first)}
    marker = {v: MARKERS[i % len(MARKERS)] for i, v in enumerate(rest)}
    return colour, marker


def _lines(rows, axes):
    """Rows grouped by every axis but axes[1] (joined by a line, in grid order)."""
    keep = [a for i, a in enumerate(axes) if i != 1]
    groups: dict = {}
    for r in rows:
        groups.setdefault(tuple(repr(r.config[a]) for a in keep), []).append(r)
    return groups.values()


def plot_sweep(path, sweep, rows, outputs):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.ticker import FormatStrFormatter, NullFormatter

    shown = [o for o in outputs if any(r.outputs[o.name].summary.n for r in rows)]
    axes = sweep.config_axes
    colour, marker = _style(rows, axes)
    fig, ax = plt.subplots(2, len(shown), figsize=(3.6 * len(shown), 6.4), squeeze=False)
    for j, o in enumerate(shown):
        top, bottom = ax[0, j], ax[1, j]
        for group in _lines(rows, axes):
            for panel, value in ((top, _mean), (bottom, _error)):
                pts = [(r.cost, value(r, o)) for r in group]
                pts = [p for p in pts if all(math.isfinite(v) for v in p[:2])]
                if len(pts) > 1:
                    c = colour[repr(group[0].config[axes[0]])] if axes else "C0"
                    panel.plot([p[0] for p in pts], [p[1] for p in pts], "-", color=c, lw=0.8,
                               alpha=0.6)  # fmt: skip
        for r in rows:
            st = r.outputs[o.name]
            if not st.summary.n:
                continue
            c = colour[repr(r.config[axes[0]])] if axes else "C0"
            m = marker[tuple(repr(r.config[a]) for a in axes[2:])]
            se = st.summary.se / o.scale if math.isfinite(st.summary.se) else 0.0
            top.errorbar(r.cost, st.summary.mean / o.scale, yerr=se, fmt=m, color=c,
                         ms=5, capsize=2, mec="k" if r.is_reference else c)  # fmt: skip
            if math.isfinite(st.one_run) and st.one_run > 0:
                bottom.plot(r.cost, 100 * st.one_run, m, color=c, ms=5,
                            mec="k" if r.is_reference else c)  # fmt: skip
        ref = next((r for r in rows if r.is_reference), None)
        if ref is not None and ref.outputs[o.name].summary.n:
            mu = ref.outputs[o.name].summary.mean / o.scale
            top.axhline(mu, color="k", ls="--", lw=0.8)
            top.axhspan(mu - 0.01 * abs(mu), mu + 0.01 * abs(mu), color="0.85", zorder=0)
        for eps in sweep.recommend.get(o.name, []):
            bottom.axhline(100 * eps, color="r", ls=":", lw=1)
        top.set_title(o.label)
        top.set_ylabel(f"{o.label} [{o.display}]")
        bottom.set_ylabel(f"one-run error of {o.label} [%]")
        for panel in (top, bottom):
            panel.set_xscale("log")
            panel.set_xlabel("cost per run [s]")
            panel.grid(True, which="both", lw=0.3, alpha=0.5)
        bottom.set_yscale("log")
        for panel, axis in ((top, "x"), (bottom, "x"), (bottom, "y")):
            getattr(panel, f"{axis}axis").set_major_formatter(FormatStrFormatter("%g"))
            getattr(panel, f"{axis}axis").set_minor_formatter(NullFormatter())
    handles = [Line2D([], [], color=c, marker="o", ls="-", label=f"{axes[0]} = {v}")
               for v, c in colour.items()] if axes else []  # fmt: skip
    if len(axes) > 2:
        handles += [
            Line2D([], [], color="0.4", marker=m, ls="",
                   label=", ".join(f"{a} = {v}" for a, v in zip(axes[2:], k, strict=True)))
            for k, m in marker.items()
        ]  # fmt: skip
    handles.append(Line2D([], [], color="0.4", marker="o", mec="k", ls="--", label="reference"))
    joined = f"; lines join {axes[1]} values" if len(axes) > 1 else ""
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 6), fontsize=8,
               frameon=False, bbox_to_anchor=(0.5, -0.06))  # fmt: skip
    stat = f"mean ± se over {sweep.replicate}" if sweep.replicate else "one run each"
    fig.suptitle(f"Sweep of the {sweep.scene}: outputs against cost ({stat}{joined})", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def _mean(r, o) -> float:
    return r.outputs[o.name].summary.mean / o.scale


def _error(r, o) -> float:
    v = r.outputs[o.name].one_run
    return 100 * v if math.isfinite(v) and v > 0 else math.nan
