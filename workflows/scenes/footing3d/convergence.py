"""The load-settlement curves of several 3D footing runs in one figure (mesh convergence,
docs/3d.md)::

    python -m workflows.scenes.footing3d.convergence OUT.png RUN_FOLDER [RUN_FOLDER ...]

Each folder is a finished ``twoscale run footing3d --out`` folder (its
``load_settlement.csv`` and ``run.json``).
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

from coupler.atomic_files import save_figure
from workflows.scenes.footing3d.figures import plot_load_settlement


def read_curve(folder) -> tuple[str, list, list, float]:
    """(label, settlement [m], force [N], footing width B [m]) of a run folder."""
    folder = Path(folder)
    with open(folder / "load_settlement.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    run = json.loads((folder / "run.json").read_text())
    mesh = run["scene"]["mesh"]
    c, r = mesh["columns"], mesh["rows"]
    label = f"{run['parameters']['elements']} hexahedra ({c} x {c} x {r}, a quarter)"
    s = [float(r["settlement_m"]) for r in rows]
    Q = [float(r["force_N"]) for r in rows]
    return label, s, Q, float(run["scene"]["footing"]["width"])


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) < 2:
        print(__doc__.strip().splitlines()[-3].strip(), file=sys.stderr)
        return 2
    curves = [read_curve(d) for d in argv[1:]]
    fig = plot_load_settlement([c[:3] for c in curves], width=curves[0][3],
                               title="square footing on 3D ground: mesh convergence")  # fmt: skip
    save_figure(fig, argv[0])
    return 0


if __name__ == "__main__":
    sys.exit(main())
