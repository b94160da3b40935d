"""``results.h5``: the full numerical record of a run, for every scene.

Layout::

    /mesh/nodes          (n, 2)        reference coordinates [m]
    /mesh/cells          (ne, 4) int   Q1 connectivity, counter-clockwise
    /mesh/gauss_points   (ne, 4, 2)    reference Gauss-point coordinates [m]
    /mesh/boundary/<name>  int         the mesh's named node sets (the slope: bottom, left,
                                       right, footing, surface)
    /index/step          (m,) int      load-step numbers k, in order (0 = the first)
    /index/load_factor   (m,)          the scene's progress factor of each step [-] (the
                                       slope: the footing load factor)
    /index/group         (m,) str      the group of each step under /steps
    /index/factors/<name> (m,)         every load factor of the schedule, per step [-]
    /steps/<kkk>         one group per load step k, zero-padded to sort as text
                         ("000", "001", ..., at least 3 digits); attrs index, load_factor,
                         limit_state (True: a failed step's last converged sub-increment),
                         load (JSON: every load factor of the step)
        displacement (n, 2) [m]; reactions (n, 2) [N/m]; external (n, 2) [N/m]
        load_factor () ; energy_norm (iterations,)
        <body> (3,) = u_x [m], u_y [m], theta [rad] of each rigid body (the slope: footing)
        <body>_load (3,) = Q_x, Q_y [N/m], M [N m/m] it transmits to the mesh
        F (ne, 4, 2, 2) ; P (ne, 4, 2, 2) [Pa] ; contacts (ne, 4) int
        von_mises (ne, 4) [Pa] ; cuts () ; wall_time () [s] ; crosscheck_deviation () (NaN: none)
    /rve                 the RVE the run used (its kn: the run's), embedded so that the
                         file is self-contained: positions, radii, cell, attrs kn, dimension
                         and the RVE's metadata (layout of coupler/rve.py)
    attrs (root): kind (the scene type), engine, rve_path (absolute, this machine), rve_name
        (package-relative for a shipped RVE), rve_sha256 (of the RVE file), the run's
        parameters (``Run.attributes``: kn [N/m^2]; the slope adds rho [kg/m^3], gravity
        [m/s^2], footing_*), scene (JSON), stages (JSON), bodies (JSON: the rigid-body names),
        versions (JSON) and version_<package>, provenance (JSON: git commit, argv, date,
        host; coupler/provenance.py), timings (JSON),
        attribute_units (JSON: the unit of each numeric root attribute),
        status ("completed", "FAILED" or "STOPPED") and failure (JSON: null, or where and
        why the run failed; workflows.run.runner.failure_record); stopped (JSON, only in
        a run stopped on purpose by a wall limit or a signal: workflows.run.runner.stop_record)

Relaxed RVEs add per step: rearranged (ne, 4) bool (jumped to another minimum in the
step, coupler/micro/state/rearrangements.py) and attr micro (JSON: the step's counts); on the
last converged step and the steps the scene names (``[output] states``,
workflows/run/state_steps.py) micro_state/<field>: the committed state of every Gauss point
(fluctuation (ne, 4, N, d) [m], rattler (ne, 4, N), contact_digest (ne, 4, 16), energy
(ne, 4) [Pa]; the contact set ``contacts`` as rows (sum C, 2 + d) with
``contacts@counts`` (ne, 4): coupler/micro/state.stack_states; every field the state
has, whatever its name).

Frictional runs add, at each step with committed states, for the Gauss points the scene
draws (the slope: Fig. 7's four points), networks/e<element>_g<gauss>/<field> (attrs
element, gauss): per contact i, j, image (C, 2), normal_force (C,) [N/m] (kn eps,
compression > 0), tangential_force (C,) [N/m] (kt xi along t, docs/theory.md (36)),
force (C, 2) [N/m] (on i from j), sliding (C,), dissipation (C,) [J/m] (the slider's work
in the step, >= 0); per disc rotation (N,) [rad] (workflows.output.writer.contact_records).

Every dataset carries its unit as the attribute ``units`` (docs/theory.md, Units;
"1" for dimensionless data and counts; a body's motion: "m,m,rad" per component).

A 3D run (hexahedra, docs/3d.md) has the same layout with d = 3 and 8 Gauss points per
cell: nodes (n, 3), cells (ne, 8) in scikit-fem's corner order, F and P (ne, 8, 3, 3);
its forces are in N (not N/m), kn in N/m, a body's motion (u_x, u_y, u_z, psi_x, psi_y,
psi_z) in "m,m,m,rad,rad,rad" and its load in "N,N,N,N m,N m,N m" (:data:`STEP_UNITS_3D`).

Written to a temporary file and renamed into place.
"""

from __future__ import annotations

import json

import numpy as np

from coupler.atomic_files import write_h5
from coupler.rve import read_rve_group, write_rve_group
from coupler.units import (
    JOULE_PER_METRE,
    METRE,
    NEWTON_PER_METRE,
    ONE,
    PA,
    RADIAN,
    SECOND,
    create_dataset,
    force_unit,
)
from workflows.output.fields import von_mises_gauss


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return str(obj)


def to_json(obj) -> str:
    """JSON text of a dict that may hold numpy values."""
    return json.dumps(obj, default=_json_default)


def step_key(index: int, last: int) -> str:
    """Name of step ``index``'s group: zero-padded to the width of ``last``, at least 3."""
    return f"{int(index):0{max(3, len(str(int(last))))}d}"


def _root_attrs(f, run) -> None:
    f.attrs["kind"] = run.kind
    f.attrs["engine"] = run.engine
    f.attrs["rve_path"] = str(run.rve_path)
    rve_info = run.provenance.get("rve", {})
    f.attrs["rve_name"] = str(rve_info.get("name", ""))
    f.attrs["rve_sha256"] = str(rve_info.get("sha256", ""))
    f.attrs["provenance"] = to_json(run.provenance)
    units = {}
    for key, (value, unit) in run.attributes().items():
        f.attrs[key] = value
        units[key] = unit
    f.attrs["scene"] = to_json(run.scene)
    f.attrs["stages"] = to_json(run.stages)
    f.attrs["bodies"] = to_json(sorted({b for st in run.steps for b in st.bodies}))
    f.attrs["outputs"] = to_json(run.outputs)
    f.attrs["versions"] = to_json(run.versions)
    f.attrs["timings"] = to_json(run.timings)
    f.attrs["status"] = run.status
    f.attrs["failure"] = to_json(run.failure)
    if run.stopped is not None:  # stopped on purpose (workflows/run/stop.py)
        f.attrs["stopped"] = to_json(run.stopped)
    for key, value in run.versions.items():
        f.attrs[f"version_{key}"] = str(value)
    f.attrs["attribute_units"] = to_json(units)


#: the unit of each per-step dataset (docs/theory.md, Units)
STEP_UNITS = {
    "displacement": METRE,
    "reactions": NEWTON_PER_METRE,
    "external": NEWTON_PER_METRE,
    "F": ONE,
    "P": PA,
    "contacts": ONE,
    "von_mises": PA,
    "load_factor": ONE,
    "energy_norm": ONE,
    "body": "m,m,rad",
    "body_load": "N/m,N/m,N m/m",
    "cuts": ONE,
    "wall_time": SECOND,
    "crosscheck_deviation": ONE,
}


#: :data:`STEP_UNITS` of a 3D run: forces in N, a body's six components
STEP_UNITS_3D = STEP_UNITS | {
    "reactions": force_unit(3),
    "external": force_unit(3),
    "body": "m,m,m,rad,rad,rad",
    "body_load": "N,N,N,N m,N m,N m",
}


#: the unit of each micro-state field (the others: "1")
STATE_UNITS = {"fluctuation": METRE, "energy": PA}


def _write_step(g, step) -> None:
    g.attrs["index"] = int(step.index)
    g.attrs["load_factor"] = float(step.load_factor)
    g.attrs["limit_state"] = bool(step.limit_state)
    g.attrs["load"] = to_json(step.load)
    dev = step.crosscheck_deviation
    data = {name: np.asarray(step.__dict__[name], dtype=float)
            for name in ("displacement", "reactions", "external", "F", "P")}  # fmt: skip
    data |= {
        "contacts": np.asarray(step.contacts, dtype=np.int64),
        "von_mises": von_mises_gauss(step),
        "load_factor": float(step.load_factor),
        "energy_norm": np.asarray(step.energy_norm, dtype=float),
        "cuts": int(step.cuts),
        "wall_time": float(step.wall_time),
        "crosscheck_deviation": np.nan if dev is None else float(dev),
    }
    units = STEP_UNITS_3D if np.shape(step.displacement)[-1] == 3 else STEP_UNITS
    for name, value in data.items():
        create_dataset(g, name, value, units[name])
    if step.rearranged is not None:  # relaxed RVEs (coupler/micro/state/rearrangements.py)
        create_dataset(g, "rearranged", np.asarray(step.rearranged, dtype=bool), ONE)
    if step.micro is not None:
        g.attrs["micro"] = to_json(step.micro)
    if step.micro_state is not None:
        ms = g.create_group("micro_state")
        for name, value in step.micro_state.items():
            create_dataset(ms, name, np.asarray(value), STATE_UNITS.get(name, ONE))
    for body, q in step.bodies.items():
        create_dataset(g, body, np.asarray(q, dtype=float), units["body"])
    for body, Q in step.body_loads.items():
        create_dataset(g, f"{body}_load", np.asarray(Q, dtype=float), units["body_load"])


#: the unit of each per-contact field (workflows.output.writer.contact_records)
NETWORK_UNITS = {
    "i": ONE,
    "j": ONE,
    "image": ONE,
    "normal_force": NEWTON_PER_METRE,
    "tangential_force": NEWTON_PER_METRE,
    "force": NEWTON_PER_METRE,
    "sliding": ONE,
    "dissipation": JOULE_PER_METRE,
    "rotation": RADIAN,
}


def write_results(path, run, networks=None):
    """Write ``results.h5`` (layout in the module docstring) atomically; ``networks``:
    the per-contact records of drawn Gauss points, ``{step index: [(element, gauss,
    record)]}`` (:func:`workflows.output.writer.contact_records`)."""
    write_h5(path, lambda f: _fill_results(f, run, networks or {}), track_order=True)
    return path


def _write_networks(g, rows) -> None:
    net = g.create_group("networks")
    for element, gauss, record in rows:
        point = net.create_group(f"e{element}_g{gauss}")
        point.attrs["element"] = element
        point.attrs["gauss"] = gauss
        for name, value in record.items():
            create_dataset(point, name, np.asarray(value), NETWORK_UNITS[name])


def _fill_results(f, run, networks=None) -> None:
    import h5py

    _root_attrs(f, run)
    mesh = f.create_group("mesh")
    create_dataset(mesh, "nodes", np.asarray(run.nodes, dtype=float), METRE)
    create_dataset(mesh, "cells", np.asarray(run.cells, dtype=np.int64), ONE)
    create_dataset(mesh, "gauss_points", np.asarray(run.gauss_points, dtype=float), METRE)
    bnd = mesh.create_group("boundary")
    for name, idx in run.boundary.items():
        create_dataset(bnd, name, np.asarray(idx, dtype=np.int64), ONE)
    if run.rve is not None:
        write_rve_group(f.create_group("rve"), run.rve)
    last = max(st.index for st in run.steps)
    keys = [step_key(st.index, last) for st in run.steps]
    index = f.create_group("index")
    create_dataset(index, "step", np.array([st.index for st in run.steps], np.int64), ONE)
    create_dataset(index, "load_factor", [float(st.load_factor) for st in run.steps], ONE)
    create_dataset(index, "group", keys, ONE, dtype=h5py.string_dtype())
    factors = index.create_group("factors")
    for name in dict.fromkeys(n for st in run.steps for n in st.load):
        values = [float(st.load.get(name, 0.0)) for st in run.steps]
        create_dataset(factors, name, values, ONE)
    steps = f.create_group("steps", track_order=True)
    for key, step in zip(keys, run.steps, strict=True):
        g = steps.create_group(key)
        _write_step(g, step)
        if networks and int(step.index) in networks:
            _write_networks(g, networks[int(step.index)])


def _read_step(g, bodies=("footing",)):
    """One step back from its group; ``bodies`` are the rigid-body names of the run."""
    from workflows.run.data import StepData

    dev = float(g["crosscheck_deviation"][()])
    return StepData(
        index=int(g.attrs["index"]),
        load_factor=float(g["load_factor"][()]),
        displacement=g["displacement"][()],
        reactions=g["reactions"][()],
        external=g["external"][()],
        energy_norm=[float(e) for e in g["energy_norm"][()]],
        bodies={b: tuple(float(v) for v in g[b][()]) for b in bodies if b in g},
        F=g["F"][()],
        P=g["P"][()],
        contacts=g["contacts"][()],
        crosscheck_deviation=None if np.isnan(dev) else dev,
        cuts=int(g["cuts"][()]),
        wall_time=float(g["wall_time"][()]),
        limit_state=bool(g.attrs.get("limit_state", False)),
        rearranged=g["rearranged"][()] if "rearranged" in g else None,
        micro=json.loads(g.attrs["micro"]) if "micro" in g.attrs else None,
        micro_state=(
            {k: v[()] for k, v in g["micro_state"].items()} if "micro_state" in g else None
        ),
        load=json.loads(g.attrs["load"]) if "load" in g.attrs else {},
        body_loads={
            b: tuple(float(v) for v in g[f"{b}_load"][()]) for b in bodies if f"{b}_load" in g
        },
    )


def read_steps(f) -> list:
    """Every step of an open results.h5 (or checkpoint), in step order."""
    bodies = json.loads(f.attrs["bodies"]) if "bodies" in f.attrs else ["footing"]
    return sorted((_read_step(g, bodies) for g in f["steps"].values()), key=lambda s: s.index)


def read_results(path):
    """Read ``results.h5`` back into a :class:`~workflows.run.data.Run` of its scene's
    kind (a :class:`~workflows.scenes.slope.data.SlopeRun` for the slope), e.g. to
    redraw the outputs without rerunning the solver."""
    import h5py

    from workflows.scenes.registry import run_class

    with h5py.File(path, "r") as f:
        a = f.attrs
        kind = str(a.get("kind", "slope"))
        cls = run_class(kind)
        rve = read_rve_group(f["rve"], f"{path}:/rve") if "rve" in f else None
        return cls(
            nodes=f["mesh/nodes"][()],
            cells=f["mesh/cells"][()],
            gauss_points=f["mesh/gauss_points"][()],
            boundary={k: v[()] for k, v in f["mesh/boundary"].items()},
            rve_path=str(a["rve_path"]),
            kn=float(a["kn"]),
            engine=str(a["engine"]),
            kind=kind,
            scene=json.loads(a["scene"]),
            versions=json.loads(a["versions"]),
            provenance=json.loads(a["provenance"]) if "provenance" in a else {},
            rve=rve,
            timings=json.loads(a["timings"]),
            steps=read_steps(f),
            failure=json.loads(a["failure"]) if "failure" in a else None,
            stopped=json.loads(a["stopped"]) if "stopped" in a else None,
            stages=json.loads(a["stages"]) if "stages" in a else [],
            outputs=json.loads(a["outputs"]) if "outputs" in a else None,
            **cls.extra_fields(a),
        )
