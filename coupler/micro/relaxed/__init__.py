"""The relaxed RVE, docs/theory.md §7.

* :mod:`~coupler.micro.relaxed.model` -- E, g, K_ww, B and A_w of a contact set (compiled);
* :mod:`~coupler.micro.relaxed.newton` -- the minimiser (Newton with a descent-safe shift,
  warm start, saddle escape), with :mod:`~coupler.micro.relaxed.ldl` (block LDL^T) and
  :mod:`~coupler.micro.relaxed.fire` (FIRE for rearrangements);
* :mod:`~coupler.micro.relaxed.native` -- rattlers, the condensed tangent (16) and the native
  relaxed engine;
* :mod:`~coupler.micro.relaxed.lammps` -- the LAMMPS relaxed engine, its minimiser
  (:mod:`~coupler.micro.relaxed.lammps_minimiser`), its LAMMPS instance
  (:mod:`~coupler.micro.relaxed.lammps_instance`) and compiled readers
  (:mod:`~coupler.micro.relaxed.lammps_kernels`).
"""
