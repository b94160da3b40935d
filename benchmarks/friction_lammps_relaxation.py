"""Can LAMMPS's damped dynamics reproduce the native frictional incremental problem?
(issue 23 item 7b; docs/friction.md, "Cross-checks against LAMMPS").

For one increment F_n -> F from a committed state of the example RVE:

* native: the incremental problem (docs/theory.md (30)-(37)), the one-step return mapping
  from the committed history over the whole increment (35);
* LAMMPS: the native predictor (committed w, theta turned by the increment's rotation) and
  its history xi_n + du_t (34), capped (35), injected into a fresh instance
  (coupler.validation.crosscheck_friction.Injected: the forces are then the native ones to
  round-off), then damped dynamics at the fixed box (lammps_inputs/rve_friction_damped.lmp)
  in which LAMMPS accumulates the history along the relaxation path, with two dampings;
* native one-step with LAMMPS's slip over the relaxation (|l| dphi - R_i dth_i - R_j dth_j,
  full radii, for the rotations from the predictor on): the attribution of the stick case.

Prints, per case: contacts, sliding (native) and at the cap (LAMMPS), P of LAMMPS against
native (relative, and relative to the increment of P), LAMMPS at the two dampings, and LAMMPS
against the native problem with LAMMPS's slip.  Run: python benchmarks/friction_lammps_relaxation.py
"""

from __future__ import annotations

import numpy as np
import scipy.optimize as so

from coupler.lammps.runtime import load_template, run_command_list
from coupler.micro.contact import ContactLaw, keys
from coupler.micro.relaxed import native as R
from coupler.micro.relaxed.frictional import Problem, predictor
from coupler.micro.relaxed.frictional_engine import committed_of, evaluate, frictional_state
from coupler.rve import example_rve_path, load_rve
from coupler.validation.crosscheck import relative_deviation
from coupler.validation.crosscheck_friction import Injected

#: damping of the velocities [sqrt(kn m)] (angular: times r_mean^2), time step [sqrt(m/kn)]
DAMPINGS = (0.5, 0.05)
TIMESTEP = 0.05
CHUNK, MAX_STEPS, TARGET = 2000, 400_000, 1e-10


def lammps_relaxed(rve, law, F, committed, gamma):
    """LAMMPS from the injected predictor: P, contact keys, at-cap mask, steps."""
    c = committed_of(rve, committed)
    w, th = predictor(F, c)
    it = Problem(rve, law, F, c, R.NeighbourCache(rve)).at(w, th)
    key = keys.rows(it.nb.i[it.sel], it.nb.j[it.sel], it.nb.image[it.sel])
    rref = float(np.mean(rve.radii))
    with Injected(rve, law, F, w, key, it.xi) as state:
        g = float(gamma * np.sqrt(law.kn))
        run_command_list(
            state.lmp,
            load_template("rve_friction_damped").render_commands(
                timestep=float(TIMESTEP / np.sqrt(law.kn)), gamma=g, gamma_rotation=g * rref**2
            ),
        )
        scale = law.kn * float(np.mean(it.eps))
        steps = 0
        while steps < MAX_STEPS:
            run_command_list(state.lmp, [f"run {CHUNK} post no"])
            steps += CHUNK
            s = state.read()
            if (
                max(np.abs(s.net_force).max() / scale, np.abs(s.net_torque).max() / (scale * rref))
                < TARGET
            ):
                break
        return s, steps


def native_with_lammps_slip(rve, law, F, committed, result):
    """P of the native one-step problem on the native result's contacts, all sticking, with
    LAMMPS's slip for the rotations from the predictor on (du - (eps/2)(dth_i + dth_j))."""
    it = result.relaxation.iterate
    nb, sel = it.nb, it.sel
    i, j, L = nb.i[sel], nb.j[sel], nb.branch[sel]
    c = committed_of(rve, committed)
    xin = keys.carry(c.key, c.xi, keys.rows(i, j, nb.image[sel]))[:, 0]
    th_pred = predictor(F, c)[1]
    r, N, rref = rve.radii, rve.n_particles, float(np.mean(rve.radii))

    def forces(q):
        w, th = q[: 2 * N].reshape(N, 2), q[2 * N :] / rref
        l = L @ F.T + w[j] - w[i]
        ln = L @ c.F.T + c.w[j] - c.w[i]
        d = np.linalg.norm(l, axis=1)
        n = l / d[:, None]
        t = np.column_stack([-n[:, 1], n[:, 0]])
        eps = r[i] + r[j] - d
        dphi = np.arctan2(ln[:, 0] * l[:, 1] - ln[:, 1] * l[:, 0], np.sum(ln * l, axis=1))
        ai, aj = r[i] - eps / 2, r[j] - eps / 2
        du = ai * (dphi - th[i] + c.theta[i]) + aj * (dphi - th[j] + c.theta[j])
        du -= 0.5 * eps * (th[i] - th_pred[i] + th[j] - th_pred[j])
        ft = law.kt * (xin + du)
        f = -law.kn * eps[:, None] * n + ft[:, None] * t
        g = np.zeros((N, 3))
        np.add.at(g[:, :2], j, f)
        np.add.at(g[:, :2], i, -f)
        np.add.at(g[:, 2], i, -ai * ft / rref)
        np.add.at(g[:, 2], j, -aj * ft / rref)
        return g, f

    q0 = np.concatenate([it.w.ravel(), rref * it.theta])
    free = np.ones(3 * N, dtype=bool)
    free[:2] = False  # particle 0's translation pinned

    def residual(x):
        q = q0.copy()
        q[free] = x
        return np.concatenate([forces(q)[0][:, :2].ravel()[2:], forces(q)[0][:, 2]])

    x = so.root(residual, q0[free], method="hybr", options={"xtol": 1e-14}).x
    q = q0.copy()
    q[free] = x
    return np.einsum("ca,cb->ab", forces(q)[1], L) / rve.volume


def main():
    rve = load_rve(example_rve_path())
    start = frictional_state(rve, R.evaluate(rve, np.eye(2), R.initial_state(rve)).state)
    shear = np.array([[0.0, 1.0], [0.0, 0.0]])
    print(
        f"{'mu':>4} {'increment':<24} {'contacts':>8} {'slide/cap':>9} {'dP':>8} "
        f"{'dP/|dPinc|':>10} {'P(damping)':>10} {'vs LAMMPS slip':>14} {'steps':>6}"
    )
    for mu in (0.3, 0.1, 50.0):
        law = ContactLaw.from_rve(rve, mu=mu)
        F1 = np.eye(2) + 1e-3 * shear
        one = evaluate(rve, law, F1, start, tangent=False).state
        cases = [
            ("I -> shear 1e-5", np.eye(2) + 1e-5 * shear, start),
            ("I -> shear 1e-4", np.eye(2) + 1e-4 * shear, start),
            ("I -> compr. 11 1e-4", np.eye(2) - 1e-4 * np.diag([1.0, 0.0]), start),
            ("I -> shear 1e-3", F1, start),
            ("s1e-3 -> +1e-4", F1 + 1e-4 * shear, one),
            ("s1e-3 -> -1e-4", F1 - 1e-4 * shear, one),
        ]
        for label, F, committed in cases:
            nat = evaluate(rve, law, F, committed, tangent=False)
            it = nat.relaxation.iterate
            Pn = native_before(rve, law, committed)
            runs = [lammps_relaxed(rve, law, F, committed, g) for g in DAMPINGS]
            (s, steps), (s2, _) = runs
            dP = relative_deviation(nat.first_piola, s.first_piola)
            inc = np.abs(s.first_piola - nat.first_piola).max() / np.abs(nat.first_piola - Pn).max()
            conv = "-"
            if nat.sliding == 0 and not s.at_cap.any():
                Pl = native_with_lammps_slip(rve, law, F, committed, nat)
                conv = f"{relative_deviation(Pl, s.first_piola):.1e}"
            print(
                f"{mu:4g} {label:<24} {len(it.sel):>4}/{len(s.key):<3} "
                f"{f'{nat.sliding}/{int(s.at_cap.sum())}':>9} {dP:8.1e} {inc:10.1e} "
                f"{relative_deviation(s.first_piola, s2.first_piola):10.1e} {conv:>14} {steps:>6}",
                flush=True,
            )


def native_before(rve, law, committed):
    """P (38) at the committed state itself."""
    c = committed_of(rve, committed)
    it = Problem(rve, law, c.F, c, R.NeighbourCache(rve)).at(c.w, c.theta)
    return np.einsum("ca,cb->ab", it.force, it.nb.branch[it.sel]) / rve.volume


if __name__ == "__main__":
    main()
