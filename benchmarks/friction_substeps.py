"""Sub-steps of a macro increment of the frictional relaxed RVE: how the response converges
as the sub-step shrinks, what it costs, and the tangent against central differences
(issue 23 item 2; docs/friction.md, "Sub-steps of a macro increment").

For one increment from the example RVE (70 discs) relaxed at F = I, per case and S = 1, 2,
4, .., 256: the contacts that slide in the last sub-step, |P_S - P_2S| and |P_S - P_256|
(Frobenius, relative to |P_256|), the work dissipated [J/m], the seconds of one evaluation
with its tangent, and max |A - A_cd| / max |A| (A_cd: central differences, h = 1e-8).
Run: python benchmarks/friction_substeps.py
"""

from __future__ import annotations

import time

import numpy as np

from coupler.micro import make_engine
from coupler.micro.contact import ContactLaw
from coupler.micro.relaxed.frictional_engine import evaluate, frictional_state
from coupler.micro.relaxed.native import NeighbourCache
from coupler.rve import example_rve_path, load_rve

SHEAR = np.array([[0.0, 1.0], [0.0, 0.0]])
MIXED = np.array([[-0.6, 0.3], [0.2, 0.1]]) / np.linalg.norm([-0.6, 0.3, 0.2, 0.1])
CASES = {"mu 0.3, shear F12 = 1e-2": (0.3, SHEAR), "mu 0.5, mixed 1e-2": (0.5, MIXED)}
SUBSTEPS = (1, 2, 4, 8, 16, 32, 64, 128, 256)
HEAD = (
    "| S | sliding | \\|P_S - P_2S\\| | \\|P_S - P_256\\| | dissipation [J/m] | s/eval "
    "| A vs c.d. |"
)


def central_tangent(rve, law, F, state, cache, S, h=1e-8):
    A = np.zeros((4, 4))
    for k in range(4):
        dF = np.zeros(4)
        dF[k] = h
        P = [
            evaluate(rve, law, F + s * dF.reshape(2, 2), state, substeps=S, neighbours=cache,
                     tangent=False).first_piola
            for s in (1, -1)
        ]  # fmt: skip
        A[:, k] = ((P[0] - P[1]) / (2 * h)).ravel()
    return A


def main() -> None:
    rve = load_rve(example_rve_path())
    state = frictional_state(
        rve, make_engine("native", rve, kinematics="relaxed").store.committed(0)
    )
    cache = NeighbourCache(rve)
    for name, (mu, D) in CASES.items():
        law = ContactLaw(rve.kn, mu=mu)
        F = np.eye(2) + 1e-2 * D
        evaluate(rve, law, F, state, neighbours=cache)  # compiled, cache warm
        out, seconds = {}, {}
        for S in SUBSTEPS:
            t = time.perf_counter()
            out[S] = evaluate(rve, law, F, state, substeps=S, neighbours=cache)
            seconds[S] = time.perf_counter() - t
        ref = out[SUBSTEPS[-1]].first_piola
        scale = np.linalg.norm(ref)
        print(f"\n{name}\n")
        print(HEAD)
        print("|---|---|---|---|---|---|---|")
        for S in SUBSTEPS:
            P = out[S].first_piola
            nxt = (
                f"{np.linalg.norm(P - out[2 * S].first_piola) / scale:.1e}" if 2 * S in out else ""
            )
            err = f"{np.linalg.norm(P - ref) / scale:.1e}" if S != SUBSTEPS[-1] else ""
            A = out[S].tangent.reshape(4, 4)
            cd = np.abs(A - central_tangent(rve, law, F, state, cache, S)).max() / np.abs(A).max()
            print(f"| {S} | {out[S].sliding} | {nxt} | {err} | {out[S].dissipation:.4e} | "
                  f"{seconds[S]:.3f} | {cd:.0e} |")  # fmt: skip


if __name__ == "__main__":
    main()
