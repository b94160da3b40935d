"""The generic run loop of every scene.

* :mod:`~workflows.run.runner` -- the loop over load steps (Newton, cuts, commits,
  checkpoints, progress);
* :mod:`~workflows.run.settings` -- the engine, solver and output settings of a run;
* :mod:`~workflows.run.scene_file` -- scene files and ``--set`` overrides, one set of checks;
* :mod:`~workflows.run.checkpoint` -- checkpoints and restarts;
* :mod:`~workflows.run.state_steps` -- the steps whose micro states a run keeps;
* :mod:`~workflows.run.data` -- what the loop hands to the writers (``Run``, ``StepData``).
"""
