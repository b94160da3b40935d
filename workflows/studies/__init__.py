"""Studies over RVEs and scenes.

* :mod:`~workflows.studies.study` -- the RVE study (``twoscale rve study``), its cases and
  figures;
* :mod:`~workflows.studies.tradeoff` -- the speed/accuracy trade-off of the RVE study;
* :mod:`~workflows.studies.isotropy` -- does a uniform contact normal density mean an
  isotropic response;
* :mod:`~workflows.studies.biaxial_set` -- the biaxial element test over RVE sets, as a job
  array; :mod:`~workflows.studies.element_test` -- one material point's element test;
* :mod:`~workflows.studies.tasks` -- the generic job-array runner the studies use.
"""
