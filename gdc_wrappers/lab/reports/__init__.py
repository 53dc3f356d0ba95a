"""The lab's report room: tables, figures and markdown computed from job records.

Modules:
    * :mod:`~gdc_wrappers.lab.reports.summaries` - the Optimal Trap experiments' tables and figures.
    * :mod:`~gdc_wrappers.lab.reports.safety` - the Safety-Gymnasium tables.
    * :mod:`~gdc_wrappers.lab.reports.comparison` - the tables of ``gdc compare``.
    * :mod:`~gdc_wrappers.lab.reports.draws` - one row pooled over every experiment that trained it alike.
    * :mod:`~gdc_wrappers.lab.reports.plotting` - trajectory plots over the arena.
"""
