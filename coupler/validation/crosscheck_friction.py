"""A frictional RVE state in LAMMPS: the same contact forces, virial and balance (§8).

Given a frictional state of the relaxed RVE -- centres ``x = F X + w`` (12), the contacts
(i, j, n) and their tangential history xi [m] (35), e.g. the native frictional engine's
converged trial -- :func:`lammps_at` puts that history into a fresh LAMMPS instance with
``pair_style granular`` and the law's frictional ``pair_coeff``
(:meth:`~coupler.micro.contact.law.ContactLaw.lammps_pair`) and reads back what LAMMPS
computes from it; :func:`check_state` compares with the native forces (36), P (38) and
the residual (37) at the same state.

**Putting the history in.**  LAMMPS keeps the history per touching pair and offers no call
to write it; it builds it from velocities.  With no time integrator, one setup pass
(``run 0 post no``, ``rve_run.lmp``) finds the touching pairs and leaves the history at
zero (the setup pass never increments it); then velocities v (per particle, in LAMMPS's
frame) and angular velocities omega are set so that one step
(``rve_friction_inject.lmp``: ``run 1 post no``) writes ``h = dt v_tr`` into every pair,
with ``v_tr = v_t - (R_I omega_I + R_J omega_J) z x n_L``, ``n_L = (x_I - x_J)/|.|`` and
the full radii (``contact.tangential.lammps_step`` from a zero history).  LAMMPS's history
is the displacement of I's contact point relative to J's, its tangential force on I
``-kt h``; the native xi is J's relative to I's along ``t = R n`` (n from i to j), force
on i ``+kt xi t``; so ``h = -xi t`` and, with ``s = R n_L = -t`` for the row's own
orientation (xi does not depend on the orientation of the pair), one equation per row::

    (u_I - u_J) . s - (R_I phi_I + R_J phi_J) = xi_c,    u = dt v,  phi = dt omega

(a self-image row has ``u_I - u_J = 0`` and ``2 R_I phi_I``).  C rows, 3N unknowns: the
least-norm solution (:func:`injection_velocities`, rotations scaled by the mean radius);
its residual is reported.  A pair that LAMMPS finds touching and the state does not
(a rattler's contact at eps = 0 by round-off) gets xi = 0.  Without a box velocity (no
``fix deform``) a self-image contact sees the particle's rotation only: two self-image
contacts of one particle with different histories cannot both be written (the residual
then says so; the example RVEs have none).

**Read back** after the step: per pair (``compute pair/local``, rows lined up with
``property/local patom1 patom2``) the normal force on I (``fx fy``: granular's
``single()`` returns the normal part only) and the tangential force on I (``p1 p2``),
the branch ``x_I - x_J`` (``p10 p11``, the periodic image included); per atom ``f`` and
``torque`` (LAMMPS's torque lever ``R - delta/2`` is the native lever (33)); the virial
P (docs/theory.md (11)); the positions, which must be those of the setup pass bitwise.

**Measures**, each relative to the force scale ``kn mean(eps)`` [N/m] (torques to
``kn mean(eps) r_mean`` [N]): the largest per-contact deviation of the normal and the
tangential force, :func:`~coupler.validation.crosscheck.relative_deviation` of P, and the
largest net force and torque on a particle in LAMMPS (the native state is in balance to
its tolerance, 1e-12).  Contacts on one side only must carry no force.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coupler.errors import LammpsError
from coupler.lammps.instance import RveInBox
from coupler.lammps.limits import LAMMPS_OVERLAP_ULPS
from coupler.lammps.runtime import load_template, run_command_list
from coupler.micro.contact import keys
from coupler.micro.engine import deformation_batch
from coupler.micro.relaxed.frictional import Committed, Problem
from coupler.micro.relaxed.frictional_engine import committed_of
from coupler.micro.relaxed.lammps_kernels import (
    canonical_entries,
    fluctuations_at,
    place_relaxed_at,
)
from coupler.micro.relaxed.native import NeighbourCache
from coupler.validation.crosscheck import relative_deviation

#: the pair/local compute of rve_friction_setup.lmp and its columns, in this order
PAIR_COMPUTE = "pf"
PAIR_COLUMNS = ("fx", "fy", "p1", "p2", "p10", "p11")
#: the property/local compute of the same rows (atom ids)
PAIR_IDS = "pfid"
#: LAMMPS's step [s]: the velocities are u / dt (the history does not depend on it)
TIMESTEP = 1.0
#: neighbour skin (fraction of the largest radius sum); atoms do not move
SKIN_FRACTION = 0.02
#: largest accepted deviation, relative to the force scale (the CLI's default)
TOLERANCE = 1e-10
#: largest accepted move of an atom over the injecting step, in ulps of the box
MOVE_ULPS = LAMMPS_OVERLAP_ULPS
#: a contact whose tangential force is within this fraction of the Coulomb cap slides
CAP_MARGIN = 1e-9
EPS = float(np.finfo(float).eps)
_LOCAL, _ARRAY = 2, 2  # LMP_STYLE_LOCAL, LMP_TYPE_ARRAY


# ------------------------------------------------------------------ the native side


@dataclass(frozen=True)
class NativeState:
    """The native forces at a frictional state (the quantities of (36)-(38)).

    Attributes
    ----------
    key : ndarray (C, 4) int64
        The touching contacts (i, j, n) in canonical order.
    normal, tangential : ndarray (C, 2)
        The normal ``-kn eps n`` and tangential ``kt xi t`` force on i from j [N/m].
    xi : ndarray (C,)
        The history [m].
    net_force : ndarray (N, 2)
        Net force on each particle [N/m].
    net_torque : ndarray (N,)
        Net torque on each particle [N].
    first_piola : ndarray (2, 2)
        P (38) [Pa].
    scale : float
        ``kn mean(eps)`` [N/m].
    """

    key: np.ndarray
    normal: np.ndarray
    tangential: np.ndarray
    xi: np.ndarray
    net_force: np.ndarray
    net_torque: np.ndarray
    first_piola: np.ndarray
    scale: float


def native_at(rve, law, F, state) -> NativeState:
    """The native forces (36), net forces and torques (37) and P (38) at ``state`` (a
    frictional MicroState: fluctuation, rotation, contacts, history) under F: the
    incremental problem of a zero increment from the state itself (Δφ = Δθ = 0, so
    ``xi_tr`` is the state's history and the return mapping keeps it)."""
    F = np.ascontiguousarray(F, dtype=float)
    c = committed_of(rve, state.replace(deformation=F))
    problem = Problem(rve, law, F, Committed(F, c.w, c.theta, c.key, c.xi), NeighbourCache(rve))
    it = problem.at(c.w, c.theta)
    nb = it.nb
    key = keys.rows(nb.i[it.sel], nb.j[it.sel], nb.image[it.sel])
    n = it.current_branch / np.linalg.norm(it.current_branch, axis=1)[:, None]
    t = np.column_stack([-n[:, 1], n[:, 0]])
    tangential = law.kt * it.xi[:, None] * t
    L = nb.branch[it.sel]
    P = np.einsum("ca,cb->ab", it.force, L) / rve.volume
    scale = law.kn * float(np.mean(it.eps)) if len(it.eps) else 0.0
    return NativeState(
        key=key,
        normal=it.force - tangential,
        tangential=tangential,
        xi=it.xi,
        net_force=-it.g[:, :2],
        net_torque=-it.g[:, 2] * problem.rref,
        first_piola=P,
        scale=scale,
    )


# ------------------------------------------------------------------ the LAMMPS side


@dataclass(frozen=True)
class LammpsState:
    """What LAMMPS computes from the injected history (native frame, forces on i from j of
    the canonical key; the module docstring).

    Attributes
    ----------
    key : ndarray (K, 4) int64
        LAMMPS's touching pairs as canonical contacts.
    normal, tangential : ndarray (K, 2)
        Normal and tangential force on i from j [N/m].
    net_force : ndarray (N, 2), net_torque : ndarray (N,)
        LAMMPS's per-atom force [N/m] and torque [N], by particle.
    first_piola : ndarray (2, 2)
        P from LAMMPS's virial [Pa].
    at_cap : ndarray (K,) bool
        Pairs whose tangential force is at LAMMPS's Coulomb cap ``mu kn delta``.
    setup_tangential : float
        Largest tangential force of the setup pass [N/m] (zero history: must be 0).
    moved : float
        Largest change of a position over the injecting step, in units of
        ``eps_mach x_box`` (the box's largest coordinate): the triclinic box's
        ``x -> lamda -> x`` round trip of every setup and rebuild moves an atom by an ulp
        or two; anything else would be a step of an integrator.
    x_max : float
        The largest coordinate a LAMMPS overlap is computed from [m] (the box extent and
        the ghost cutoff): its round-off is ``LAMMPS_OVERLAP_ULPS eps_mach x_max``.
    injection_residual : float
        ``max |A u - xi| / max |xi|`` of the velocity solve (0 without history, NaN when
        not injected).
    """

    key: np.ndarray
    normal: np.ndarray
    tangential: np.ndarray
    net_force: np.ndarray
    net_torque: np.ndarray
    first_piola: np.ndarray
    at_cap: np.ndarray
    setup_tangential: float
    moved: float
    x_max: float
    injection_residual: float


def injection_velocities(I, J, dx, radii, xi, n_particles: int):
    """``(u, phi, residual)``: the least-norm u = dt v (N, 2) [m] and phi = dt omega (N,)
    [rad] with ``(u_I - u_J) . s - (R_I phi_I + R_J phi_J) = xi`` on every row (module
    docstring); ``I, J`` (K,) particle indices, ``dx = x_I - x_J`` (K, 2) [m] in LAMMPS's
    frame, ``xi`` (K,) [m]; ``residual = max |A u - xi| / max |xi|`` (0 if xi = 0)."""
    K, N = len(I), int(n_particles)
    rref = float(np.mean(radii))
    n = dx / np.linalg.norm(dx, axis=1)[:, None]
    s = np.column_stack([-n[:, 1], n[:, 0]])
    A = np.zeros((K, 3 * N))
    rows = np.arange(K)
    for a in range(2):
        np.add.at(A, (rows, 3 * I + a), s[:, a])
        np.add.at(A, (rows, 3 * J + a), -s[:, a])
    np.add.at(A, (rows, 3 * I + 2), -radii[I] / rref)  # unknown rref phi
    np.add.at(A, (rows, 3 * J + 2), -radii[J] / rref)
    if K == 0 or not np.any(xi):
        return np.zeros((N, 2)), np.zeros(N), 0.0
    sol = np.linalg.lstsq(A, xi, rcond=None)[0]
    residual = float(np.abs(A @ sol - xi).max() / np.abs(xi).max())
    q = sol.reshape(N, 3)
    return q[:, :2].copy(), q[:, 2] / rref, residual


def _after_setup(lmp) -> None:
    run_command_list(
        lmp,
        load_template("rve_friction_setup").render_commands(
            timestep=TIMESTEP,
            pair_compute=PAIR_COMPUTE,
            pair_columns=" ".join(PAIR_COLUMNS),
            pair_ids=PAIR_IDS,
        ),
    )


def _pairs(lmp):
    """The touching pairs of the last run: ``(I, J, normal, tangential, dx)`` (0-based
    indices, LAMMPS frame), copied."""
    rows = lmp.numpy.extract_compute(PAIR_COMPUTE, _LOCAL, _ARRAY)
    ids = lmp.numpy.extract_compute(PAIR_IDS, _LOCAL, _ARRAY)
    if rows is None or ids is None or np.size(rows) == 0:
        z = np.zeros((0, 2))
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), z, z, z
    rows = np.array(np.atleast_2d(rows), dtype=float)
    ids = np.array(np.atleast_2d(ids), dtype=np.int64)
    col = {c: k for k, c in enumerate(PAIR_COLUMNS)}
    pick = lambda a, b: rows[:, [col[a], col[b]]].copy()  # noqa: E731
    return (ids[:, 0] - 1, ids[:, 1] - 1, pick("fx", "fy"), pick("p1", "p2"),
            pick("p10", "p11"))  # fmt: skip


def _per_atom(lmp, n: int):
    """Positions (N, 2), forces (N, 2) and torques (N,) by particle (atom id - 1), copied."""
    ids = np.asarray(lmp.numpy.extract_atom("id")[:n], dtype=np.int64) - 1
    out = []
    for name, cols in (("x", slice(0, 2)), ("f", slice(0, 2)), ("torque", 2)):
        a = np.asarray(lmp.numpy.extract_atom(name)[:n])[:, cols]
        b = np.empty_like(a)
        b[ids] = a
        out.append(b)
    return out


def _canonical(rve, I, J, dx, wp, Fp):
    """Canonical keys of LAMMPS's rows and the sign (+1: the row's I is the contact's i)."""
    l = np.ascontiguousarray(-dx)  # x_J - x_I
    H = np.ascontiguousarray(rve.cell)
    S = np.ascontiguousarray(np.linalg.solve(H, rve.positions.T).T)
    i, j, image, _, lo = canonical_entries(
        np.ascontiguousarray(I), np.ascontiguousarray(J), l, np.ascontiguousarray(wp),
        np.linalg.inv(Fp), H, np.linalg.inv(H), np.ascontiguousarray(rve.positions), S,
    )  # fmt: skip
    sign = np.where(np.all(lo == l, axis=1), 1.0, -1.0)
    return keys.rows(i, j, image), sign


def pair_changes(before, after, bound: float) -> str:
    """Why LAMMPS's touching pairs ``after`` the injecting step are not those ``before`` it
    (the setup pass), or "" where they are, up to pairs whose normal force is within
    ``bound`` [N/m] (the overlap's round-off, ``kn LAMMPS_OVERLAP_ULPS eps_mach x_max``): a
    contact at eps = 0 (a rattler's) that the coordinates' round trip of a setup opens or
    closes.  ``before``, ``after``: ``(I, J, normal)`` of :func:`_pairs`.  Such a pair
    carries no force beyond round-off either way, and the comparison counts it
    (:attr:`FrictionRow.unmatched`)."""
    ids = [_pair_ids(I, J) for I, J, _ in (before, after)]
    out = []
    for (_, _, fn), mine, other, what in (
        (before, ids[0], ids[1], "left"),
        (after, ids[1], ids[0], "appeared"),
    ):
        lone = ~np.isin(mine, other)
        force = np.linalg.norm(np.asarray(fn, dtype=float).reshape(-1, 2)[lone], axis=1)
        if np.any(force > bound):
            out.append(
                f"{int(lone.sum())} pair(s) {what}, normal force up to {force.max():.2e} N/m "
                f"(round-off bound {bound:.2e})"
            )
    return "; ".join(out)


def _pair_ids(I, J) -> np.ndarray:
    """One integer per unordered pair of atom indices."""
    I, J = np.asarray(I, dtype=np.int64), np.asarray(J, dtype=np.int64)
    return np.minimum(I, J) * (1 << 32) + np.maximum(I, J)


class Injected:
    """A fresh LAMMPS instance holding a frictional state: the RVE at ``x = F X + w`` in the
    box of F, its history written by one step (module docstring).  :meth:`read` reads what
    LAMMPS computes from it, now or after further runs in :attr:`lmp` (e.g. damped
    dynamics); :meth:`close` (or ``with``) ends the instance.

    Parameters
    ----------
    rve, law
        The RVE and its frictional :class:`~coupler.micro.contact.law.ContactLaw`.
    F : ndarray (2, 2)
        The deformation (the box of ``F H M = Q h``, docs/theory.md (17)).
    w : ndarray (N, 2)
        Fluctuations [m] (12).
    key : ndarray (C, 4) int64, xi : ndarray (C,)
        The contacts and their history [m] (35).
    inject : bool
        False: zero velocities (the step writes no history).
    """

    def __init__(self, rve, law, F, w, key, xi, *, inject: bool = True, log: str | None = None):
        self.rve, self.law = rve, law
        self.box = RveInBox(rve, law, skin_fraction=SKIN_FRACTION, pair_list="granular",
                            after_setup=_after_setup, log=log)  # fmt: skip
        try:
            self._inject(deformation_batch(F, rve), w, key, xi, inject)
        except BaseException:
            self.box.close()
            raise

    @property
    def lmp(self):
        return self.box.lmp

    def _inject(self, F, w, key, xi, inject: bool) -> None:
        rve, box, n = self.rve, self.box, self.rve.n_particles
        _, boxes, Fp, plain = box.prepare(F)
        self.boxes, self.Fp = boxes, Fp
        self.Q, self.h = boxes.rotation[0], boxes.h[0]
        self.cell_map_inverse = boxes.cell_map_inverse[0].astype(float)
        self.extent = float(np.abs(self.h).sum(axis=1).max())  # the box's largest coordinate
        self.x_max = self.extent + 4.0 * float(rve.radii.max())
        box.set_bins(float(plain[0]))
        run_command_list(box.lmp, box.box_commands(self.h))
        lmp, ptr = box.lmp, box.pointers
        wp = np.ascontiguousarray(np.asarray(w, dtype=float) @ self.Q)  # Q^T w, row-wise
        place_relaxed_at(box.fractional, self.cell_map_inverse, self.h, wp, n, ptr.atom(b"x"),
                         ptr.atom(b"id"))  # fmt: skip
        for name in ("v", "omega"):
            lmp.numpy.extract_atom(name)[:n] = 0.0
        box.run()  # setup pass, zero history
        I, J, fn0, ft0, dx = _pairs(lmp)
        self.x_setup = _per_atom(lmp, n)[0]
        rkey, _ = _canonical(rve, I, J, dx, wp, Fp[0])
        at = keys.find(np.asarray(key, dtype=np.int64), rkey)
        target = np.where(at >= 0, np.asarray(xi, dtype=float)[np.maximum(at, 0)], 0.0)
        u, phi, residual = injection_velocities(I, J, dx, rve.radii, target, n)
        if inject:
            ids = np.asarray(lmp.numpy.extract_atom("id")[:n], dtype=np.int64) - 1
            lmp.numpy.extract_atom("v")[:n, :2] = u[ids] / TIMESTEP
            lmp.numpy.extract_atom("omega")[:n, 2] = phi[ids] / TIMESTEP
        run_command_list(lmp, load_template("rve_friction_inject").render_commands())
        I1, J1, fn1 = _pairs(lmp)[:3]
        bound = self.law.kn * LAMMPS_OVERLAP_ULPS * EPS * self.x_max
        why = pair_changes((I, J, fn0), (I1, J1, fn1), bound)
        if why:
            raise LammpsError(f"LAMMPS's touching pairs changed over the injecting step: {why}")
        for name in ("v", "omega"):
            lmp.numpy.extract_atom(name)[:n] = 0.0
        self.setup_tangential = float(np.abs(ft0).max(initial=0.0))
        self.injection_residual = residual if inject else float("nan")

    def fluctuations(self) -> np.ndarray:
        """LAMMPS's fluctuations w (N, 2) [m] (native frame) from its positions now."""
        ptr, n = self.box.pointers, self.rve.n_particles
        wp = fluctuations_at(self.box.fractional, self.cell_map_inverse, self.h,
                             np.linalg.inv(self.h), n, ptr.atom(b"x"), ptr.atom(b"id"))  # fmt: skip
        return wp @ self.Q.T

    def read(self) -> LammpsState:
        """What LAMMPS's last run computed (:class:`LammpsState`, native frame; ``moved``:
        since the setup pass)."""
        rve, law, lmp, Q = self.rve, self.law, self.lmp, self.Q
        I, J, fnl, ftl, dx = _pairs(lmp)
        x, f, torque = _per_atom(lmp, rve.n_particles)
        rkey, sign = _canonical(rve, I, J, dx, self.fluctuations() @ Q, self.Fp[0])
        P = self.box.virial_first_piola(self.Fp, self.box.pressure()[None], self.boxes)[0]
        fn = np.linalg.norm(fnl, axis=1)
        return LammpsState(
            key=rkey,
            normal=sign[:, None] * (fnl @ Q.T),
            tangential=sign[:, None] * (ftl @ Q.T),
            net_force=f @ Q.T,
            net_torque=torque,
            first_piola=P,
            at_cap=(np.linalg.norm(ftl, axis=1) >= (1.0 - CAP_MARGIN) * law.mu * fn) & (fn > 0),
            setup_tangential=self.setup_tangential,
            moved=float(np.abs(x - self.x_setup).max(initial=0.0)) / (EPS * self.extent),
            x_max=self.x_max,
            injection_residual=self.injection_residual,
        )

    def close(self) -> None:
        self.box.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def lammps_at(rve, law, F, w, key, xi, *, inject: bool = True, log: str | None = None):
    """LAMMPS's forces, torques and P at ``x = F X + w`` with the history ``xi`` (C,) [m] of
    the contacts ``key`` (C, 4), in a fresh instance (:class:`Injected`, the module
    docstring).  ``inject=False`` leaves the velocities at zero (the step then writes no
    history: the check that the comparison can fail)."""
    with Injected(rve, law, F, w, key, xi, inject=inject, log=log) as state:
        return state.read()


# ------------------------------------------------------------------ the comparison


@dataclass(frozen=True)
class FrictionRow:
    """One state: LAMMPS against native, relative to the force scale ``kn mean(eps)``
    (torques to ``kn mean(eps) r_mean``; the module docstring)."""

    label: str
    contacts: tuple[int, int]
    sliding: tuple[int, int]
    normal: float
    tangential: float
    first_piola: float
    net_force: float
    net_torque: float
    unmatched: float
    normal_bound: float
    injection_residual: float
    setup_tangential: float
    moved: float
    native_residual: float

    def worst(self) -> float:
        """The largest deviation: per-contact forces, P, net force and torque, and the force
        of a contact found on one side only."""
        return max(self.normal, self.tangential, self.first_piola, self.net_force,
                   self.net_torque, self.unmatched)  # fmt: skip

    def passed(self, tolerance: float = TOLERANCE) -> bool:
        """Every deviation within ``tolerance``, no tangential force from the setup pass,
        the atoms where they were (:attr:`LammpsState.moved`)."""
        return (
            self.worst() <= tolerance and self.setup_tangential == 0.0 and self.moved <= MOVE_ULPS
        )

    def as_dict(self) -> dict:
        """JSON-ready values (pairs as [native, lammps])."""
        return {
            "case": self.label,
            "contacts": list(self.contacts),
            "sliding": list(self.sliding),
            "dev_normal": self.normal,
            "dev_tangential": self.tangential,
            "dev_P": self.first_piola,
            "net_force": self.net_force,
            "net_torque": self.net_torque,
            "unmatched_force": self.unmatched,
            "normal_roundoff_bound": self.normal_bound,
            "injection_residual": self.injection_residual,
            "setup_tangential": self.setup_tangential,
            "moved_ulps": self.moved,
            "native_residual": self.native_residual,
        }


def _largest(a) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.abs(a).max(initial=0.0))


def check_state(rve, law, F, state, label: str = "", *, inject: bool = True) -> FrictionRow:
    """Native (:func:`native_at`) and LAMMPS (:func:`lammps_at`) at one frictional state
    (``state``: fluctuation, rotation, contacts, history; ``sliding`` where it has them)."""
    nat = native_at(rve, law, F, state)
    lam = lammps_at(rve, law, F, state["fluctuation"], nat.key, nat.xi, inject=inject)
    scale = nat.scale if nat.scale > 0 else 1.0
    moment = scale * float(np.mean(rve.radii))
    at = keys.find(nat.key, lam.key)
    hit = at >= 0
    k = at[hit]
    lone = np.setdiff1d(np.arange(len(nat.key)), k)
    unmatched = max(_largest(lam.normal[~hit] + lam.tangential[~hit]),
                    _largest(nat.normal[lone] + nat.tangential[lone]))  # fmt: skip
    sliding = 0
    if "sliding" in state:
        flags = np.asarray(state["sliding"], dtype=bool)
        sliding = int(flags[keys.find(np.asarray(state["contacts"]), nat.key)].sum())
    return FrictionRow(
        label=label,
        contacts=(len(nat.key), len(lam.key)),
        sliding=(sliding, int(lam.at_cap.sum())),
        normal=_largest(lam.normal[hit] - nat.normal[k]) / scale,
        tangential=_largest(lam.tangential[hit] - nat.tangential[k]) / scale,
        first_piola=relative_deviation(nat.first_piola, lam.first_piola),
        net_force=_largest(lam.net_force) / scale,
        net_torque=_largest(lam.net_torque) / moment,
        unmatched=unmatched / scale,
        normal_bound=law.kn * LAMMPS_OVERLAP_ULPS * EPS * lam.x_max / scale,
        injection_residual=lam.injection_residual,
        setup_tangential=lam.setup_tangential,
        moved=lam.moved,
        native_residual=max(_largest(nat.net_force) / scale, _largest(nat.net_torque) / moment),
    )


# ------------------------------------------------------------------ the states


#: the increments of :func:`frictional_states` (size of each)
INCREMENT = 1e-3
#: the rigid rotation of the last state [degrees]
ROTATION_DEGREES = 30.0


def _rotation(degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def rotate_state(state, Q: np.ndarray, F: np.ndarray):
    """``(Q F, state)`` with the state turned rigidly by Q: ``w Q^T``, ``theta + angle(Q)``,
    the same contacts and history (xi is objective, (34))."""
    angle = float(np.arctan2(Q[1, 0], Q[0, 0]))
    turned = state.replace(
        fluctuation=np.asarray(state["fluctuation"]) @ Q.T,
        rotation=np.asarray(state["rotation"]) + angle,
        deformation=Q @ np.asarray(state["deformation"]),
    )
    return Q @ F, turned


def frictional_states(rve, law) -> list[tuple[str, np.ndarray, object]]:
    """``(label, F, state)``: frictional states of ``rve`` under ``law`` from the native
    frictional engine (relaxed/frictional_engine.py), from the RVE relaxed at F = I
    (frictionless, zero history): that start; one increment of simple shear 12
    (``INCREMENT``); a second increment, uniaxial compression 11 and shear 12, from the
    first; the second turned rigidly by ``ROTATION_DEGREES`` (LAMMPS's frame then differs
    from the RVE's); one increment of shear 12 of ``3 INCREMENT`` from the start (more
    contacts slide)."""
    from coupler.micro.relaxed import native as R
    from coupler.micro.relaxed.frictional_engine import evaluate, frictional_state

    start = frictional_state(rve, R.evaluate(rve, np.eye(2), R.initial_state(rve)).state)
    shear = np.array([[0.0, 1.0], [0.0, 0.0]])
    F1 = np.eye(2) + INCREMENT * shear
    one = evaluate(rve, law, F1, start, tangent=False).state
    F2 = F1 + INCREMENT * (shear - np.diag([1.0, 0.0]))
    two = evaluate(rve, law, F2, one, tangent=False).state
    F3, three = rotate_state(two, _rotation(ROTATION_DEGREES), F2)
    F4 = np.eye(2) + 3.0 * INCREMENT * shear
    four = evaluate(rve, law, F4, start, tangent=False).state
    h = f"{INCREMENT:g}"
    return [
        ("relaxed at I, no history", np.eye(2), start),
        (f"shear 12 {h}", F1, one),
        (f"then compr. 11 + shear 12 {h}", F2, two),
        (f"the same, rotated {ROTATION_DEGREES:g} deg", F3, three),
        (f"shear 12 {3 * INCREMENT:g}", F4, four),
    ]


def crosscheck_friction(rve, law, states=None) -> list[FrictionRow]:
    """:func:`check_state` at every state (default :func:`frictional_states`)."""
    states = frictional_states(rve, law) if states is None else states
    return [check_state(rve, law, F, st, label) for label, F, st in states]


def format_table(rows: list[FrictionRow], tolerance: float = TOLERANCE) -> str:
    """Plain-text table; pairs are native/LAMMPS."""
    head = (
        f"{'state':<32} {'contacts':>9} {'sliding':>8} {'dev f_n':>8} {'dev f_t':>8} "
        f"{'dev P':>8} {'net f':>8} {'net tau':>8} {'inject':>8}"
    )
    lines = [
        "frictional states in LAMMPS (history injected) against native; pairs are "
        "native/LAMMPS; forces relative to kn mean(eps), torques to kn mean(eps) r_mean",
        head,
    ]
    for r in rows:
        lines.append(
            f"{r.label:<32} {f'{r.contacts[0]}/{r.contacts[1]}':>9} "
            f"{f'{r.sliding[0]}/{r.sliding[1]}':>8} {r.normal:8.1e} {r.tangential:8.1e} "
            f"{r.first_piola:8.1e} {r.net_force:8.1e} {r.net_torque:8.1e} "
            f"{r.injection_residual:8.1e}"
        )
    bad = [r.label for r in rows if not r.passed(tolerance)]
    bound = max((r.normal_bound for r in rows), default=0.0)
    lines.append(
        f"LAMMPS's overlap round-off bound on f_n: {bound:.1e}; tolerance {tolerance:g}; "
        + ("every state within" if not bad else f"{len(bad)} state(s) outside: {', '.join(bad)}")
    )
    return "\n".join(lines)
