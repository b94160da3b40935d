"""The 3D footing scene's figure: the bearing pressure against the settlement."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

STYLES = (
    {"color": "#1f3b73", "marker": "o", "ms": 4, "lw": 1.4},
    {"color": "#c0392b", "marker": "s", "ms": 3, "lw": 1.0, "ls": "--"},
    {"color": "#2e8b57", "marker": "^", "ms": 3, "lw": 1.0, "ls": "-."},
    {"color": "#7f7f7f", "marker": "v", "ms": 3, "lw": 1.0, "ls": ":"},
)


def plot_load_settlement(curves, *, width: float, title: str = "square footing on 3D ground"):
    """Q / B^2 [kPa] (the force above the surcharge's, over the footing's area) against the
    settlement [mm].

    Parameters
    ----------
    curves : list of (label, settlement (n,) [m], force (n,) [N])
    width : float
        The footing's width B [m].
    """
    fig, ax = plt.subplots(figsize=(6.0, 4.2))
    for k, (label, s, Q) in enumerate(curves):
        ax.plot(1e3 * np.asarray(s), 1e-3 * np.asarray(Q) / width**2, label=label,
                **STYLES[k % len(STYLES)])  # fmt: skip
    ax.set_xlabel("settlement [mm]")
    ax.set_ylabel(f"bearing pressure Q / B² above the surcharge [kPa]\n(B = {width:g} m)")
    ax.grid(True, lw=0.3, color="#dddddd")
    ax.set_xlim(left=0.0)
    ax.set_ylim(bottom=0.0)
    ax.legend(loc="lower right", fontsize=8, frameon=False)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return fig
