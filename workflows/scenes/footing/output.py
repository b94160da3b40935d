"""The footing scene's own outputs (a :class:`workflows.output.writer.SceneWriter`), besides the
generic results.h5, XDMF series, report.md and run.json of every scene:

* ``load_settlement.csv``: per step (0 = the reference state), settlement [m], force
  [N/m] (both positive down), the footing's u_x [m] and theta [rad], and the
  force-controlled check's settlement where it ran;
* ``load_settlement.png``: the curve, with the check's points;
* ``deformed.png``: the deformed ground at the last converged step, von Mises stress.

The report adds the curve's end and the check's agreement; run.json carries them
under "footing".
"""

from __future__ import annotations

import csv
import io

import numpy as np

from coupler.atomic_files import save_figure, write_text
from workflows.output.writer import SceneWriter
from workflows.scenes.footing.figures import plot_deformed, plot_load_settlement
from workflows.scenes.footing.problem import BODY


def curve_csv(curve) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["step", "settlement", "force", "u_x", "theta", "check_settlement"])
    for k in range(len(curve.settlement)):
        check = ""
        if curve.check_motion is not None and k < len(curve.check_motion):
            check = repr(float(-curve.check_motion[k, 1]))
        values = (curve.settlement[k], curve.force[k], curve.motion[k, 0], curve.motion[k, 2])
        w.writerow([k, *(repr(float(v)) for v in values), check])
    return buf.getvalue()


def footing_lines(s: dict) -> list[str]:
    B = s["width"]
    lines = [
        "## Load and settlement",
        "",
        f"- footing B = {B:g} m, pole at ({s['pole'][0]:.4g}, {s['pole'][1]:.4g}) m",
        f"- final settlement {s['final_settlement']:.4g} m ({s['final_settlement'] / B:.3g} B) "
        f"under {s['final_force']:.4g} N/m (mean pressure {s['final_force'] / B:.4g} Pa)",
    ]
    if s["check_steps"] is not None:
        stop = (
            "" if s["check_failure"] is None else f", then stopped: {s['check_failure']['message']}"
        )
        lines.append(
            f"- force control through the reactions: {s['check_steps']} steps converged{stop}; "
            f"largest |q_force - q_displacement| / settlement = {s['agreement']:.3g}"
        )
    return lines + [""]


class FootingWriter(SceneWriter):
    """load_settlement.csv, load_settlement.png and deformed.png of a run's curve."""

    summary_key = "footing"
    title = "Rigid strip footing"
    names = ("load_settlement.csv", "load_settlement.png", "deformed.png")

    def __init__(self, curve=None):
        self.curve = curve

    def write(self, out, run, engine_factory, note, wanted) -> dict:
        c = self.curve
        if wanted("load_settlement.csv"):
            note(write_text(out / "load_settlement.csv", curve_csv(c)))
        if wanted("load_settlement.png"):
            check = None
            if c.check_motion is not None:
                check = (-c.check_motion[:, 1], c.force[: len(c.check_motion)])
            fig = plot_load_settlement(c.settlement, c.force, width=c.width, check=check)
            note(save_figure(fig, out / "load_settlement.png"))
        if wanted("deformed.png"):
            # the last converged step; a run whose first step failed: its limit state
            last = ([s for s in run.steps if not s.limit_state] or run.steps)[-1]
            settlement = -last.bodies[BODY][1]
            title = (f"deformed ground at settlement {settlement:.3g} m (step {last.index}, "
                     "true scale; footing base in red)")  # fmt: skip
            fig = plot_deformed(run.nodes, run.cells, last.displacement, last.F, last.P,
                                np.asarray(run.boundary[BODY]), title=title)  # fmt: skip
            note(save_figure(fig, out / "deformed.png"))
        return {"footing": c.summary()}

    def summary_lines(self, summary) -> list[str]:
        return footing_lines(summary)
