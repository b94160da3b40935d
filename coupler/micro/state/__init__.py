"""The per-Gauss-point state of path-dependent engines.

* :mod:`~coupler.micro.state.store` -- named arrays (``MicroState``), committed and trial per
  Gauss point (``StateStore``), stacked for files and MPI;
* :mod:`~coupler.micro.state.engine` -- the trial/commit batch both relaxed engines share;
* :mod:`~coupler.micro.state.distributed` -- the engine whose Gauss points live on MPI ranks;
* :mod:`~coupler.micro.state.rearrangements` -- which Gauss points jumped to another minimum.
"""
