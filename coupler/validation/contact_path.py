"""LAMMPS itself along a two-disc path (``twoscale contact path --check-lammps``).

The path of :mod:`coupler.micro.contact.path` in LAMMPS's ``pair_style granular`` with
the law's ``pair_coeff`` (``ContactLaw.lammps_pair``): no time integrator; for every later
state the centres are set, the velocities to ``dx/dt`` and ``omega = dtheta/dt``, and one
``run 1 pre no post no`` increments the history once (``lammps_inputs/pair_path.lmp``).
Read back per state: the force on i and the torques (LAMMPS's per-atom arrays: only the
pair acts), the tangential force on i (``compute pair/local p1 p2 p3``: reading it reapplies
the cap to the stored history, ``tangential.lammps_step`` with ``update=False``), from
which ``ft = fs . t``, the history ``xi = ft / kt`` and whether the cap acted; with rolling
resistance, the rolling torque as LAMMPS's torque on i less that of ``fs``.
"""

from __future__ import annotations

import numpy as np

from coupler.lammps.runtime import open_lammps, render_template, run_command_list, run_commands
from coupler.micro.contact import rolling, tangential
from coupler.micro.contact.path import DT, PathState, apart, lammps_line

_STYLE_LOCAL, _TYPE_ARRAY = 2, 2
#: LAMMPS does not say whether its cap acted: a contact counts as sliding where its
#: tangential force is within this relative distance of ``mu fn`` (the rescaled force
#: is ``mu fn`` to a few ulp)
SLIDING_TOLERANCE = 1e-12


def lammps_path(states: list[PathState], radii, law, dt: float = DT) -> list[dict]:
    """LAMMPS's forces, torques and history along ``states`` (the fields of
    :func:`coupler.micro.contact.path.run_path`)."""
    ri, rj = (float(r) for r in radii)
    xs = np.array([s.x for s in states]).reshape(-1, 2)
    lo = xs.min(axis=0) - 20.0 * (ri + rj)
    hi = xs.max(axis=0) + 20.0 * (ri + rj)
    s0 = states[0]
    lmp = open_lammps()
    try:
        run_commands(
            lmp,
            render_template(
                "pair_path",
                xlo=float(lo[0]), xhi=float(hi[0]), ylo=float(lo[1]), yhi=float(hi[1]),
                xi=float(s0.x[0, 0]), yi=float(s0.x[0, 1]), xj=float(s0.x[1, 0]),
                yj=float(s0.x[1, 1]), di=2.0 * ri, dj=2.0 * rj,
                skin=0.5 * (ri + rj), dt=float(dt), **law.lammps_pair("granular"),
            ),
        )  # fmt: skip
        lmp.numpy.extract_atom("radius")[:2] = [ri, rj]
        out = []
        prev = s0
        for s in states[1:]:
            x = lmp.numpy.extract_atom("x")
            v = lmp.numpy.extract_atom("v")
            om = lmp.numpy.extract_atom("omega")
            x[:2, :2] = s.x
            v[:2, :2] = (s.x - prev.x) / dt
            om[:2, 2] = (s.theta - prev.theta) / dt
            run_command_list(lmp, ["run 1 pre no post no"])
            out.append(_read(lmp, s, ri, rj, law))
            prev = s
        return out
    finally:
        lmp.close()


def _read(lmp, s: PathState, ri: float, rj: float, law) -> dict:
    """The line of state ``s`` from LAMMPS: its force on i and torques where the pair
    touches, the tangential force on i from ``compute pair/local`` (``ft``, the history
    ``ft / kt``), the normal force ``kn delta`` of LAMMPS's geometry."""
    f = lmp.numpy.extract_atom("f")
    torque = lmp.numpy.extract_atom("torque")
    rows = lmp.numpy.extract_compute("pl", _STYLE_LOCAL, _TYPE_ARRAY)
    pairs = lmp.numpy.extract_compute("pp", _STYLE_LOCAL, _TYPE_ARRAY)
    touch, delta, nx = tangential.lammps_geometry(s.x[0], s.x[1], ri, rj)
    lammps_values = {
        "force_i": [float(f[0, 0]), float(f[0, 1])],
        "torque_i": float(torque[0, 2]),
        "torque_j": float(torque[1, 2]),
    }
    if rows is None or len(np.atleast_2d(rows)) == 0 or not touch:
        return {**apart(law), **lammps_values}
    fs = np.array(np.atleast_2d(rows)[0, :2], dtype=float)
    if int(np.atleast_2d(pairs)[0, 0]) != 1:  # the row's I is j: its force on i is -fs
        fs = -fs
    fs = (float(fs[0]), float(fs[1]))
    fn = law.kn * delta
    line = lammps_line(fn, nx, fs, ri, rj, delta, law.kt, _at_cap(fs, law.mu * fn))
    line.update(lammps_values)
    if law.rolling:  # LAMMPS's torque less that of the tangential force
        reff = rolling.effective_radius(ri, rj)
        tr = line["torque_i"] - tangential.lammps_torques(nx, fs, ri, rj, delta)[0]
        rolls = _at_cap((tr, 0.0), law.mur * fn * reff)
        line.update(rolling_torque=tr, rolling_history=-tr / (reff * law.kr), rolling_sliding=rolls)
    return line


def _at_cap(force, cap: float) -> bool:
    """Whether LAMMPS's cap acted, as far as its result tells (:data:`SLIDING_TOLERANCE`)."""
    return bool(np.hypot(force[0], force[1]) >= cap * (1.0 - SLIDING_TOLERANCE))


#: the largest deviation of the LAMMPS convention from LAMMPS that counts as round-off,
#: relative to the path's force scale (the measured one is 0: bit for bit)
ROUND_OFF = 1e-12


def force_scale(*paths: list[dict]) -> float:
    """The force scale of the lines of one or more runs of a path: the largest ``fn`` or
    ``|ft|`` [N/m] (1 where the discs never touch)."""
    scale = max((max(ln["fn"], abs(ln["ft"])) for p in paths for ln in p), default=0.0)
    return scale if scale > 0.0 else 1.0


def deviations(ours: list[dict], theirs: list[dict], radii) -> list[dict]:
    """Per line, the deviation of ``ours`` from ``theirs`` (lines of
    :func:`coupler.micro.contact.path.run_path` and :func:`lammps_path`), relative to the
    path's :func:`force_scale` F: ``force`` (the largest component of the force on i),
    ``fn``, ``ft``, ``torque`` (the larger torque, relative to F max(r_i, r_j); with
    rolling resistance also ``rolling_torque`` and ``same_rolling_sliding``), and
    whether ``touching`` and ``sliding`` agree.  LAMMPS does not report whether its cap
    acted (:data:`SLIDING_TOLERANCE`): a ``same_sliding`` False with no force deviation
    is a contact on the Coulomb limit to round-off."""
    scale = force_scale(ours, theirs)
    lever = scale * max(float(r) for r in radii)
    out = []
    for a, b in zip(ours, theirs, strict=True):
        df = max(abs(x - y) for x, y in zip(a["force_i"], b["force_i"], strict=True))
        dt = max(abs(a["torque_i"] - b["torque_i"]), abs(a["torque_j"] - b["torque_j"]))
        row = {
            "force": df / scale,
            "fn": abs(a["fn"] - b["fn"]) / scale,
            "ft": abs(a["ft"] - b["ft"]) / scale,
            "torque": dt / lever,
            "same_touching": a["touching"] == b["touching"],
            "same_sliding": a["sliding"] == b["sliding"],
        }
        if "rolling_torque" in a and "rolling_torque" in b:
            row["rolling_torque"] = abs(a["rolling_torque"] - b["rolling_torque"]) / lever
            row["same_rolling_sliding"] = a["rolling_sliding"] == b["rolling_sliding"]
        out.append(row)
    return out


def worst(rows: list[dict]) -> tuple[float, int | None]:
    """``(largest numeric deviation, its line)`` of :func:`deviations`' rows (the first line
    where all are equal; None for no rows); a line whose ``touching`` differs counts as
    deviation 1."""
    values = [
        max(
            r["force"],
            r["fn"],
            r["ft"],
            r["torque"],
            r.get("rolling_torque", 0.0),
            0.0 if r["same_touching"] else 1.0,
        )  # fmt: skip
        for r in rows
    ]
    if not values:
        return 0.0, None
    k = int(np.argmax(values))
    return values[k], k
