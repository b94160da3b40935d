"""Who can touch (docs/theory.md (2)-(4), (13)).

* :mod:`~coupler.micro.geometry.candidates` -- the reference candidate list of the affine
  RVE, complete for every F with sigma_min(F) above its stretch limit;
* :mod:`~coupler.micro.geometry.deformed` -- the search in the deformed, reduced cell for
  strongly distorted F;
* :mod:`~coupler.micro.geometry.neighbours` -- the Verlet lists of the relaxed RVE.
"""
