"""The checks of :func:`gdc_theory.report.verify`, one module per claim of the source.

* :mod:`.base` - :class:`~gdc_theory.claims.base.ClaimResult`, the verdicts and
  :func:`~gdc_theory.claims.base.decide`, shared by every check.
* :mod:`.lemma31` - Lemma 3.1: the exactly mollified risk, and no mollifier.
* :mod:`.estimator` - Lemma 3.1 for the Monte-Carlo estimators GDC runs.
* :mod:`.lemma32` - Lemma 3.2: gradient and Hessian bounds via spectral norms.
* :mod:`.theorem33` - Theorem 3.3: source settings, Algorithm 1, eq. 2.4, fixed sigma, lag.
* :mod:`.prop41` - Proposition 4.1: printed, corrected, rollouts, calibrated margin.
* :mod:`.margin` - App. K's logged contraction margin.

Each module's ``check`` takes the inputs :func:`~gdc_theory.report.verify` builds and returns
its :class:`~gdc_theory.claims.base.ClaimResult` list. The numerical work lives in the modules
of :mod:`gdc_theory`; these modules turn its numbers into verdicts.
"""
