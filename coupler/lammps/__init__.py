"""LAMMPS as a service, in one place.

* :mod:`~coupler.lammps.runtime` -- import order, private instances, the input templates of
  ``lammps_inputs/``;
* :mod:`~coupler.lammps.data` -- LAMMPS data files (``atom_style sphere``) read and written
  through LAMMPS itself;
* :mod:`~coupler.lammps.box` -- the restricted-triclinic box of F (``F H M = Q h``);
* :mod:`~coupler.lammps.limits` -- what the engines may ask of LAMMPS (list sizes, ghosts,
  bins) and how an F is refused beyond them;
* :mod:`~coupler.lammps.neighbours` -- LAMMPS's neighbour lists and atom arrays read from
  compiled code;
* :mod:`~coupler.lammps.instance` -- one RVE in a LAMMPS box: the instance both LAMMPS
  engines (affine and relaxed) use by composition.

The macro solver never imports this package (tests/test_layering.py).
"""
