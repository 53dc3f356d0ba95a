"""The lab's runner room: builds agents, trains and evaluates them, and writes job records.

Modules:
    * :mod:`~gdc_wrappers.lab.runner.agents` - every variant of the experiments, built by name.
    * :mod:`~gdc_wrappers.lab.runner.train` - the one train-and-evaluate path (a typed
      run in, the trained agent and its evaluations out).
    * :mod:`~gdc_wrappers.lab.runner.jobs` - the job functions (``trap``, ``compare``,
      ``safety``, ``scripted``): a job's setting in, its record's result out.
    * :mod:`~gdc_wrappers.lab.runner.probes` - kappa rollouts, risk fields and the
      safety-margin check of a trained agent.
    * :mod:`~gdc_wrappers.lab.runner.evaluation` - deterministic evaluation episodes.
    * :mod:`~gdc_wrappers.lab.runner.boundary_data` - rollouts for GDC-Dynamic's predictor.
    * :mod:`~gdc_wrappers.lab.runner.sweep` - the resumable, cached sweep runner.

Nothing here imports :mod:`gdc_wrappers.lab.reports`: a record is all the reports see of a run.
"""
