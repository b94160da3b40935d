"""The LAMMPS engine with relaxed kinematics: one committed state per Gauss point (§7).

The same interface and state objects as the native relaxed engine
(:class:`coupler.micro.relaxed.native.RelaxedNativeEngine`): batch index m is Gauss
point m; ``evaluate(F)`` relaxes each F[m] in LAMMPS from the committed state of
Gauss point m (:func:`coupler.micro.relaxed.lammps_minimiser.evaluate`, a pure function of
(F, w_n)) and records the trial; :meth:`commit` makes the trials committed,
:meth:`discard` forgets them.  The initial committed state is the RVE relaxed
in LAMMPS at F = I from its file positions.  A state committed by one engine can
be handed to the other (``store``): both hold ``fluctuation`` (N, d) [m] in the
frame of F and ``rattler`` (N,) bool.
"""

from __future__ import annotations

import numpy as np

from coupler.micro.relaxed import lammps_minimiser as lr
from coupler.micro.relaxed.native import RelaxedResult, initial_state
from coupler.micro.state.engine import RelaxedStateEngine
from coupler.rve import RVE


class RelaxedLammpsEngine(RelaxedStateEngine):
    """LAMMPS engine with relaxed kinematics (docs/theory.md §7); implements ``MicroEngine``.

    The batch, trials, commits and contacts are :class:`RelaxedStateEngine`'s.

    Parameters
    ----------
    rve : RVE
    **options
        Passed to :class:`~coupler.micro.affine.lammps.LammpsEngine` (``comm``, ``log``, ...).

    Attributes
    ----------
    last_iterations, last_rattlers, last_fire_steps : ndarray (M,) int
        Newton iterations, rattlers and FIRE steps of the last batch.
    """

    name = "lammps"
    kinematics = "relaxed"

    def __init__(self, rve: RVE, **options):
        self.rve = rve
        self.lammps = lr.LammpsRelaxer(rve, **options)

    def _relax_start(self) -> RelaxedResult:
        """The RVE relaxed in LAMMPS at F = I from its file positions."""
        return lr.evaluate(
            self.lammps, np.eye(self.rve.dimension), initial_state(self.rve), tangent=False
        )

    def _relax_batch(self, F, committed, tangent: bool):
        """Gauss point after Gauss point in the one LAMMPS instance (a generator: each
        trial is recorded before the next relaxation starts)."""
        return (
            lr.evaluate(self.lammps, F[m], committed[m], tangent=tangent) for m in range(len(F))
        )

    def _relax_contacts(self, F, state) -> RelaxedResult:
        """Pairs, images and reference branches as the native engine names them; current
        branches, overlaps and forces from LAMMPS's positions, in the frame of F."""
        return lr.evaluate(self.lammps, F, state, tangent=False)

    def close(self) -> None:
        self.lammps.close()
