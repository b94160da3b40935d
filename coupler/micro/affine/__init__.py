"""The affine (Taylor) engines, docs/theory.md (1)-(11).

* :mod:`~coupler.micro.affine.native` -- numba, SIMD across the Gauss-point batch;
* :mod:`~coupler.micro.affine.lammps` -- LAMMPS with a triclinic box set to F, its
  compiled neighbour sums in :mod:`~coupler.micro.affine.lammps_kernels`.
"""
