"""The lab's runner room: builds agents, trains and evaluates them, and writes job records.

Modules:
    * :mod:`~gdc_wrappers.lab.runner.agents` - every variant of the experiments, built by name.
    * :mod:`~gdc_wrappers.lab.runner.evaluation` - deterministic evaluation episodes.
    * :mod:`~gdc_wrappers.lab.runner.boundary_data` - rollouts for GDC-Dynamic's predictor.
    * :mod:`~gdc_wrappers.lab.runner.sweep` - the resumable, cached sweep runner.
"""
