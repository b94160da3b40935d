"""Does a uniform contact normal density mean an isotropic response?  A test of the paper's claim.

The paper judges an RVE representative by the uniformity of its contact normal
density (docs/theory.md (26)-(27)) and reads a uniform density as an isotropic
response.  For every RVE of a set folder this module measures the
non-uniformity δ, the fabric anisotropy a (docs/theory.md §6) and four
mechanical anisotropies of the affine response (native engine):

* ``stiffness``: directional stiffness at F = I, ``E(φ) = n_i n_J n_k n_L A_iJkL``
  with n = (cos φ, sin φ), as (max - min) / mean over φ (0 for an isotropic A;
  the triangular lattice gives 0, a square lattice does not, tested);
* ``shear``: the same for ``G(φ) = n_i t_J n_k t_L A_iJkL``, t ⊥ n;
* ``compression``: |σ11(F11 = 0.9) - σ22(F22 = 0.9)| / their mean magnitude: the
  paper's two uniaxial tests at 10 % compared;
* ``initial``: (σ_max - σ_min) / p of the RVE's initial stress σ(I) (p = -tr σ / 2).

and Spearman's rank correlation of δ (and of a) with each, within every set
size and over all RVEs.  ``python -m workflows.studies.isotropy SETS_DIR [--out FILE]``
prints (and writes) the Markdown tables.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import numpy as np

#: directions of the directional moduli (0.5° apart over a half turn; E(φ + π) = E(φ))
PHI = np.linspace(0.0, np.pi, 360, endpoint=False)
COMPRESSION = 0.9  #: F11 (resp. F22) of the compared uniaxial compressions
MEASURES = ("stiffness", "shear", "compression", "initial")
_NAME = re.compile(r"n(\d+)_(\d+)\.h5$")


def directional_moduli(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``E(φ)`` and ``G(φ)`` [Pa] of a 2D tangent ``A[i, J, k, L]`` over :data:`PHI`."""
    n = np.stack([np.cos(PHI), np.sin(PHI)], axis=1)
    t = np.stack([-np.sin(PHI), np.cos(PHI)], axis=1)
    E = np.einsum("pi,pj,pk,pl,ijkl->p", n, n, n, n, A)
    G = np.einsum("pi,pj,pk,pl,ijkl->p", n, t, n, t, A)
    return E, G


def relative_range(values: np.ndarray) -> float:
    """(max - min) / |mean|."""
    values = np.asarray(values, dtype=float)
    return float(np.ptp(values) / abs(values.mean()))


def mechanical_anisotropy(engine) -> dict:
    """The four measures of the module docstring for one RVE's engine."""
    from coupler.tensors import cauchy_from_first_piola

    c = COMPRESSION
    F = np.array([np.eye(2), np.diag([c, 1.0]), np.diag([1.0, c])])
    res = engine.evaluate(F, tangent=True)
    sigma = cauchy_from_first_piola(F, res.first_piola)
    E, G = directional_moduli(res.tangent[0])
    s0 = np.linalg.eigvalsh(0.5 * (sigma[0] + sigma[0].T))
    s11, s22 = sigma[1][0, 0], sigma[2][1, 1]
    return {
        "stiffness": relative_range(E),
        "shear": relative_range(G),
        "compression": float(abs(s11 - s22) / (0.5 * abs(s11 + s22))),
        "initial": float((s0[-1] - s0[0]) / (-0.5 * np.trace(sigma[0]))),
    }


def rve_rows(sets_dir) -> list[dict]:
    """One row per RVE file ``n<N>_<k>.h5`` of ``sets_dir``: size, δ, a and the measures."""
    from coupler.micro import make_engine
    from coupler.rve import load_rve
    from rve_gen.fabric import anisotropy, nonuniformity, rve_normals

    files = sorted(
        (p for p in Path(sets_dir).iterdir() if _NAME.search(p.name)),
        key=lambda p: tuple(int(g) for g in _NAME.search(p.name).groups()),
    )
    rows = []
    for path in files:
        rve = load_rve(path)
        normals = rve_normals(rve)
        with make_engine("native", rve) as engine:
            measures = mechanical_anisotropy(engine)
        rows.append(
            {
                "file": path.name,
                "size": rve.n_particles,
                "nonuniformity": nonuniformity(normals),
                "fabric_anisotropy": anisotropy(normals)[0],
                **measures,
            }
        )
    return rows


def spearman(x, y) -> float:
    """Spearman's rank correlation (NaN for fewer than three pairs)."""
    from scipy.stats import spearmanr

    if len(x) < 3:
        return float("nan")
    return float(spearmanr(x, y).statistic)


def correlations(rows: list[dict], predictor: str) -> dict:
    """``{group: {measure: rho}}``: rank correlation of ``predictor`` with each measure,
    per set size and over all RVEs ("all")."""
    groups = {f"N = {n}": [r for r in rows if r["size"] == n] for n in _sizes(rows)}
    out = {
        name: {m: spearman([r[predictor] for r in g], [r[m] for r in g]) for m in MEASURES}
        for name, g in groups.items()
    }
    out["within sets, pooled"] = {
        m: _pooled_rank_correlation(groups, predictor, m) for m in MEASURES
    }
    out["all"] = {m: spearman([r[predictor] for r in rows], [r[m] for r in rows]) for m in MEASURES}
    return out


def _pooled_rank_correlation(groups: dict, predictor: str, measure: str) -> float:
    """Correlation of the ranks taken within each set, pooled over the sets: the
    within-set relation with the sets' size trend removed."""
    from scipy.stats import rankdata

    x, y = [], []
    for g in groups.values():
        if len(g) >= 2:
            x += list(rankdata([r[predictor] for r in g]) - (len(g) + 1) / 2)
            y += list(rankdata([r[measure] for r in g]) - (len(g) + 1) / 2)
    if len(x) < 3:
        return float("nan")
    return float(np.corrcoef(x, y)[0, 1])


def _sizes(rows) -> list[int]:
    return sorted({r["size"] for r in rows})


def _table(head, body) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + [
        "| " + " | ".join(cells) + " |" for cells in body
    ]


def markdown(rows: list[dict]) -> str:
    """Per-RVE values, set means, and the rank correlations of δ and of a."""
    pct = ("stiffness", "shear", "compression", "initial")
    lines = ["Per RVE (anisotropies in %):", ""]
    lines += _table(
        ["RVE", "δ", "fabric a [%]", *[f"{m} [%]" for m in pct]],
        [
            [r["file"], f"{r['nonuniformity']:.3f}", f"{100 * r['fabric_anisotropy']:.2f}"]
            + [f"{100 * r[m]:.2f}" for m in pct]
            for r in rows
        ],
    )
    lines += ["", "Set means:", ""]
    lines += _table(
        ["N", "RVEs", "δ", "fabric a [%]", *[f"{m} [%]" for m in pct]],
        [
            [str(n), str(len(g)), f"{np.mean([r['nonuniformity'] for r in g]):.3f}"]
            + [f"{100 * np.mean([r[k] for r in g]):.2f}" for k in ("fabric_anisotropy", *pct)]
            for n in _sizes(rows)
            for g in [[r for r in rows if r["size"] == n]]
        ],
    )
    for predictor, label in (("nonuniformity", "δ"), ("fabric_anisotropy", "fabric a")):
        lines += ["", f"Spearman rank correlation of {label} with each anisotropy:", ""]
        lines += _table(
            ["RVEs", *MEASURES],
            [
                [name, *[f"{rho:+.2f}" for rho in corr.values()]]
                for name, corr in correlations(rows, predictor).items()
            ],
        )
    lines += [
        "",
        "Critical |ρ| for a two-sided 5 % test (Spearman): 1.00 for 5 RVEs, 0.52 for 15. "
        "'within sets, pooled': the ranks within each set, pooled (the size trend removed); "
        "'all' mixes sizes, where δ and every anisotropy fall with N together.",
    ]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m workflows.studies.isotropy", description=__doc__)
    p.add_argument("sets", help="folder of RVE files n<N>_<k>.h5 (e.g. out/rve_study/sets)")
    p.add_argument("--out", help="also write the tables to this Markdown file")
    args = p.parse_args(argv)
    if not Path(args.sets).is_dir():
        print(f"error: {args.sets}: no such folder", file=sys.stderr)
        return 2
    rows = rve_rows(args.sets)
    if not rows:
        print(f"error: {args.sets}: no RVE files n<N>_<k>.h5", file=sys.stderr)
        return 2
    text = markdown(rows)
    print(text, end="")
    if args.out:
        from coupler.atomic_files import write_text

        write_text(args.out, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
