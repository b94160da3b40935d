"""The contact law along a prescribed path of two discs (``twoscale contact path``).

A path is a sequence of states of two discs i and j: centres (m) and rotations (rad).
The first state is the start (zero history); every later state is one increment of the
frictional law (docs/theory.md §8) from the state before it:

* ``project``: the objective slip (34) from the branch's rotation and the discs'
  rotations, the return mapping (35), forces and torques (36);
* ``lammps``: what LAMMPS's ``pair_style granular`` (``hooke KN 0 tangential
  linear_history KT 0 MU damping mass_velocity``) computes when each later state is one
  LAMMPS step (positions set to the state, velocities ``dx/dt`` and ``dtheta/dt``, one
  ``run 1 pre no post no`` without a time integrator), in LAMMPS's own arithmetic
  (``tangential.lammps_geometry``, ``tangential.lammps_step``): the history vector turned
  onto the tangent plane keeping its length, the slip with the full radii, the cap at
  ``mu kn delta``.  It reproduces LAMMPS bit for bit on the paths of the tests.

A contact that opens (``|x_j - x_i| >= r_i + r_j``) loses its history.  The two agree to
first order in the increment; the difference is the LAMMPS convention's O(delta/R)
error under rotation and the second-order terms of finite steps (docs/friction.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coupler.errors import InputError
from coupler.micro.contact import harmonic, rolling, tangential


@dataclass(frozen=True)
class PathState:
    """One state of the pair: centres (2, 2) [m] (rows i, j) and rotations (2,) [rad]."""

    x: np.ndarray
    theta: np.ndarray


def read_path(text: str, where: str = "path") -> list[PathState]:
    """States from CSV text with the header ``xi,yi,thetai,xj,yj,thetaj`` (one state a line;
    blank lines and ``#`` lines skipped); every value finite.  At least two states."""
    lines = [
        (n, ln.strip())
        for n, ln in enumerate(text.lstrip("\ufeff").splitlines(), start=1)
        if ln.strip() and not ln.lstrip().startswith("#")
    ]
    if not lines:
        raise InputError(f"{where}: empty, expected the header xi,yi,thetai,xj,yj,thetaj")
    header = [h.strip() for h in lines[0][1].split(",")]
    want = ["xi", "yi", "thetai", "xj", "yj", "thetaj"]
    if header != want:
        raise InputError(f"{where} line {lines[0][0]}: header must be {','.join(want)}")
    states = []
    for n, ln in lines[1:]:
        parts = [p.strip() for p in ln.split(",")]
        try:
            v = [float(p) for p in parts]
        except ValueError:
            raise InputError(f"{where} line {n}: values must be numbers, got {ln!r}") from None
        if len(v) != 6 or not all(np.isfinite(v)):
            raise InputError(f"{where} line {n}: six finite values expected, got {ln!r}")
        states.append(PathState(np.array([[v[0], v[1]], [v[3], v[4]]]), np.array([v[2], v[5]])))
    if len(states) < 2:
        raise InputError(f"{where}: needs a start state and at least one later state")
    for k, s in enumerate(states):
        if np.array_equal(s.x[0], s.x[1]):
            raise InputError(f"{where}: state {k}: the two centres coincide")
    return states


#: the time step [s] of the LAMMPS convention and of LAMMPS's own run on a path: with 1 s
#: the velocities ``dx / dt`` are the displacements themselves, so both compute the same
#: numbers (other values change the results in the last bits only)
DT = 1.0


def _line(f, torques, fn, ft, xi, sliding, touching, dissipation=None) -> dict:
    """One JSON-ready line: the force on i [N/m], the torques on i and j [N], fn, ft [N/m],
    sliding, the history xi [m] along t (``ft = kt xi``), touching (and the project
    convention's dissipation [J/m])."""
    out = {
        "force_i": [float(f[0]), float(f[1])],
        "torque_i": float(torques[0]),
        "torque_j": float(torques[1]),
        "fn": float(fn),
        "ft": float(ft),
        "sliding": bool(sliding),
        "history": float(xi),
        "touching": bool(touching),
    }
    if dissipation is not None:
        out["dissipation"] = float(dissipation)
    return out


def _rolling_fields(torque, rho, sliding) -> dict:
    """The rolling part of a line: the rolling torque on i [N] (on j its opposite; both
    are in ``torque_i``, ``torque_j``), the rolling history rho [m] (the torque is
    ``-R_eff k_r rho``) and whether its slider acted."""
    return {
        "rolling_torque": float(torque),
        "rolling_history": float(rho),
        "rolling_sliding": bool(sliding),
    }


def apart(law=None, dissipation: bool = False) -> dict:
    """The line of a state where the discs do not touch: no force, no history (with the
    rolling fields where ``law`` has rolling resistance)."""
    out = _line((0.0, 0.0), (0.0, 0.0), 0.0, 0.0, 0.0, False, False, 0.0 if dissipation else None)
    if law is not None and law.rolling:
        out.update(_rolling_fields(0.0, 0.0, False))
    return out


def check_radii(radii) -> tuple[float, float]:
    """``(r_i, r_j)`` [m], both positive and finite, or InputError."""
    try:
        ri, rj = (float(r) for r in radii)
    except (TypeError, ValueError):
        raise InputError(f"radii must be two numbers, got {radii!r}") from None
    if not all(r > 0.0 and np.isfinite(r) for r in (ri, rj)):
        raise InputError(f"radii must be positive and finite, got {ri!r}, {rj!r}")
    return ri, rj


def run_path(states: list[PathState], radii, law, convention: str = "project",
             dt: float = DT) -> list[dict]:  # fmt: skip
    """The law along ``states`` (module docstring): one dict per later state.

    Parameters
    ----------
    states : list of PathState
        The path; ``states[0]`` is the start (zero history).
    radii : (float, float)
        ``(r_i, r_j)`` [m].
    law : ContactLaw
        ``kn``, ``kt`` [N/m^2] and ``mu``.
    convention : str
        "project" (docs/theory.md (30)-(36)) or "lammps" (``tangential.lammps_step``).
    dt : float
        The time step [s] of the LAMMPS convention (:data:`DT`).

    Returns
    -------
    list of dict
        ``force_i`` (the force on i, [N/m]), ``torque_i``, ``torque_j`` [N], ``fn``,
        ``ft`` [N/m] (``ft`` along ``t = R n``, on i), ``sliding``, ``history`` (the spring
        elongation xi [m] along t, ``ft = kt xi``), ``touching``; the project convention
        adds ``dissipation``, the work of the slider over the step [J/m] (>= 0).
    """
    if convention not in tangential.CONVENTIONS:
        raise InputError(
            f"unknown convention {convention!r}; choose one of {', '.join(tangential.CONVENTIONS)}"
        )
    ri, rj = check_radii(radii)
    if not law.frictional:
        raise InputError("the path driver needs a frictional law (mu > 0 and kt > 0)")
    step = _project_step if convention == "project" else _lammps_step
    out, memory = [], None
    for prev, s in zip(states[:-1], states[1:], strict=True):
        line, memory = step(prev, s, ri, rj, law, memory, dt)
        out.append(line)
    return out


def _project_step(prev, s, ri, rj, law, memory, dt):
    """One increment in the project convention: (34)-(36) from the committed histories
    ``memory = (xi_n, rho_n)`` (None: the pair did not touch at ``prev``), with the rolling
    resistance of :mod:`~coupler.micro.contact.rolling` where the law has it."""
    l = s.x[1] - s.x[0]
    dist = float(np.hypot(l[0], l[1]))
    eps = harmonic.overlap(ri + rj, dist)
    if not eps > 0.0:
        return apart(law, dissipation=True), None
    xi_n, rho_n = (0.0, 0.0) if memory is None else memory
    n = l / dist
    t = np.array([-n[1], n[0]])
    fn = -harmonic.force(law.kn, eps)
    ai, aj = tangential.levers(ri, rj, eps)
    dth = s.theta - prev.theta
    ln = prev.x[1] - prev.x[0]
    dphi = tangential.branch_rotation(ln[0], ln[1], l[0], l[1])
    xi_tr = xi_n + tangential.slip(ai, aj, dphi, dth[0], dth[1])
    xi, sliding, _ = tangential.return_map(law.kt, law.mu, fn, xi_tr)
    ft = tangential.force(law.kt, xi)
    f = -fn * n + ft * t
    d = tangential.dissipation(law.kt, xi, xi_tr)
    if not law.rolling:
        return _line(f, (ai * ft, aj * ft), fn, ft, xi, sliding, True, d), (xi, 0.0)
    reff = rolling.effective_radius(ri, rj)
    rho_tr = rho_n + rolling.slip(reff, dth[0], dth[1])
    rho, rolls = rolling.return_map(law.kr, law.mur, fn, rho_tr)
    tr = rolling.torque(reff, law.kr, rho)
    d += tangential.dissipation(law.kr, rho, rho_tr)  # the same spring-slider's work
    line = _line(f, (ai * ft + tr, aj * ft - tr), fn, ft, xi, sliding, True, d)
    line.update(_rolling_fields(tr, rho, rolls))
    return line, (xi, rho)


def _lammps_step(prev, s, ri, rj, law, memory, dt):
    """One state as one LAMMPS step and one read by ``compute pair/local``
    (``tangential.lammps_step``, ``rolling.lammps_step``;
    ``coupler.validation.contact_path``): velocities ``(x - x_prev) / dt`` and
    ``(theta - theta_prev) / dt``, the stored histories ``memory = (h, h_rolling)`` (None:
    the pair did not touch at the previous step).  The force and torques are the step's;
    ``ft`` and ``history`` are what the read reports (the last bit can differ)."""
    touch, delta, nx = tangential.lammps_geometry(s.x[0], s.x[1], ri, rj)
    if not touch:
        return apart(law), None
    h, hr = ((0.0, 0.0), (0.0, 0.0)) if memory is None else memory
    v = (s.x - prev.x) / dt
    omega = (s.theta - prev.theta) / dt
    vr = (v[0, 0] - v[1, 0], v[0, 1] - v[1, 1])
    wr = ri * omega[0] + rj * omega[1]
    fn = law.kn * delta
    h, fs, sliding = tangential.lammps_step(h, nx, vr, wr, dt, law.kt, law.mu, fn)
    line = lammps_line(fn, nx, fs, ri, rj, delta, law.kt, sliding)
    if law.rolling:
        reff = rolling.effective_radius(ri, rj)
        w_rel = omega[0] - omega[1]
        hr, fr, rolls = rolling.lammps_step(hr, nx, w_rel, reff, dt, law.kr, law.mur, fn)
        tr = rolling.lammps_torque(nx, fr, reff)
        line.update(torque_i=line["torque_i"] + tr, torque_j=line["torque_j"] - tr)
        line.update(_rolling_fields(tr, -tr / (reff * law.kr), rolls))
    # what compute pair/local reports after the step (and leaves in LAMMPS's history):
    # one computation without update on the stored history (tangential.lammps_step)
    h, fs, _ = tangential.lammps_step(h, nx, vr, wr, dt, law.kt, law.mu, fn, update=False)
    ft = fs[0] * nx[1] - fs[1] * nx[0]
    line.update(ft=ft, history=ft / law.kt)
    return line, (h, hr)


def lammps_line(fn, nx, fs, ri, rj, delta, kt, sliding) -> dict:
    """The line of a touching state from LAMMPS's variables (:func:`tangential.lammps_geometry`,
    the tangential force ``fs`` on i): the force ``fn nx + fs`` on i, the torques,
    ``ft = fs . t`` with ``t = R n = (nx_y, -nx_x)``, the history ``ft / kt``."""
    f = (fn * nx[0] + fs[0], fn * nx[1] + fs[1])
    ft = fs[0] * nx[1] - fs[1] * nx[0]
    torques = tangential.lammps_torques(nx, fs, ri, rj, delta)
    return _line(f, torques, fn, ft, ft / kt, sliding, True)
