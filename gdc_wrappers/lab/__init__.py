"""The lab: agents by name, experiment jobs, the sweep runner, evaluation, figures.

Modules:
    * :mod:`~gdc_wrappers.lab.runner.agents` - every variant of the experiments, built by name.
    * :mod:`~gdc_wrappers.lab.experiments` - the source's experiments as sweep jobs.
    * :mod:`~gdc_wrappers.lab.runner.sweep` - the resumable, cached sweep runner.
    * :mod:`~gdc_wrappers.lab.runner.evaluation` - deterministic evaluation episodes.
    * :mod:`~gdc_wrappers.lab.runner.boundary_data` - rollouts for GDC-Dynamic's predictor.
    * :mod:`~gdc_wrappers.lab.reports.summaries` - tables and figures from finished sweeps.
    * :mod:`~gdc_wrappers.lab.reports.plotting` - risk fields and trajectory plots.

The lab imports the core, the adapters and the environments; only the ``cli`` imports the lab.
"""
