"""The lab: the source's experiments, run and reported.

Two rooms, by the direction of data, and what they share:

* :mod:`gdc_wrappers.lab.runner` builds agents by name, trains and evaluates them (one
  path for every job kind, :mod:`~gdc_wrappers.lab.runner.train`), and writes one record
  per job through the resumable sweep runner (:mod:`~gdc_wrappers.lab.runner.sweep`).
* :mod:`gdc_wrappers.lab.reports` reads records and summaries and writes tables, figures
  and markdown; it never trains and imports nothing of the runner.
* :mod:`~gdc_wrappers.lab.settings` (typed job settings, budgets, the experiments' fixed
  choices) and :mod:`~gdc_wrappers.lab.records` (the record format) are what both read.

On top of both: :mod:`~gdc_wrappers.lab.experiments` defines the source's experiments as
jobs at a budget and runs and summarises them (``gdc experiment``), and
:mod:`~gdc_wrappers.lab.compare` runs ``gdc compare``.

The lab imports the core, the adapters and the environments; only the ``cli`` imports the lab.
"""
