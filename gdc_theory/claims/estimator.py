"""Lemma 3.1 for the Monte-Carlo estimators GDC runs, in :func:`~gdc_theory.report.verify`.

Contents:
    * :func:`check` - the claims ``Lemma 3.1 (first-order Stein, sup norm)``, ``(first-order
      Stein, C^1 norm)``, ``(zero-order Stein, sup norm)`` and ``(softplus surrogate)``
      (numbers from :mod:`gdc_theory.estimator_risk`): Lemma 3.1's conclusion asked of the
      project's estimators, not claims of the source (``kind="project"``).
    * :func:`first_order_sup_verdict`, :func:`first_order_C1_verdict`,
      :func:`zero_order_sup_verdict`, :func:`softplus_surrogate_verdict` - each claim's verdict
      from its numbers (``check`` and the tests call them).
    * :class:`EstimatorSettings` - the settings of the checks.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gdc_theory.claims.base import CheckInputs, ClaimResult, Verdict, decide, sci

__all__ = [
    "EstimatorSettings",
    "check",
    "first_order_C1_verdict",
    "first_order_sup_verdict",
    "softplus_surrogate_verdict",
    "zero_order_sup_verdict",
]


@dataclass(frozen=True)
class EstimatorSettings:
    """The settings of the estimator checks (:meth:`for_run` gives those of a run).

    Attributes:
        omegas: the sine-bump frequencies beside ``sqrt(2)/eps`` (``eps`` the run's bandwidth).
        delta: the sine bump's amplitude (the sup-norm change of Q).
        fallback_preset: the :class:`~gdc_wrappers.config.GDCConfig` preset (with the run's
            ``k`` and ``c``) of the Stein estimators when the run's mollifier is not one.
        softplus_omegas: the sine-bump frequencies of the softplus surrogate's check.
    """

    omegas: tuple[float, ...] = (100.0, 1e3, 1e4)
    delta: float = 1e-4
    fallback_preset: str = "relu"
    softplus_omegas: tuple[float, ...] = (10.0, 100.0, 1000.0)

    @classmethod
    def for_run(cls, quick: bool) -> EstimatorSettings:
        """The settings of a run (the same for a quick one)."""
        return cls()


def _grows_beyond(
    omegas: Sequence[float], sup_ratios: Sequence[float], exact_constant: float
) -> bool:
    order = np.argsort(omegas)  # sqrt(2)/eps need not be the smallest frequency
    grows = bool(np.all(np.diff(np.asarray(sup_ratios)[order]) > 0))
    return grows and max(sup_ratios) > exact_constant


def first_order_sup_verdict(
    in_scope: bool, omegas: Sequence[float], sup_ratios: Sequence[float], exact_constant: float
) -> Verdict:
    """``Lemma 3.1 (first-order Stein, sup norm)``: ``"false"`` when the sine-bump ratios, taken
    in increasing ``omega``, keep growing and end above the exact mollifier's constant;
    ``"vacuous"`` when the configuration is out of the constants' scope
    (:func:`~gdc_theory.estimator_risk.estimator_scope`).

    Example:
        >>> first_order_sup_verdict(True, [100.0, 10.0], [300.0, 150.0], 200.0)
        'false'
    """
    return decide(in_scope, not _grows_beyond(omegas, sup_ratios, exact_constant))


def first_order_C1_verdict(
    in_scope: bool, C1_ratios: Sequence[float], C1_constant: float
) -> Verdict:
    """``Lemma 3.1 (first-order Stein, C^1 norm)``: ``"holds"`` when no ``C^1`` ratio exceeds the
    sample set's constant (up to a relative ``1e-6``); ``"vacuous"`` out of scope."""
    return decide(in_scope, max(C1_ratios) <= C1_constant * (1 + 1e-6))


def zero_order_sup_verdict(
    in_scope: bool, sup_ratios: Sequence[float], sup_constant: float
) -> Verdict:
    """``Lemma 3.1 (zero-order Stein, sup norm)``: ``"holds"`` when no sup-norm ratio exceeds
    the sample set's constant (up to a relative ``1e-6``); ``"vacuous"`` out of scope."""
    return decide(in_scope, max(sup_ratios) <= sup_constant * (1 + 1e-6))


def softplus_surrogate_verdict(
    available: bool, c: float, omegas: Sequence[float], sup_ratios: Sequence[float]
) -> Verdict:
    """``Lemma 3.1 (softplus surrogate)``: ``"not applicable"`` when
    :class:`~gdc_wrappers.config.GDCConfig` does not accept ``mollifier="softplus"``; otherwise
    ``"false"`` when the sine-bump ratios (increasing ``omegas``) keep growing and the last
    reaches half of ``c omega^2`` (``omega`` when ``c = 0``): no sup-norm constant exists.

    Example:
        >>> softplus_surrogate_verdict(True, 0.5, [10.0, 100.0], [50.5, 4996.0])
        'false'
        >>> softplus_surrogate_verdict(True, 0.5, [10.0, 100.0], [50.5, 60.0])
        'holds'
    """
    if not available:
        return "not applicable"
    w = float(max(omegas))
    floor = 0.5 * (c * w * w if c > 0 else w)
    order = np.argsort(omegas)
    grows = bool(np.all(np.diff(np.asarray(sup_ratios, dtype=float)[order]) > 0))
    return decide(True, not (grows and max(sup_ratios) >= floor))


def _softplus_available() -> bool:
    from gdc_wrappers.config import GDCConfig

    try:
        GDCConfig(mollifier="softplus")  # type: ignore[arg-type]
    except (ValueError, TypeError):
        return False
    return True


def check(inputs: CheckInputs, settings: EstimatorSettings | None = None) -> list[ClaimResult]:
    """The Lemma 3.1 claims on the kappa estimators GDC runs, on ``inputs.critic``'s batch
    (``settings``: :meth:`EstimatorSettings.for_run` of ``inputs.quick`` when not given)."""
    from gdc_theory.estimator_risk import estimator_sine_probe
    from gdc_wrappers.config import GDCConfig

    s = EstimatorSettings.for_run(inputs.quick) if settings is None else settings
    cfg = inputs.config
    critic, obs, act = inputs.critic, inputs.obs, inputs.actions
    stein = ("gaussian", "gaussian_zero_order")
    base = cfg if cfg.mollifier in stein else GDCConfig.preset(s.fallback_preset, k=cfg.k, c=cfg.c)
    out = []
    for mol in ("gaussian", "gaussian_zero_order"):
        run = GDCConfig(**{**base.to_dict(), "mollifier": mol, "source": base.source})
        eps = float(run.eps)
        omegas = [math.sqrt(2.0) / eps, *s.omegas]
        p = estimator_sine_probe(critic, obs, act, run, omegas, delta=s.delta, seed=inputs.seed)
        nums = {
            "max_sup_ratio": max(p.sup_ratios),
            "max_C1_ratio": max(p.C1_ratios),
            "eps_abs": p.eps_abs,
            "n_samples": run.n_samples,
            "exact_mollifier_constant": p.exact_constant,
            "omegas": p.omegas,
            "sup_ratios": p.sup_ratios,
            "C1_ratios": p.C1_ratios,
            **p.sample_constants,
            "scope": p.scope,
        }
        if mol == "gaussian":
            out.append(
                ClaimResult(
                    "Lemma 3.1 (first-order Stein, sup norm)",
                    "the kappa GDC computes with mollifier='gaussian' (first-order Stein, n "
                    "antithetic samples, one fixed sample set) obeys the exact mollifier's "
                    "constant of Lemma 3.1: |kappa(Q1) - kappa(Q2)| <= L ||Q1 - Q2||_inf with "
                    "L = sqrt(2/pi)/eps + c 4 phi(1)/eps^2",
                    first_order_sup_verdict(p.in_scope, p.omegas, p.sup_ratios, p.exact_constant),
                    nums,
                    {
                        "Q2": f"Q1 + {sci(p.delta)} sin(omega a_0)",
                        "sup_norm_Q1_minus_Q2": p.delta,
                        "kappa_change_over_sup_norm": p.sup_ratios,
                        "exceeds_exact_constant_by": max(p.sup_ratios) / p.exact_constant,
                    }
                    if _grows_beyond(p.omegas, p.sup_ratios, p.exact_constant)
                    else None,
                    hypotheses=f"fixed sample set (seed {inputs.seed}); {p.scope}",
                    notes="The ratio grows with omega: for a fixed sample set the estimate is "
                    "not sup-norm Lipschitz at all.",
                    kind="project",
                    reading="the project's Monte-Carlo estimator, not the source's exact "
                    "mollifier; Lemma 3.1 in the sup norm of Q (the sense E.3 uses)",
                    critic=inputs.critic_kind,
                )
            )
            C1_constant = p.sample_constants.get("C1_constant", math.inf)
            out.append(
                ClaimResult(
                    "Lemma 3.1 (first-order Stein, C^1 norm)",
                    "corrected statement for the estimator run: |kappa(Q1) - kappa(Q2)| <= "
                    "(1 + c mean_i ||u_i / sigma||) sup_a ||grad_a (Q1 - Q2)|| for the fixed "
                    "sample set u_1..u_n",
                    first_order_C1_verdict(p.in_scope, p.C1_ratios, C1_constant),
                    nums,
                    hypotheses=f"fixed sample set (seed {inputs.seed}); {p.scope}",
                    kind="project",
                    reading="the project's Monte-Carlo estimator, in the C^1 norm of Q (a "
                    "corrected statement, not the source's)",
                    critic=inputs.critic_kind,
                )
            )
        else:
            sup_constant = p.sample_constants.get("sup_constant", math.inf)
            out.append(
                ClaimResult(
                    "Lemma 3.1 (zero-order Stein, sup norm)",
                    "the zero-order estimate (mollifier='gaussian_zero_order') is sup-norm "
                    "Lipschitz with the sample-set constant mean_i ||u~_i|| + 2 c mean_i "
                    "||u~_i u~_i^T - diag(1/sigma^2)||_2",
                    zero_order_sup_verdict(p.in_scope, p.sup_ratios, sup_constant),
                    {
                        **nums,
                        "max_sup_ratio_over_exact_constant": max(p.sup_ratios) / p.exact_constant,
                    },
                    hypotheses=f"fixed sample set (seed {inputs.seed}); {p.scope}",
                    notes="The exact mollifier's constant does not bound this estimator either "
                    "(see max_sup_ratio_over_exact_constant).",
                    kind="project",
                    reading="the project's Monte-Carlo estimator, not the source's exact "
                    "mollifier; sup norm of Q with the sample set's own constant",
                    critic=inputs.critic_kind,
                )
            )
    available = _softplus_available()
    sp_omegas = list(s.softplus_omegas)
    sp_ratios: list[float] = []
    if available:
        sp = GDCConfig(**{**cfg.to_dict(), "mollifier": "softplus", "source": cfg.source})
        probe = estimator_sine_probe(
            critic, obs, act, sp, sp_omegas, delta=s.delta, seed=inputs.seed
        )
        sp_ratios = probe.sup_ratios
    verdict = softplus_surrogate_verdict(available, cfg.c, sp_omegas, sp_ratios)
    out.append(
        ClaimResult(
            "Lemma 3.1 (softplus surrogate)",
            "the kappa GDC computes by default (mollifier='softplus', chosen by 'auto' for a "
            "ReLU critic) obeys Lemma 3.1's conclusion: |kappa(Q1) - kappa(Q2)| <= L "
            "||Q1 - Q2||_inf for some L",
            verdict,
            {"available": available, "c": cfg.c, "omegas": sp_omegas, "sup_ratios": sp_ratios},
            {
                "Q2": f"Q1 + {sci(s.delta)} sin(omega a_0)",
                "sup_norm_Q1_minus_Q2": s.delta,
                "kappa_change_over_sup_norm": sp_ratios,
                "growth": "ratio ~ c omega^2: the surrogate smooths the critic's ReLU units "
                "only, so a smooth change of Q reaches kappa unsmoothed",
            }
            if verdict == "false"
            else None,
            hypotheses="the same Q1 (this critic) and the same configuration as the run, "
            "softplus surrogate",
            notes="The surrogate replaces each ReLU unit of the critic by a softplus whose "
            "sharpness comes from the unit's weights: it smooths the network, not Q as a "
            "function, so kappa has exact derivatives of every other change of Q and no "
            "sup-norm constant exists (as without a mollifier). Its accuracy against the "
            "closed-form Gaussian smoothing is measured in benchmarks/accuracy_risk.py."
            if available
            else "GDCConfig does not accept mollifier='softplus'.",
            kind="project",
            reading="the project's default estimator, not the source's mollifier: Lemma 3.1's "
            "conclusion (sup-norm Lipschitz continuity of Q -> kappa, the sense E.3 uses) "
            "asked of it",
            critic=inputs.critic_kind,
        )
    )
    return out
