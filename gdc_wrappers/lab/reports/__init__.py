"""The lab's report room: tables, figures and markdown computed from job records.

Modules:
    * :mod:`~gdc_wrappers.lab.reports.summaries` - the Optimal Trap experiments' tables and figures.
    * :mod:`~gdc_wrappers.lab.reports.safety` - the Safety-Gymnasium tables.
    * :mod:`~gdc_wrappers.lab.reports.comparison` - the tables and figure of ``gdc compare``.
    * :mod:`~gdc_wrappers.lab.reports.draws` - one row pooled over every experiment that trained it alike.
    * :mod:`~gdc_wrappers.lab.reports.markdown` - ``RESULTS.md``'s generated tables.
    * :mod:`~gdc_wrappers.lab.reports.plotting` - trajectory plots over the arena.
    * :mod:`~gdc_wrappers.lab.reports.stats` - statistics and table cells they share.

Reports read records (:mod:`gdc_wrappers.lab.records`) and never train: nothing here
imports :mod:`gdc_wrappers.lab.runner`.
"""
