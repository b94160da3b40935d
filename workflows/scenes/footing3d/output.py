"""The 3D footing scene's own outputs (a :class:`workflows.output.writer.SceneWriter`),
besides the generic results.h5, XDMF series, report.md and run.json of every scene:

* ``load_settlement.csv``: per step (0 = the reference state), the settlement [m], the
  footing's force Q [N] (the whole footing, above the surcharge's) and Q / B^2 [Pa];
* ``footing3d.png``: Q / B^2 against the settlement.
"""

from __future__ import annotations

import csv
import io

import numpy as np

from coupler.atomic_files import save_figure, write_text
from workflows.output.writer import SceneWriter
from workflows.scenes.footing3d.figures import plot_load_settlement
from workflows.scenes.footing3d.problem import FOOTING, SETTLEMENT, footing_force


def load_settlement(run) -> tuple[np.ndarray, np.ndarray]:
    """(settlement (n + 1,) [m], force (n + 1,) [N]) of the run's converged steps, from 0."""
    nodes = np.asarray(run.boundary[FOOTING])
    total = float(run.scene["footing"]["settlement"])
    steps = [s for s in run.steps if not s.limit_state]
    s = [0.0] + [total * float(st.load[SETTLEMENT]) for st in steps]
    Q = [0.0] + [footing_force(st.reactions, nodes) for st in steps]
    return np.array(s), np.array(Q)


def curve_csv(s, Q, width: float) -> str:
    """The text of load_settlement.csv."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["step", "settlement_m", "force_N", "pressure_Pa"])
    for k, (sk, Qk) in enumerate(zip(s, Q, strict=True)):
        w.writerow([k, repr(float(sk)), repr(float(Qk)), repr(float(Qk / width**2))])
    return buf.getvalue()


class Footing3DWriter(SceneWriter):
    """load_settlement.csv and footing3d.png of a run."""

    summary_key = "footing3d"
    title = "Square footing on 3D ground"
    names = ("load_settlement.csv", "footing3d.png")

    def write(self, out, run, engine_factory, note, wanted) -> dict:
        B = float(run.scene["footing"]["width"])
        s, Q = load_settlement(run)
        if wanted("load_settlement.csv"):
            note(write_text(out / "load_settlement.csv", curve_csv(s, Q, B)))
        if wanted("footing3d.png"):
            mesh = run.scene["mesh"]
            c, r = mesh["columns"], mesh["rows"]
            label = f"{len(run.cells)} hexahedra ({c} x {c} x {r}, a quarter), {run.engine}"
            note(save_figure(plot_load_settlement([(label, s, Q)], width=B), out / "footing3d.png"))
        return {"footing3d": {"settlement": s.tolist(), "force": Q.tolist(), "width": B}}

    def summary_lines(self, summary) -> list[str]:
        s, Q, B = summary["settlement"], summary["force"], summary["width"]
        return [
            "## Load-settlement",
            "",
            f"- final settlement {1e3 * s[-1]:.4g} mm: footing force Q = {Q[-1]:.4g} N above "
            f"the surcharge's, Q / B² = {Q[-1] / B**2 / 1e3:.4g} kPa (B = {B:g} m); the whole "
            "footing (four times the meshed quarter's)",
            "",
        ]
