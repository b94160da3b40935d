"""Figures of the RVE generation: the grain size distribution (Fig. 2) and the RVE sets (Fig. 3).

Matplotlib only, with the non-interactive Agg backend; every figure is
written atomically (temporary file, then rename).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from coupler import atomic_files as atomic
from coupler.rve import RVE
from rve_gen.fabric import ANGLES_DEG, density
from rve_gen.psd import SieveCurve, sample_passing

#: the paper's colours of the angles of influence 10°, 20°, 30° (Fig. 3)
ANGLE_COLOURS = ("black", "tab:blue", "tab:red")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | os.PathLike, dpi: int = 200) -> Path:
    """Write a figure atomically (PNG unless the suffix says otherwise)."""
    return atomic.save_figure(fig, path, dpi=dpi, metadata={"Software": None})


def plot_sieve_curve(curve: SieveCurve, samples: dict[str, np.ndarray], path) -> Path:
    """Fig. 2: mass percent passing over mesh aperture, with sampled RVEs' own curves.

    Parameters
    ----------
    samples : dict
        Label -> radii [m] of an RVE; each is drawn as the step curve of its
        area-weighted percent passing (2D: area = mass per unit thickness).
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    a = curve.aperture_mm
    grid = np.geomspace(a[0], a[-1], 600)
    ax.plot(
        grid,
        curve.passing(grid),
        color="0.7",
        lw=4.0,
        solid_capstyle="butt",
        label=f"sieve curve: {curve.name}",
    )
    ax.plot(a, curve.passing_percent, "o", color="black", ms=4, label="sieve points")
    colours = ["tab:red", "tab:blue", "tab:green", "tab:purple"]
    for k, (label, radii) in enumerate(samples.items()):
        ax.step(
            grid,
            sample_passing(radii, grid),
            where="post",
            lw=1.0,
            color=colours[k % len(colours)],
            label=label,
        )
    ax.set_xscale("log")
    ax.set_xlim(a[0] * 0.9, a[-1] * 1.1)
    ax.set_ylim(0.0, 100.0)
    ax.set_xlabel("mesh aperture = grain diameter D  [mm]")
    ax.set_ylabel("mass passing  [%]  (RVEs: area, 2D)")
    ax.set_xticks(a, [f"{v:g}" for v in a])
    ax.minorticks_off()
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(loc="upper left", fontsize=8, frameon=False)
    return save_figure(fig, path)


def draw_rve(ax, rve: RVE, *, rattlers: np.ndarray | None = None) -> None:
    """Discs to scale inside the periodic cell [mm]; discs crossing the edge drawn wrapped.

    Rattlers (optional boolean mask) are drawn hollow.
    """
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle, Polygon

    H = rve.cell * 1e3
    X, r = rve.positions * 1e3, rve.radii * 1e3
    rattlers = np.zeros(len(r), bool) if rattlers is None else rattlers
    cell = Polygon(
        [[0, 0], H[:, 0], H[:, 0] + H[:, 1], H[:, 1]],
        closed=True,
        fill=False,
        ec="black",
        lw=0.8,
        zorder=3,
    )
    corners = np.array([[0.0, 0.0], H[:, 0], H[:, 1], H[:, 0] + H[:, 1]])
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    discs, hollow = [], []
    for n in np.ndindex(3, 3):
        Y = X + H @ (np.array(n) - 1.0)
        near = np.all((Y + r[:, None] > lo) & (Y - r[:, None] < hi), axis=1)
        for k in np.nonzero(near)[0]:
            (hollow if rattlers[k] else discs).append(Circle(Y[k], r[k]))
    ax.add_patch(cell)  # first: a clip path needs the axes' transform
    for patches, style in (
        (discs, {"fc": "0.6", "ec": "0.15", "lw": 0.25}),
        (hollow, {"fc": "white", "ec": "0.3", "lw": 0.3}),
    ):
        coll = PatchCollection(patches, **style)
        ax.add_collection(coll)
        coll.set_clip_path(cell)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")


def draw_density(ax, normals: np.ndarray, angles_deg=ANGLES_DEG, *, rmax: float | None = None):
    """Rose of ``2π ρ_α(θ)`` (1 = isotropic, dashed) for each angle of influence, polar axes."""
    theta = np.linspace(0.0, 2.0 * np.pi, 721)
    for angle, colour in zip(angles_deg, ANGLE_COLOURS, strict=False):
        ax.plot(
            theta,
            2.0 * np.pi * density(normals, angle, theta),
            color=colour,
            lw=0.9,
            label=f"{angle:g}°",
        )
    ax.plot(theta, np.ones_like(theta), color="0.5", lw=0.6, ls="--")
    ax.set_ylim(0.0, rmax)
    top = ax.get_ylim()[1]
    ax.set_rticks([1.0, top])
    ax.set_yticklabels(["1", f"{top:.2g}"], fontsize=5)
    ax.set_rlabel_position(45.0)
    ax.set_xticks(np.radians([0, 90, 180, 270]), ["0°", "90°", "180°", "270°"])
    ax.tick_params(axis="x", labelsize=5, pad=-3)
    ax.grid(alpha=0.3)


def radial_limit(normal_sets, theta: np.ndarray) -> float:
    """Outer radius of every rose: 1.05 x the largest 2πρ_α of the smallest angle of influence."""
    return 1.05 * max(
        2.0 * np.pi * density(normals, ANGLES_DEG[0], theta).max() for normals in normal_sets
    )


def plot_rve_sets(
    entries: list[dict], path, *, highlight: str | None = None, dpi: int = 160
) -> Path:
    """Fig. 3: rows of RVEs (to scale, in their periodic cells) with their density roses.

    Parameters
    ----------
    entries : list of dict
        Each with ``rve`` (RVE), ``normals`` (C, 2), ``rattlers`` (N,) bool,
        ``label`` (str), ``size`` (int) and ``nonuniformity`` (float).
        One row pair (RVE, rose) per size, in order of first appearance.
    highlight : str, optional
        Label of the RVE to mark (the most uniform 700-particle RVE).
    """
    plt = _pyplot()
    sizes = list(dict.fromkeys(e["size"] for e in entries))
    cols = max(sum(e["size"] == s for e in entries) for s in sizes)
    theta = np.linspace(0.0, 2.0 * np.pi, 721)
    fig = plt.figure(figsize=(2.1 * cols, 4.6 * len(sizes)))
    grid = fig.add_gridspec(
        2 * len(sizes),
        cols,
        height_ratios=[1.0, 1.0] * len(sizes),
        hspace=0.3,
        wspace=0.3,
        top=0.95,
        bottom=0.03,
    )
    # one radial scale for every rose (the roughest 10° curve of all fits), so that the
    # trend between the rows (more particles, more uniform) shows
    rmax = radial_limit([e["normals"] for e in entries], theta)
    for row, size in enumerate(sizes):
        group = [e for e in entries if e["size"] == size]
        for col, e in enumerate(group):
            ax = fig.add_subplot(grid[2 * row, col])
            draw_rve(ax, e["rve"], rattlers=e["rattlers"])
            ax.tick_params(labelsize=6, pad=1)
            bold = e["label"] == highlight
            ax.set_title(
                f"{e['label']}  δ = {e['nonuniformity']:.3f}" + ("  ★" if bold else ""),
                fontsize=7,
                fontweight="bold" if bold else "normal",
                pad=3,
            )
            if col == 0:
                ax.set_ylabel(f"N = {size}\ny  [mm]", fontsize=7)
            ax.set_xlabel("x  [mm]", fontsize=6, labelpad=0)
            pax = fig.add_subplot(grid[2 * row + 1, col], projection="polar")
            draw_density(pax, e["normals"], rmax=rmax)
    handles = [plt.Line2D([], [], color=c, lw=1.2) for c in ANGLE_COLOURS]
    handles.append(plt.Line2D([], [], color="0.5", lw=0.8, ls="--"))
    fig.legend(
        handles,
        [f"angle of influence {a:g}°" for a in ANGLES_DEG] + ["isotropic (1)"],
        loc="lower center",
        ncol=4,
        fontsize=8,
        frameon=False,
        bbox_to_anchor=(0.5, 0.965),
    )
    fig.text(
        0.5,
        0.005,
        "roses: normalised contact normal density 2πρ_α(θ), one radial scale "
        "for all rows (circles at 1 and at the outer value); hollow discs: rattlers; "
        "δ: non-uniformity (rve_gen.fabric); ★ most uniform of the largest size",
        ha="center",
        fontsize=7,
    )
    return save_figure(fig, path, dpi=dpi)


def draw_sphere_density(ax, normals: np.ndarray, angle_deg: float, *, spread: float):
    """The contact normal density on the sphere, 4π ρ_α (1 = isotropic), in the Lambert
    azimuthal equal-area projection of the upper hemisphere seen from +z (``ax`` polar):
    the radius ``r = sqrt(1 - n_z)`` (equal areas on the sphere are equal areas on the
    disc; the rim r = 1 is the equator), the angle the azimuth of n.  Colours from
    ``1 - spread`` to ``1 + spread``; returns the mesh for a colour bar."""
    from rve_gen.fabric import sphere_density

    r = np.linspace(0.0, 1.0, 46)
    phi = np.linspace(0.0, 2.0 * np.pi, 145)
    rc, pc = 0.5 * (r[1:] + r[:-1]), 0.5 * (phi[1:] + phi[:-1])
    R, P = np.meshgrid(rc, pc, indexing="ij")
    z = 1.0 - R**2
    s = np.sqrt(1.0 - z**2)
    m = np.stack([s * np.cos(P), s * np.sin(P), z], axis=-1).reshape(-1, 3)
    rho = 4.0 * np.pi * sphere_density(normals, angle_deg, m).reshape(R.shape)
    mesh = ax.pcolormesh(
        phi, r, rho, cmap="RdBu_r", vmin=1.0 - spread, vmax=1.0 + spread, shading="flat"
    )
    ax.set_ylim(0.0, 1.0)
    # rings at the polar angles 30° and 60° from +z
    ax.set_yticks([np.sqrt(1.0 - np.cos(np.radians(a))) for a in (30.0, 60.0)])
    ax.set_yticklabels(["30°", "60°"], fontsize=7, color="0.3")
    ax.set_xticks(np.radians([0.0, 90.0, 180.0, 270.0]))
    ax.set_xticklabels(["+x", "+y", "−x", "−y"], fontsize=8)
    ax.grid(True, color="0.5", lw=0.4, alpha=0.6)
    return mesh


def plot_sphere_densities(panels, path, *, angle_deg: float = 20.0, dpi: int = 200) -> Path:
    """A row of contact normal densities on the sphere (:func:`draw_sphere_density`) with
    one colour scale, set by the roughest panel.

    Parameters
    ----------
    panels : list of (title, normals (C, 3))
    """
    from rve_gen.fabric import fibonacci_directions, sphere_density

    plt = _pyplot()
    grid = fibonacci_directions(4000)
    spread = max(
        float(np.abs(4.0 * np.pi * sphere_density(n, angle_deg, grid) - 1.0).max())
        for _, n in panels
    )
    spread = float(np.ceil(spread * 10.0) / 10.0)
    fig, axes = plt.subplots(
        1, len(panels), figsize=(4.6 * len(panels), 4.8), subplot_kw={"projection": "polar"}
    )
    axes = np.atleast_1d(axes)
    for ax, (title, n) in zip(axes, panels, strict=True):
        mesh = draw_sphere_density(ax, n, angle_deg, spread=spread)
        ax.set_title(title, fontsize=9, pad=14)
    bar = fig.colorbar(mesh, ax=list(axes), orientation="horizontal", fraction=0.05, pad=0.08)
    bar.set_label(
        f"contact normal density 4π ρ_α, α = {angle_deg:g}° (1 = isotropic); Lambert "
        "equal-area view of the upper hemisphere from +z, rim = equator",
        fontsize=8,
    )
    return save_figure(fig, path, dpi=dpi)
