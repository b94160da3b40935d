"""The slope's own outputs on top of the generic writers (workflows/output/writer.py):

* ``mesh_bc.png`` (Fig. 6), ``von_mises.png`` (Fig. 7 with four RVE panels),
  ``newton.png`` (convergence plot);
* ``newton.csv``, ``newton.md``, ``table2.md`` (Table 2 layout, with the paper's);
* ``report.md`` and ``run.json`` with the comparison with the paper (§5).

Contact networks are computed for the four Gauss points of interest of Fig. 7
only (:func:`workflows.output.writer.contact_networks`).
"""

from __future__ import annotations

import numpy as np

from coupler.atomic_files import save_figure, write_text
from workflows.output.fields import von_mises_gauss
from workflows.output.writer import ALWAYS, SceneWriter, contact_networks, run_law, run_rve
from workflows.output.xdmf import xdmf_names
from workflows.scenes.slope import figures as figures_slope
from workflows.scenes.slope import tables as slope_tables
from workflows.scenes.slope.points import points_of_interest
from workflows.scenes.slope.report import report_markdown, run_json

FIGURES = ("von_mises.png", "mesh_bc.png", "newton.png")
TABLES = ("newton.csv", "newton.md", "table2.md")


def _panel_title(p, count: int, vm: float, F) -> str:
    J = float(np.linalg.det(F))
    return (
        f"{p.label}: {p.reason}\nX = ({p.X[0]:.2f}, {p.X[1]:.2f}) m, J = {J:.3f}\n"
        f"{count} contacts, " + rf"$\sigma_{{vM}}$ = {vm / 1e3:.4g} kPa"
    )


def rve_panels(run, step, pois, engine_factory) -> tuple:
    """Contact sets of the four Gauss points of interest (one engine, one F each; a
    relaxed run's: each point's committed state, ``workflows.output.writer.contact_networks``).

    Returns the RVE and, per point, a dict with "F", "contacts" (ContactSet),
    "count" (contacts of the set), "count_run" (StepData.contacts there),
    "von_mises" and the panel "title" (and "rve", the relaxed positions, where drawn
    from a committed state).
    """
    vm = von_mises_gauss(step)
    points = [(p.element, p.gauss) for p in pois]
    rve, panels = contact_networks(step, points, engine_factory, rve=run_rve(run), law=run_law(run))
    for p, panel in zip(pois, panels, strict=True):
        panel["von_mises"] = float(vm[p.element, p.gauss])
        panel["title"] = _panel_title(p, panel["count"], vm[p.element, p.gauss], panel["F"])
    return rve, panels


class SlopeWriter(SceneWriter):
    """Figures 6-7, the Newton and Table 2 tables and the slope's report."""

    names = FIGURES + TABLES

    def write(self, out, run, engine_factory, note, wanted) -> dict:
        for name, text in (
            ("newton.csv", slope_tables.newton_csv),
            ("newton.md", slope_tables.newton_markdown),
            ("table2.md", slope_tables.table2_markdown),
        ):
            if wanted(name):
                note(write_text(out / name, text(run)))
        step = run.steps[-1]
        pois = points_of_interest(run, step)
        keep = ("count", "count_run", "von_mises")
        if not wanted("von_mises.png"):  # no networks computed: the report lists the points
            vm = von_mises_gauss(step)
            counts = [int(step.contacts[p.element, p.gauss]) for p in pois]
            return {
                "points": [
                    {**p.__dict__, "count": c, "count_run": c,
                     "von_mises": float(vm[p.element, p.gauss])}
                    for p, c in zip(pois, counts, strict=True)
                ]
            }  # fmt: skip
        rve, panels = rve_panels(run, step, pois, engine_factory)
        fig = figures_slope.plot_von_mises(run, step, von_mises_gauss(step), pois, rve, panels)
        note(save_figure(fig, out / "von_mises.png", dpi=200))
        if wanted("mesh_bc.png"):
            note(save_figure(figures_slope.plot_mesh_bc(run), out / "mesh_bc.png", dpi=200))
        if wanted("newton.png"):
            fig = figures_slope.plot_newton(run, slope_tables.table2_steps(run))
            note(save_figure(fig, out / "newton.png"))
        ended_early = run.failure is not None or run.stopped is not None
        if ended_early and any(st.micro is not None for st in run.steps):
            from workflows.scenes.slope.mechanism import plot_mechanism

            note(save_figure(plot_mechanism(run), out / "mechanism.png", dpi=150))
        points = [
            {**p.__dict__, **{k: q[k] for k in keep}} for p, q in zip(pois, panels, strict=True)
        ]
        return {"points": points}

    def drawn_points(self, run) -> list[tuple[int, int]]:
        """Fig. 7's four points of interest, chosen at the last step."""
        return [(p.element, p.gauss) for p in points_of_interest(run, run.steps[-1])]

    def report(self, run, extras, output_time) -> str:
        return report_markdown(run, extras["points"], output_time)

    def run_json(self, run, extras, output_time) -> str:
        return run_json(run, extras["points"], output_time)


OUTPUT_NAMES = ALWAYS + xdmf_names("slope") + SlopeWriter.names
"""The files of a slope run folder (``write_all`` writes exactly these)."""
