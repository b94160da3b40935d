"""The biaxial scene's own outputs (a :class:`workflows.output.writer.SceneWriter`), besides the
generic results.h5, XDMF series, report.md and run.json of every scene:

* ``curves.csv``: per step (0 = the reference state), the specimen's and the material
  point's axial and volumetric strain, p, q [Pa], q/p, and the spread of F over the
  Gauss points;
* ``biaxial.png``: q and the volumetric strain against the axial strain.

The report adds the patch test's two numbers; run.json carries them under "biaxial".
"""

from __future__ import annotations

import csv
import io

from coupler.atomic_files import save_figure, write_text
from workflows.output.writer import SceneWriter
from workflows.scenes.biaxial.analysis import analyse
from workflows.scenes.biaxial.figures import plot_biaxial

MEASURES = ("axial_strain", "volumetric_strain", "mean_stress", "deviatoric_stress",
            "stress_ratio")  # fmt: skip


def curves_csv(analysis) -> str:
    spec, point = analysis.specimen, analysis.point_measures
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["step"] + [f"specimen_{m}" for m in MEASURES] + [f"point_{m}" for m in MEASURES]
               + ["F_spread"])  # fmt: skip
    for k in range(len(analysis.F_mean)):
        row = [k] + [repr(float(getattr(spec, m)[k])) for m in MEASURES]
        if k < len(analysis.point.F):
            row += [repr(float(getattr(point, m)[k])) for m in MEASURES]
        else:
            row += [""] * len(MEASURES)
        w.writerow(row + [repr(float(analysis.spread[k]))])
    return buf.getvalue()


def homogeneity_lines(summary: dict) -> list[str]:
    p0 = summary["P0"]
    return [
        "## Homogeneity (the scene's patch test)",
        "",
        f"- P(I) of the RVE (the confining traction P(I) N): [[{p0[0][0]:.4g}, {p0[0][1]:.4g}], "
        f"[{p0[1][0]:.4g}, {p0[1][1]:.4g}]] Pa",
        f"- largest spread of F over the Gauss points: {summary['F_spread_max']:.3g}",
        "- largest |F_specimen - F_point| (mean F against the material point): "
        f"{summary['F_point_deviation']:.3g}",
        "",
        "Both are round-off where the RVE's response is mirror-symmetric in x (a lattice); "
        "a disordered RVE couples normal strain to shear stress, which frictionless platens "
        "cannot carry, so its specimen deforms slightly inhomogeneously (docs/scenes.md).",
        "",
    ]


class BiaxialWriter(SceneWriter):
    """curves.csv and biaxial.png of a finished :class:`BiaxialAnalysis`."""

    summary_key = "biaxial"
    title = "Biaxial compression"
    names = ("curves.csv", "biaxial.png")

    def __init__(self, analysis=None):
        self.analysis = analysis

    def write(self, out, run, engine_factory, note, wanted) -> dict:
        if self.analysis is None:  # a run handed to the writers without its analysis
            self.analysis = analyse(run, engine_factory)
        a = self.analysis
        if wanted("curves.csv"):
            note(write_text(out / "curves.csv", curves_csv(a)))
        if wanted("biaxial.png"):
            label = f"specimen ({run.engine}, {run.scene.get('solver', {}).get('kinematics')})"
            fig = plot_biaxial([(label, a.specimen), ("material point", a.point_measures)])
            note(save_figure(fig, out / "biaxial.png"))
        return {"biaxial": a.summary()}

    def summary_lines(self, summary) -> list[str]:
        return homogeneity_lines(summary)
