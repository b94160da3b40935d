"""The paper's RVE sets (§4, Fig. 3): 5 RVEs each of 70, 350 and 700 discs, and the default RVE.

Files ``n{N}_{k}.h5`` (k = 0..per_size-1) with the seed ``set_seed(N, k) =
1000 N + k`` (7000..7004, 350000..350004, 700000..700004): deterministic,
distinct for every (N, k) and readable.  A file that already exists is
reused when it was made by this generator with the same N, seed,
distribution, kn and p0 (a cache: the sets are not regenerated on every
run).  ``sets.json`` lists the files, sizes, seeds, the non-uniformity of
every RVE (:mod:`rve_gen.fabric`) and the most uniform 700-disc RVE, which
becomes the default RVE of the macro runs (:func:`install_default_rve`).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from coupler.atomic_files import write_json
from coupler.errors import InputError
from coupler.provenance import file_sha256, provenance
from coupler.rve import RVE, load_rve, save_rve, user_default_rve_path
from rve_gen.fabric import anisotropy, nonuniformity, nonuniformity_per_angle, rve_normals
from rve_gen.packing import DEFAULT_KN, analyse_packing, default_p0, generate_rve, save_generated
from rve_gen.psd import QUARTZ_SAND

PAPER_SIZES = (70, 350, 700)
PER_SIZE = 5


def set_seed(n_particles: int, k: int) -> int:
    """Seed of the k-th RVE of N particles: ``1000 N + k``."""
    return 1000 * int(n_particles) + int(k)


def set_file_name(n_particles: int, k: int) -> str:
    return f"n{n_particles}_{k}.h5"


def _cached(path: Path, n: int, seed: int) -> RVE | None:
    """The RVE at ``path`` if it is this generator's output for (n, seed), else None."""
    if not path.is_file():
        return None
    try:
        rve = load_rve(path)
    except InputError:
        return None
    m = rve.metadata
    ok = (
        m.get("generator") == "rve_gen.packing"
        and m.get("seed") == seed
        and rve.n_particles == n
        and rve.dimension == 2
        and m.get("psd_name") == QUARTZ_SAND.name
        and np.array_equal(m.get("psd_passing_percent"), QUARTZ_SAND.passing_percent)
        and rve.kn == DEFAULT_KN
        and m.get("p0") == default_p0(DEFAULT_KN)
    )
    return rve if ok else None


def build_paper_sets(
    out_dir,
    sizes=PAPER_SIZES,
    per_size: int = PER_SIZE,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Generate (or reuse) the RVE sets, draw Figs. 2 and 3, write ``sets.json``.

    Returns
    -------
    dict
        The content of ``sets.json``: ``rves`` (file, size, seed, non-uniformity
        overall and per angle, fabric anisotropy, pressure, coordination number,
        rattlers, cached, time_taken_s), ``sizes``, ``per_size``, ``seed_rule``,
        ``most_uniform`` (file of the most uniform RVE of each size, by the
        scalar non-uniformity) and ``default_rve`` (that of the largest size).
    """
    from rve_gen.plots import plot_rve_sets, plot_sieve_curve

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda msg: None)
    records, entries = [], []
    for n in sizes:
        for k in range(per_size):
            rec, entry = _one_rve(out, n, k, say)
            records.append(rec)
            entries.append(entry)
    best = {
        n: min((r for r in records if r["size"] == n), key=lambda r: r["nonuniformity"])
        for n in sizes
    }
    default = best[max(sizes)]
    say(
        f"most uniform {max(sizes)}-disc RVE: {default['file']} "
        f"(non-uniformity {default['nonuniformity']:.4f})"
    )
    samples = {
        f"RVE {best[n]['file']} (N = {n})": load_rve(out / best[n]["file"]).radii for n in sizes
    }
    fig2 = plot_sieve_curve(QUARTZ_SAND, samples, out / "fig2_grain_size_distribution.png")
    fig3 = plot_rve_sets(entries, out / "fig3_rve_sets.png", highlight=default["file"])
    summary = {
        "sizes": list(sizes),
        "per_size": per_size,
        "seed_rule": "seed = 1000 N + k",
        "nonuniformity": "rve_gen.fabric.nonuniformity (RMS of 2πρ_α - 1 over "
        "α = 10, 20, 30 degrees; 0 = uniform)",
        "rves": records,
        "most_uniform": {str(n): best[n]["file"] for n in sizes},
        "default_rve": default["file"],
        "figures": [fig2.name, fig3.name],
        "provenance": provenance(),
    }
    write_json(out / "sets.json", summary)
    return summary


def _one_rve(out: Path, n: int, k: int, say) -> tuple[dict, dict]:
    seed, name = set_seed(n, k), set_file_name(n, k)
    path = out / name
    rve = _cached(path, n, seed)
    cached = rve is not None
    if cached:
        say(f"{name}: cached")
        elapsed = None
    else:
        say(f"{name}: generating (seed {seed})")
        start = time.perf_counter()
        rve = generate_rve(n, seed=seed)
        elapsed = time.perf_counter() - start
        save_generated(rve, path)
        rve = load_rve(path)
    normals = rve_normals(rve)
    info = analyse_packing(rve)
    a, theta_a = anisotropy(normals)
    rec = {
        "file": name,
        "sha256": file_sha256(path),
        "size": n,
        "seed": seed,
        "nonuniformity": nonuniformity(normals),
        "nonuniformity_per_angle": dict(
            zip(["10", "20", "30"], nonuniformity_per_angle(normals).tolist(), strict=True)
        ),
        "anisotropy": a,
        "anisotropy_direction_deg": float(np.degrees(theta_a)),
        "pressure": info["pressure"],
        "coordination_number": info["coordination_number"],
        "rattlers": info["rattlers"],
        "packing_fraction": rve.packing_fraction,
        "cached": cached,
        "time_taken_s": elapsed,
    }
    entry = {
        "rve": rve,
        "normals": normals,
        "rattlers": info["rattler_mask"],
        "label": name,
        "size": n,
        "nonuniformity": rec["nonuniformity"],
    }
    return rec, entry


def install_default_rve(sets_dir, target=None) -> Path:
    """Copy the most uniform RVE of ``sets.json`` to ``target``, with provenance.

    ``target`` defaults to the user's default RVE
    (:func:`coupler.rve.user_default_rve_path`, which RVE ``"default"`` reads
    before the shipped one); nothing is written into the installed package.

    The arrays are those of the set file, bit for bit; the metadata gains
    ``selected_from`` (file name), ``selection`` (the rule) and ``nonuniformity``.
    """
    sets_dir = Path(sets_dir)
    summary = json.loads((sets_dir / "sets.json").read_text())
    name = summary["default_rve"]
    rec = next(r for r in summary["rves"] if r["file"] == name)
    rve = load_rve(sets_dir / name)
    meta = dict(rve.metadata)
    meta.update(
        selected_from=name,
        nonuniformity=rec["nonuniformity"],
        selection=f"most uniform of the {summary['per_size']} RVEs of "
        f"{rec['size']} discs (smallest rve_gen.fabric.nonuniformity)",
    )
    meta.pop("source", None)
    target = user_default_rve_path() if target is None else Path(target)
    save_rve(RVE(rve.positions, rve.radii, rve.cell, rve.kn, meta), target)
    return target


__all__ = ["build_paper_sets", "install_default_rve", "set_file_name", "set_seed"]
