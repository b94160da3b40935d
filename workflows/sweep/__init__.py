"""Scene sweeps as job arrays: a grid over a scene's keys, one scene run per task.

``twoscale sweep SWEEP.toml --out DIR`` (docs/study.md, "The scene-level trade"):

* :mod:`workflows.sweep.spec` reads and checks the sweep file and expands its grid
  into the ordered task list;
* :mod:`workflows.sweep.scenes` runs one scene from a dict of overrides (the adapter
  the sweep knows scenes through) and reads its outputs;
* :mod:`workflows.sweep.runner` freezes the tasks (``tasks.json``) and runs them on
  the job-array runner :mod:`workflows.studies.tasks` (a task done is skipped);
* :mod:`workflows.sweep.stats` and :mod:`workflows.sweep.merge` reduce the finished
  tasks to the table (mean +- standard error over the RVEs of a configuration, error
  against the reference, cost) and the recommendation; :mod:`workflows.sweep.plots`
  draws it;
* :mod:`workflows.sweep.sbatch` fills in the SLURM scripts shipped beside it.
"""
