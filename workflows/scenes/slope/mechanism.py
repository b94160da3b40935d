"""``mechanism.png`` of a FAILED (or STOPPED, workflows/run/stop.py) relaxed slope run: the
last converged state and the incremental displacement that led into it (the mechanism the
failing step ran into, or the one forming when the run was stopped).

Left: the deformed mesh of the last converged step (magnified as in the other
figures), Gauss points that jumped to another minimum in that step marked.
Right: the incremental displacement Δu [m] from the converged step before it
(from the undeformed slope where it is the first), arrows on the nodes and
|Δu| in colour.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

from workflows.scenes.slope.figures import magnification  # noqa: E402
from workflows.scenes.slope.report import gravity_factor, kinematics  # noqa: E402


def _load_text(step) -> str:
    if gravity_factor(step) < 1.0:
        return f"gravity factor {gravity_factor(step):.4g}"
    return f"footing factor {step.load_factor:.4g}"


def _status_text(run) -> str:
    """ "FAILED run", or for a run stopped on purpose "run STOPPED (wall limit)"."""
    stopped = getattr(run, "stopped", None)
    if run.failure is None and stopped is not None:
        why = stopped.get("signal") if stopped["reason"] == "signal" else "wall limit"
        return f"run STOPPED ({why}; not a failure)"
    return "FAILED run"


def plot_mechanism(run):
    """The figure (module docstring) for ``run.steps[-1]`` and the step before it."""
    last = run.steps[-1]
    prev = run.steps[-2] if len(run.steps) > 1 else None
    u = np.asarray(last.displacement)
    du = u - (np.asarray(prev.displacement) if prev is not None else 0.0)
    nodes, cells = np.asarray(run.nodes), np.asarray(run.cells)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(14, 5.2), constrained_layout=True)

    mag = magnification(run, u)
    xy = nodes + mag * u
    ax.add_collection(PolyCollection(nodes[cells], facecolors="none", edgecolors="0.75", lw=0.5,
                                     linestyles=":"))  # fmt: skip
    ax.add_collection(PolyCollection(xy[cells], facecolors="#e8eef6", edgecolors="0.3", lw=0.6))
    if last.rearranged is not None and np.any(last.rearranged):
        gp = np.asarray(run.gauss_points)
        # Gauss points move with the element: bilinear map of their offset (approximate
        # by the element's mean displacement, enough to place a marker)
        shift = mag * u[cells].mean(axis=1)[:, None, :]
        pts = (gp + shift)[np.asarray(last.rearranged, dtype=bool)]
        ax.plot(pts[:, 0], pts[:, 1], "o", ms=4, mfc="#c03030", mec="none",
                label=f"jumped in this step ({len(pts)})")  # fmt: skip
        ax.legend(loc="lower left", fontsize=8, frameon=False)
    scale = "true scale" if mag == 1.0 else f"displacements x{mag:g}"
    ax.set_title(f"last converged state: step {last.index}, {_load_text(last)} ({scale})",
                 fontsize=10)  # fmt: skip

    mag_du = float(np.linalg.norm(du, axis=1).max())
    bx.add_collection(PolyCollection(nodes[cells], facecolors="none", edgecolors="0.7", lw=0.5))
    norm = np.linalg.norm(du, axis=1)
    q = bx.quiver(nodes[:, 0], nodes[:, 1], du[:, 0], du[:, 1], norm, cmap="viridis",
                  angles="xy", pivot="tail", width=0.003)  # fmt: skip
    bar = fig.colorbar(q, ax=bx, shrink=0.85)
    bar.set_label("|Δu| [m]")
    since = f"step {prev.index} ({_load_text(prev)})" if prev is not None else "the start"
    bx.set_title(f"incremental displacement since {since}: largest {mag_du:.3g} m", fontsize=10)
    for a in (ax, bx):
        a.set_aspect("equal")
        a.autoscale_view()
        a.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    fig.suptitle(f"{_status_text(run)} ({kinematics(run)} RVEs): the mechanism of the last "
                 "converged increment", fontsize=11)  # fmt: skip
    return fig


__all__ = ["plot_mechanism"]
