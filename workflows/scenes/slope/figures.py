"""Figures of the slope benchmark: mesh and boundary conditions (Fig. 6),
von Mises stress with four RVE force networks (Fig. 7), Newton convergence
(Table 2 as a plot).  Every function returns a matplotlib figure; saving is
the caller's job (:func:`coupler.atomic_files.save_figure`).
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from matplotlib.patches import Circle, FancyArrowPatch, Polygon, Rectangle  # noqa: E402

MESH_EDGE = "#8c8c8c"
SUPPORT = "#1f3b73"


def _mesh_collection(xy: np.ndarray, cells: np.ndarray, **kw) -> PolyCollection:
    return PolyCollection(xy[cells], **kw)


def _size(run) -> float:
    """A drawing unit: 1.5 % of the mesh diagonal [m]."""
    return 0.015 * float(np.linalg.norm(np.ptp(run.nodes, axis=0)))


def _fixed(ax, p, s) -> None:
    """A pinned support under node p: triangle below, hatched ground."""
    ax.add_patch(Polygon([p, p + [-0.6 * s, -s], p + [0.6 * s, -s]], fc=SUPPORT, ec=SUPPORT, lw=0))


def _roller(ax, p, outward, s) -> None:
    """A vertical roller at node p; ``outward`` (+-1) is the side of the wall."""
    o = np.array([outward, 0.0])
    t = np.array([0.0, 1.0])
    base = p + o * s
    ax.add_patch(
        Polygon([p, base + 0.55 * s * t, base - 0.55 * s * t], fc="white", ec=SUPPORT, lw=0.8)
    )
    for sign in (-1, 1):
        ax.add_patch(
            Circle(
                base + o * 0.22 * s + sign * 0.3 * s * t, 0.2 * s, fc="white", ec=SUPPORT, lw=0.8
            )
        )


def _ground(ax, x0, x1, y, s) -> None:
    """A hatched ground strip below the fixed bottom."""
    ax.add_patch(
        Rectangle(
            (x0 - s, y - 1.6 * s),
            x1 - x0 + 2 * s,
            0.6 * s,
            fill=False,
            hatch="////",
            ec=SUPPORT,
            lw=0,
        )
    )
    ax.plot([x0 - s, x1 + s], [y - s, y - s], color=SUPPORT, lw=1.0)


def _walls(ax, run, s) -> None:
    X = run.nodes
    for name, outward in (("left", -1), ("right", 1)):
        idx = np.setdiff1d(run.boundary[name], run.boundary["bottom"])  # corners are fixed
        ys = X[idx, 1]
        xw = X[idx, 0].mean() + outward * 1.44 * s
        ax.plot([xw, xw], [ys.min(), ys.max()], color=SUPPORT, lw=1.0)
        for p in X[idx]:
            _roller(ax, p, outward, s)


def draw_footing(ax, run, xy: np.ndarray, s: float, *, arrow: bool = True) -> None:
    """The rigid strip as a thick bar on its (possibly displaced) nodes ``xy``."""
    idx = np.asarray(run.boundary["footing"], dtype=int)
    pts = xy[idx][np.argsort(run.nodes[idx, 0])]
    normal = np.array([-(pts[-1] - pts[0])[1], (pts[-1] - pts[0])[0]])
    normal /= np.linalg.norm(normal)
    bar = np.concatenate([pts, pts[::-1] + 0.9 * s * normal])
    ax.add_patch(Polygon(bar, fc="#404040", ec="black", lw=0.8, hatch="xx", zorder=4))
    if arrow:
        f = run.footing
        t = (f["load_x"] - f["x0"]) / (f["x1"] - f["x0"])
        tip = pts[0] + t * (pts[-1] - pts[0]) + 0.9 * s * normal
        tail = tip + 7 * s * normal
        if f["force"] > 0:
            tip, tail = tail, tip
        ax.add_patch(
            FancyArrowPatch(
                tail, tip, arrowstyle="-|>", mutation_scale=14, lw=2.0, color="#c00000", zorder=5
            )
        )


def _dimension_arrow(ax, x0, x1, y) -> None:
    """A horizontal double-headed dimension arrow from x0 to x1 at height y."""
    ax.add_patch(
        FancyArrowPatch(
            (x0, y),
            (x1, y),
            arrowstyle="<|-|>",
            mutation_scale=8,
            lw=0.8,
            color="black",
            shrinkA=0,
            shrinkB=0,
        )
    )


def _dimension(ax, x0, x1, y, text, s) -> None:
    """A horizontal dimension line from x0 to x1 at height y, labelled."""
    _dimension_arrow(ax, x0, x1, y)
    ax.text(0.5 * (x0 + x1), y + 0.4 * s, text, ha="center", va="bottom", fontsize=8)


def _footing_annotations(ax, run, top: float, s: float) -> None:
    """Footing width, eccentricity e and the force label above the footing at ``top``."""
    f = run.footing
    _dimension(ax, f["x0"], f["x1"], top + 9 * s, f"footing width {f['x1'] - f['x0']:.2f} m", s)
    cx, lx, y = float(f["centre"][0]), float(f["load_x"]), top + 3.5 * s
    ax.plot([cx, cx], [top, top + 7.5 * s], ls="--", lw=0.8, color="black")
    _dimension_arrow(ax, cx, lx, y)
    ax.text(min(cx, lx) - 0.5 * s, y, f"e = {lx - cx:.3f} m", ha="right", va="center", fontsize=8)
    ax.text(
        lx + 0.6 * s,
        top + 6 * s,
        f"|F| = {abs(f['force']):.2E} N/m",
        color="#c00000",
        fontsize=9,
        ha="left",
        va="center",
    )


def _gravity(ax, run, s: float) -> None:
    gx, gy = run.nodes[:, 0].max() - 2 * s, run.nodes[:, 1].max()
    ax.add_patch(
        FancyArrowPatch(
            (gx, gy), (gx, gy - 5 * s), arrowstyle="-|>", mutation_scale=12, color="black"
        )
    )
    ax.text(
        gx - 0.6 * s,
        gy - 2.5 * s,
        rf"g, $\rho_0$ = {run.rho:.3g} kg/m$^3$",
        ha="right",
        va="center",
        fontsize=8,
    )


def plot_mesh_bc(run):
    """Fig. 6: undeformed mesh, fixed bottom, roller sides, footing and its eccentric force."""
    X = run.nodes
    s = _size(run)
    fig, ax = plt.subplots(figsize=(11, 5.2))
    ax.add_collection(
        _mesh_collection(X, run.cells, facecolors="#f3efe4", edgecolors=MESH_EDGE, linewidths=0.6)
    )
    bottom = np.asarray(run.boundary["bottom"], dtype=int)
    _ground(ax, X[bottom, 0].min(), X[bottom, 0].max(), X[bottom, 1].min(), s)
    for p in X[bottom]:
        _fixed(ax, p, s)
    _walls(ax, run, s)
    draw_footing(ax, run, X, s)
    top = X[np.asarray(run.boundary["footing"], dtype=int), 1].max() + 0.9 * s
    _footing_annotations(ax, run, top, s)
    _gravity(ax, run, s)
    ax.set_xlim(X[:, 0].min() - 4 * s, X[:, 0].max() + 4 * s)
    ax.set_ylim(X[:, 1].min() - 3 * s, top + 13 * s)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(
        f"Undeformed mesh: {len(run.cells)} Q1 elements, 2x2 Gauss points each; "
        "bottom fixed, sides on vertical rollers",
        fontsize=10,
    )
    return fig


def magnification(run, u: np.ndarray) -> float:
    """Displacement scale for deformed plots: 1 (true scale) when the largest
    displacement is at least 1 % of the mesh size, else a round factor that
    makes it about 5 %."""
    size = float(np.max(np.ptp(run.nodes, axis=0)))
    umax = float(np.max(np.linalg.norm(u, axis=1)))
    if umax == 0.0 or umax >= 0.01 * size:
        return 1.0
    raw = 0.05 * size / umax
    decade = 10.0 ** np.floor(np.log10(raw))
    return float(next(m * decade for m in (5, 2, 1) if raw >= m * decade))


def gauss_patches(run, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split every element into four sub-quads, one per Gauss point.

    Returns sub-quad corners (ne, 4, 4, 2) in the configuration ``xy`` [m]
    and, for each, the Gauss-point index it shows (ne, 4).
    """
    from workflows.output.fields import local_coordinates, shape_functions

    quads = np.array(
        [
            [[-1, -1], [0, -1], [0, 0], [-1, 0]],
            [[0, -1], [1, -1], [1, 0], [0, 0]],
            [[0, 0], [1, 0], [1, 1], [0, 1]],
            [[-1, 0], [0, 0], [0, 1], [-1, 1]],
        ],
        float,
    )
    corners = xy[run.cells]
    patches = np.einsum("qca,eai->eqci", shape_functions(quads), corners)
    xi = local_coordinates(run.nodes[run.cells], np.asarray(run.gauss_points, float))
    centre = quads.mean(axis=1)  # (4 quads, 2)
    which = np.argmin(np.linalg.norm(xi[:, None, :, :] - centre[None, :, None, :], axis=-1), axis=2)
    return patches, which


def colour_norm(*fields: np.ndarray, scale: float = 1.0):
    """One colour scale for every von Mises panel: 0 to the largest value, square root.

    Nothing is clipped: the peak under the footing edge (several times the
    stress elsewhere) keeps its own colour, and the square-root scale keeps the
    rest of the slope readable.  ``scale`` divides the values (Pa -> kPa/MPa).
    """
    from matplotlib.colors import PowerNorm

    top = max(float(np.max(f)) for f in fields) / scale
    return PowerNorm(gamma=0.5, vmin=0.0, vmax=top if top > 0 else 1.0, clip=True)


def colour_ticks(top: float) -> list[float]:
    """Colour-bar ticks evenly spaced on the square-root scale, rounded to two digits,
    and the maximum ``top`` itself."""
    ticks = []
    for q in (0.2, 0.4, 0.6, 0.8):
        v = top * q * q
        decade = 10.0 ** (np.floor(np.log10(v)) - 1)
        ticks.append(float(np.round(v / decade) * decade))
    return [0.0, *ticks, top]


def label_offsets(xy: np.ndarray, radius: float, points: float = 9.0) -> np.ndarray:
    """Label offsets [pt]: straight up by ``2.4 points``, so that a label never sits on
    its point; labels of markers closer than ``radius`` [m] fan out left and right."""
    out = np.tile([0.0, 2.4 * points], (len(xy), 1))
    for k, p in enumerate(xy):
        near = [q for m, q in enumerate(xy) if m != k and np.linalg.norm(q - p) < radius]
        if near:
            dx = p[0] - np.mean(near, axis=0)[0]
            out[k, 0] = (1.6 * points) * (1.0 if dx >= 0 else -1.0)
    return out


def _mark_points(ax, run, step, pois, mag) -> list:
    """Hollow markers (the colour under them stays visible), labels above on a leader line."""
    from workflows.output.fields import gauss_displacement

    ug = gauss_displacement(run, step.displacement)
    xy = np.array([p.X + mag * ug[p.element, p.gauss] for p in pois])
    labels = []
    for p, x, off in zip(pois, xy, label_offsets(xy, 4 * _size(run)), strict=True):
        ax.plot(*x, "o", ms=6, mfc="none", mec="white", mew=2.2, zorder=6)
        ax.plot(*x, "o", ms=6, mfc="none", mec="black", mew=1.0, zorder=6)
        labels.append(
            ax.annotate(
                p.label,
                x,
                xytext=off,
                textcoords="offset points",
                fontsize=10,
                fontweight="bold",
                color="white",
                zorder=7,
                ha="center",
                va="bottom",
                bbox={"boxstyle": "round,pad=0.15", "fc": "black", "ec": "none"},
                arrowprops={"arrowstyle": "-", "lw": 0.8, "color": "black", "shrinkB": 4},
            )
        )
    return labels


def _mesh_lines(ax, run, xy) -> None:
    """Deformed mesh lines (white) over the undeformed mesh (dotted)."""
    ax.add_collection(
        _mesh_collection(
            xy, run.cells, facecolors="none", edgecolors="white", linewidths=0.25, alpha=0.6
        )
    )
    ax.add_collection(
        _mesh_collection(
            run.nodes,
            run.cells,
            facecolors="none",
            edgecolors="#999999",
            linewidths=0.4,
            linestyles=":",
        )
    )


def _mesh_frame(ax, run, step, xy, pois, mag) -> None:
    """Mesh lines, the footing, marked points and limits of a whole-slope panel."""
    _mesh_lines(ax, run, xy)
    draw_footing(ax, run, xy, _size(run))
    _mark_points(ax, run, step, pois, mag)
    s = _size(run)
    ax.set_xlim(xy[:, 0].min() - s, xy[:, 0].max() + s)
    ax.set_ylim(xy[:, 1].min() - s, xy[:, 1].max() + 10 * s)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _gauss_field(ax, run, xy, vm, norm, scale):
    """von Mises per Gauss point: each element split into four patches, one per point."""
    patches, which = gauss_patches(run, xy)
    values = np.take_along_axis(vm, which, axis=1)
    coll = PolyCollection(
        patches.reshape(-1, 4, 2),
        array=values.reshape(-1) / scale,
        cmap="viridis",
        norm=norm,
        edgecolors="face",
        linewidths=0.2,
    )
    ax.add_collection(coll)
    return coll


def _nodal_field(ax, run, xy, nodal, norm, scale):
    """The L2-projected nodal field (docs/theory.md (29)), interpolated over each element."""
    cells = np.asarray(run.cells)
    triangles = np.concatenate([cells[:, [0, 1, 2]], cells[:, [0, 2, 3]]])
    return ax.tripcolor(
        xy[:, 0], xy[:, 1], triangles, nodal / scale, shading="gouraud", cmap="viridis", norm=norm
    )


def _zoom(ax, run, xy, centre, draw) -> None:
    """An inset (in the empty air right of the slope face) magnifying the field
    around ``centre`` [m]: the band under the footing edge."""
    inset = ax.inset_axes([0.655, 0.5, 0.34, 0.49])
    draw(inset)
    _mesh_lines(inset, run, xy)
    draw_footing(inset, run, xy, _size(run), arrow=False)
    inset.set_xlim(centre[0] - 7.0, centre[0] + 5.0)
    inset.set_ylim(centre[1] - 7.0, centre[1] + 2.0)
    inset.set_aspect("equal")
    inset.tick_params(labelsize=6, length=2, pad=1)
    ax.indicate_inset_zoom(inset, edgecolor="black", lw=0.8)


def _field_axes(ax, run, step, pois, mag, draw):
    """A whole-slope panel with ``draw(ax)`` as its field, and the zoom inset."""
    xy = run.nodes + mag * np.asarray(step.displacement)
    coll = draw(ax)
    _mesh_frame(ax, run, step, xy, pois, mag)
    from workflows.output.fields import gauss_displacement

    a = pois[0]  # A: the most compressed point under the footing
    centre = a.X + mag * gauss_displacement(run, step.displacement)[a.element, a.gauss]
    _zoom(ax, run, xy, centre, draw)
    return coll


def _round_down(value: float) -> float:
    """The largest 1, 2 or 5 times a power of ten not above ``value``."""
    decade = 10.0 ** np.floor(np.log10(value))
    return float(next(m * decade for m in (5, 2, 1) if value >= m * decade))


def _panel_limits(rve, Fs) -> float:
    """Half-width [m] that holds every deformed cell, centred on its centre."""
    from workflows.output.rve_plot import cell_polygon

    half = 0.0
    for F in Fs:
        poly = cell_polygon(np.asarray(F) @ rve.cell)
        half = max(half, float(np.max(np.abs(poly - poly.mean(axis=0)))))
    return 1.04 * half


def line_width_scale(fig, ax, rve, half: float, cap: float = 3.0) -> float:
    """Line width [pt] of the largest force: 0.4 mean particle diameters on
    screen, at most ``cap``, so that force chains stay apart in dense RVEs."""
    width_pt = ax.get_position().width * fig.get_figwidth() * 72.0
    diameter_pt = 2.0 * float(np.mean(rve.radii)) * width_pt / (2.0 * half)
    return min(cap, 0.4 * diameter_pt)


def rotation_scale(panels) -> float | None:
    """The largest |theta| [rad] of the frictional panels' discs (one shade scale for all),
    None where no panel has rotations."""
    thetas = [np.abs(p["rotation"]).max(initial=0.0) for p in panels if "rotation" in p]
    return (max(thetas) or 1.0) if thetas else None


def _rve_panels(fig, axes, rve, panels, force_ref) -> float:
    """Draw the four RVE panels with one force scale and one length scale.

    Returns the line width [pt] that stands for ``force_ref``.
    """
    from matplotlib.ticker import FuncFormatter

    from workflows.output.rve_plot import cell_polygon, draw_rve

    half = _panel_limits(rve, [p["F"] for p in panels])
    max_width = line_width_scale(fig, axes[0], rve, half)
    rotation_ref = rotation_scale(panels)
    mm = FuncFormatter(lambda v, _: f"{1e3 * v:.0f}")
    for ax, p in zip(axes, panels, strict=True):
        drawn = p.get("rve", rve)  # relaxed: centres pulled back, F X' = F X + w
        draw_rve(
            ax, drawn, p["F"], p["contacts"], force_ref=force_ref, max_width=max_width,
            rotation=p.get("rotation"), rotation_ref=rotation_ref,
        )  # fmt: skip
        c = cell_polygon(np.asarray(p["F"]) @ rve.cell).mean(axis=0)
        ax.set_xlim(c[0] - half, c[0] + half)
        ax.set_ylim(c[1] - half, c[1] + half)
        ax.xaxis.set_major_formatter(mm)
        ax.yaxis.set_major_formatter(mm)
        ax.tick_params(labelsize=7)
        ax.set_xlabel("x [mm]", fontsize=8)
        ax.set_title(p["title"], fontsize=8.5)
    axes[0].set_ylabel("y [mm]", fontsize=8)
    return max_width


def plot_von_mises(run, step, vm, pois, rve, panels):
    """Fig. 7: deformed mesh coloured by von Mises stress with four RVE panels.

    Parameters
    ----------
    vm : ndarray (ne, 4)
        von Mises Cauchy stress per Gauss point [Pa].
    pois : list of PointOfInterest
        The four Gauss points, marked A..D on the mesh.
    panels : list of dict
        Per point: "F" (2, 2), "contacts" (ContactSet), "title" (str); "rve" where
        drawn from a committed relaxed state (centres X + F^-1 w, so discs at F X + w).
    """
    from matplotlib.lines import Line2D

    from workflows.output.fields import nodal_projection

    mag = magnification(run, step.displacement)
    nodal = nodal_projection(run, vm)
    scale, unit = 1e3, "kPa"  # as in the RVE panel titles and report.md
    norm = colour_norm(vm, scale=scale)
    fig = plt.figure(figsize=(15, 8.6))
    gs = fig.add_gridspec(
        2, 4, height_ratios=[1.15, 1.0], hspace=0.22, wspace=0.25, top=0.95, bottom=0.11
    )
    ax = fig.add_subplot(gs[0, :2])
    ax_nodal = fig.add_subplot(gs[0, 2:])
    xy = run.nodes + mag * np.asarray(step.displacement)
    coll = _field_axes(
        ax, run, step, pois, mag, lambda a: _gauss_field(a, run, xy, vm, norm, scale)
    )
    _field_axes(
        ax_nodal, run, step, pois, mag, lambda a: _nodal_field(a, run, xy, nodal, norm, scale)
    )
    ax.set_title("per Gauss point (the values the solver uses)", fontsize=9)
    ax_nodal.set_title(
        f"L2-projected to the nodes (range {nodal.min() / scale:.0f} to "
        f"{nodal.max() / scale:.0f} {unit}; below 0 drawn as 0)",
        fontsize=9,
    )
    bar = fig.colorbar(coll, ax=[ax, ax_nodal], shrink=0.9, pad=0.01, fraction=0.03)
    bar.set_ticks(colour_ticks(norm.vmax))
    bar.set_label(f"von Mises Cauchy stress [{unit}]\n(square-root scale, 0 to the maximum "
                  f"{np.max(vm) / scale:.0f} {unit})")  # fmt: skip
    scale_text = "true scale" if mag == 1.0 else f"displacements magnified x{mag:g}"
    fig.suptitle(
        f"Step {step.index} (load factor {step.load_factor:.3g}): von Mises stress on the "
        f"deformed mesh ({scale_text}; dotted: undeformed)",
        fontsize=11,
        y=0.99,
    )
    axes = [fig.add_subplot(gs[1, k]) for k in range(4)]
    forces = [np.linalg.norm(p["contacts"].force, axis=1) for p in panels]
    force_ref = max([float(f.max()) for f in forces if len(f)] or [1.0])
    max_width = _rve_panels(fig, axes, rve, panels, force_ref)
    f_leg = _round_down(force_ref)
    handles = [
        Line2D([], [], color="#8b0000", lw=max_width * f_leg / force_ref * k)
        for k in (0.2, 0.5, 1.0)
    ]
    labels = [f"{f_leg * k:.4g} N/m" for k in (0.2, 0.5, 1.0)]
    committed = all("rve" in p for p in panels)  # relaxed: drawn from the committed states
    frictional = rotation_scale(panels)
    extra = ""
    if frictional is not None:
        from workflows.output.rve_plot import SLIDING_COLOUR

        handles.append(Line2D([], [], color=SLIDING_COLOUR, lw=max_width * 0.5))
        slides = sum(int(np.sum(p["contacts"].sliding)) for p in panels
                     if p["contacts"].sliding is not None)  # fmt: skip
        labels.append(f"sliding ({slides} in the four)")
        extra = (f"; discs shaded by rotation since the start (blue clockwise, red "
                 f"counter-clockwise, full at {1e3 * frictional:.3g} mrad)")  # fmt: skip
    fig.legend(
        handles,
        labels,
        loc="upper center",
        ncol=len(handles),
        fontsize=8,
        frameon=False,
        title="contact force |f| (line width, one scale for all four RVEs)"
        + ("; relaxed RVEs: each point's committed state, discs at F X + w" if committed else "")
        + extra,
        title_fontsize=8,
        bbox_to_anchor=(0.5, axes[0].get_position().y0 - 0.045),
    )
    return fig


def plot_newton(run, highlight: dict):
    """Relative energy norm per Newton iteration of every load step (semilog).

    ``highlight`` maps a label ("step 1", our numbering) to a StepData drawn in colour;
    the other steps are thin grey lines.
    """
    fig, ax = plt.subplots(figsize=(7, 4.6))
    for st in run.steps:
        e = np.asarray(st.energy_norm, float)
        ax.semilogy(np.arange(1, len(e) + 1), np.where(e > 0, e, np.nan), color="#c8c8c8", lw=0.8)
    from workflows.scenes.slope.tables import index_to_paper_step, paper_energy_norm

    for label, st in highlight.items():
        e = np.asarray(st.energy_norm, float)
        name = f"{label} (paper's step {index_to_paper_step(st.index)})"
        (line,) = ax.semilogy(
            np.arange(1, len(e) + 1), np.where(e > 0, e, np.nan), "o-", ms=4, lw=1.4, label=name
        )
        paper = paper_energy_norm(label)
        if paper is not None:
            ax.semilogy(np.arange(1, len(paper) + 1), paper, "--", lw=0.9, color=line.get_color())
    ax.plot([], [], color="#c8c8c8", lw=0.8, label="all other steps")
    ax.plot([], [], "--", color="black", lw=0.9, label="paper, Table 2")
    ax.set_xlabel("Newton iteration k")
    ax.set_ylabel(r"relative energy norm $e_k = |\Delta u_k \cdot R_k| / |\Delta u_1 \cdot R_1|$")
    tol = (run.scene.get("solver") or {}).get("tolerance") if isinstance(run.scene, dict) else None
    if isinstance(tol, (int, float)) and tol > 0:
        ax.axhline(tol, color="black", lw=0.8, ls=":", label=f"tolerance {tol:.0e}")
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(
        "Newton convergence per load step (Table 2 steps in colour; dashed: paper)", fontsize=10
    )
    return fig
