"""The contact law along a prescribed path of two discs (``twoscale contact path``).

A path is a sequence of states of two discs i and j: centres (m) and rotations (rad).
The first state is the start (zero history); every later state is one increment of the
frictional law (docs/theory.md §8) from the state before it:

* ``project``: the objective slip (34) from the branch's rotation and the discs'
  rotations, the return mapping (35), forces and torques (36);
* ``lammps``: what LAMMPS's ``pair_style granular`` (``hooke KN 0 tangential
  linear_history KT 0 MU damping mass_velocity``) computes when each later state is one
  LAMMPS step (positions set to the state, velocities ``dx/dt`` and ``dtheta/dt``, one
  ``run 1`` without a time integrator): the history vector turned onto the tangent plane
  keeping its length, the slip with the full radii, the cap at ``mu kn delta``
  (``tangential.lammps_step``).

A contact that opens (``|x_j - x_i| >= r_i + r_j``) loses its history.  The two agree to
first order in the increment; the difference is the LAMMPS convention's O(delta/R)
error under rotation and the second-order terms of finite steps (docs/friction.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coupler.errors import InputError
from coupler.micro.contact import harmonic, tangential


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


def _result(fn, ft, t, n, ai, aj, xi, sliding, touching, extra=None, fs=None) -> dict:
    """One JSON-ready line: force on i, torques, fn, ft, sliding, history (``fs``: the
    tangential force vector where it is not exactly along t, as LAMMPS's)."""
    if not touching:
        f = np.zeros(2)
    else:
        f = -fn * n + (ft * t if fs is None else fs)
    out = {
        "force_i": [float(f[0]), float(f[1])],
        "torque_i": float(ai * ft) if touching else 0.0,
        "torque_j": float(aj * ft) if touching else 0.0,
        "fn": float(fn) if touching else 0.0,
        "ft": float(ft) if touching else 0.0,
        "sliding": bool(sliding),
        "history": float(xi),
        "touching": bool(touching),
    }
    if extra:
        out.update(extra)
    return out


def run_path(states: list[PathState], radii, law, convention: str = "project",
             dt: float = 1.0) -> list[dict]:  # fmt: skip
    """The law along ``states`` (module docstring): one dict per later state.

    ``law`` a :class:`~coupler.micro.contact.law.ContactLaw` (``kn``, ``kt``, ``mu``);
    ``radii`` (r_i, r_j) [m]; ``dt`` [s] the time step of the LAMMPS convention (its
    results do not depend on it beyond round-off).  ``history`` is the spring elongation
    xi [m] along ``t = R n`` (``f_t = kt xi`` on i); ``dissipation`` the work of the slider
    in the step [J/m] (project convention).
    """
    if convention not in tangential.CONVENTIONS:
        raise InputError(
            f"unknown convention {convention!r}; choose one of {', '.join(tangential.CONVENTIONS)}"
        )
    ri, rj = (float(r) for r in radii)
    if not (ri > 0.0 and rj > 0.0 and np.isfinite(ri) and np.isfinite(rj)):
        raise InputError(f"radii must be positive and finite, got {radii}")
    kn, kt, mu = law.kn, law.kt, law.mu
    out = []
    xi = 0.0
    h = np.zeros(2)
    prev = states[0]
    was_touching = _distance(prev) < ri + rj
    for s in states[1:]:
        l = s.x[1] - s.x[0]
        dist = float(np.hypot(l[0], l[1]))
        eps = harmonic.overlap(ri + rj, dist)
        touching = eps > 0.0
        n = l / dist
        t = np.array([-n[1], n[0]])
        if not touching:
            xi, h = 0.0, np.zeros(2)
            out.append(_result(0.0, 0.0, t, n, 0.0, 0.0, 0.0, False, False))
            prev, was_touching = s, False
            continue
        fn = -harmonic.force(kn, eps)
        ai, aj = tangential.levers(ri, rj, eps)
        dth = s.theta - prev.theta
        if convention == "project":
            ln = prev.x[1] - prev.x[0]
            dphi = tangential.branch_rotation(ln[0], ln[1], l[0], l[1])
            du = tangential.slip(ai, aj, dphi, dth[0], dth[1])
            xin = xi if was_touching else 0.0
            xi_tr = xin + du
            xi, sliding, _ = (
                tangential.return_map(kt, mu, fn, xi_tr) if kt > 0 else (0.0, False, 1.0)
            )
            ft = tangential.force(kt, xi)
            extra = {"dissipation": float(tangential.dissipation(kt, xi, xi_tr))}
        else:
            if not was_touching:
                h = np.zeros(2)
            dx = s.x[0] - s.x[1]  # LAMMPS: x_i - x_j
            vr = (s.x[0] - prev.x[0]) - (s.x[1] - prev.x[1])
            w_sum = ri * dth[0] + rj * dth[1]
            h, fs, sliding = tangential.lammps_step(h, dx, vr, w_sum, kt, mu, fn)
            ft = float(fs @ t)
            xi = ft / kt if kt > 0 else 0.0
            out.append(_result(fn, ft, t, n, ai, aj, xi, sliding, True, None, fs))
            prev, was_touching = s, True
            continue
        out.append(_result(fn, ft, t, n, ai, aj, xi, sliding, True, extra))
        prev, was_touching = s, True
    return out


def _distance(s: PathState) -> float:
    d = s.x[1] - s.x[0]
    return float(np.hypot(d[0], d[1]))
