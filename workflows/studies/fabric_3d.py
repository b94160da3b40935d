"""The contact fabric of a 3D RVE on the sphere (rve_gen/fabric.py): its numbers and the
figure of its normal density at F = I and after an affine isochoric axial compression.

Writes ``fabric_3d.json`` (per state: contacts, the fabric tensor Φ and its deviator
a = 15/2 (Φ - I/3), Bingham's S and p-value, the non-uniformity δ and δ_α) and
``fabric_3d.png`` (:func:`rve_gen.plots.plot_sphere_densities`, α = 20°).  The compressed
state is the RVE under ``F = diag(1 + e/2, 1 + e/2, 1 - e)``, e = ``strain`` (affine: the
contacts the native engine finds there, load-bearing ones only; the lateral contacts open,
new ones close along z), the anisotropic reference the isotropy check must flag.

Usage::

    python -m workflows.studies.fabric_3d RVE.h5 --out DIR [--strain 5e-4] [--dpi 200]
"""

from __future__ import annotations

import argparse

import numpy as np

from coupler.atomic_files import write_json
from coupler.rve import load_rve
from rve_gen.fabric import (
    ANGLES_DEG,
    fabric_deviator,
    fabric_tensor,
    isotropy_test,
    nonuniformity_sphere_per_angle,
)


def normals_at(rve, F, *, load_bearing: float = 1e-6) -> np.ndarray:
    """Unit normals of the load-bearing contacts of ``rve`` at the affine F (C, 3)."""
    from coupler.micro import make_engine

    with make_engine("native", rve) as engine:
        cs = engine.contacts(np.asarray(F, dtype=float))
    f = np.linalg.norm(cs.force, axis=1)
    return cs.normal[f > load_bearing * f.mean()]


def summary(normals: np.ndarray) -> dict:
    """Contacts, Φ, a, Bingham's S and p, δ_α and δ of a set of 3D normals."""
    S, p = isotropy_test(normals)
    per_angle = nonuniformity_sphere_per_angle(normals)
    return {
        "contacts": len(normals),
        "fabric_tensor": fabric_tensor(normals).tolist(),
        "fabric_deviator": fabric_deviator(normals).tolist(),
        "bingham_S": S,
        "bingham_p": p,
        "nonuniformity_per_angle": dict(zip(map(str, ANGLES_DEG), per_angle.tolist(), strict=True)),
        "nonuniformity": float(np.sqrt(np.mean(per_angle**2))),
    }


def main(argv=None) -> int:
    from coupler.provenance import file_sha256
    from rve_gen.plots import plot_sphere_densities

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rve")
    ap.add_argument("--out", required=True)
    ap.add_argument("--dpi", type=int, default=200, help="resolution of the PNG")
    ap.add_argument("--strain", type=float, default=5e-4, help="axial compression 1 - F_zz")
    args = ap.parse_args(argv)
    rve = load_rve(args.rve)
    if rve.dimension != 3:
        ap.error(f"{args.rve}: a {rve.dimension}D RVE; the fabric on the sphere needs 3D")
    from pathlib import Path

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    e = args.strain
    states = {"reference": np.eye(3), "compressed": np.diag([1 + 0.5 * e, 1 + 0.5 * e, 1 - e])}
    normals = {k: normals_at(rve, F) for k, F in states.items()}
    result = {k: summary(n) for k, n in normals.items()}
    panels = [
        (
            (
                f"{rve.n_particles} spheres at F = I"
                if name == "reference"
                else f"{rve.n_particles} spheres, F = diag(1 + e/2, 1 + e/2, 1 − e), e = {e:.3g}"
            )
            + f"\nC = {r['contacts']}, δ = {r['nonuniformity']:.3f}, "
            f"Bingham p = {r['bingham_p']:.2g}",
            normals[name],
        )
        for (name, F), r in zip(states.items(), result.values(), strict=True)
    ]
    plot_sphere_densities(panels, out / "fabric_3d.png", dpi=args.dpi)
    write_json(
        out / "fabric_3d.json",
        {"rve": str(args.rve), "sha256": file_sha256(args.rve), "strain": args.strain, **result},
    )
    print(f"wrote {out / 'fabric_3d.png'} and {out / 'fabric_3d.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
