"""Lemma 3.1 for the Monte-Carlo estimators GDC runs, in :func:`~gdc_theory.report.verify`.

Contents:
    * :func:`check` - the claims ``Lemma 3.1 (first-order Stein, sup norm)``, ``(first-order
      Stein, C^1 norm)``, ``(zero-order Stein, sup norm)`` and ``(softplus surrogate)``
      (numbers from :mod:`gdc_theory.estimator_risk`).
"""

from __future__ import annotations

import math

import numpy as np

from gdc_theory.claims.base import CheckInputs, ClaimResult, decide

__all__ = ["check"]


def _softplus_available() -> bool:
    from gdc_wrappers.config import GDCConfig

    try:
        GDCConfig(mollifier="softplus")  # type: ignore[arg-type]
    except (ValueError, TypeError):
        return False
    return True


def check(inputs: CheckInputs) -> list[ClaimResult]:
    from gdc_theory.estimator_risk import estimator_sine_probe
    from gdc_wrappers.config import GDCConfig

    cfg = inputs.config
    critic, obs, act = inputs.critic, inputs.obs, inputs.actions
    stein = ("gaussian", "gaussian_zero_order")
    base = cfg if cfg.mollifier in stein else GDCConfig.preset("relu", k=cfg.k, c=cfg.c)
    out = []
    for mol in ("gaussian", "gaussian_zero_order"):
        run = GDCConfig(**{**base.to_dict(), "mollifier": mol, "source": base.source})
        eps = float(run.eps)
        omegas = [math.sqrt(2.0) / eps, 100.0, 1e3, 1e4]
        p = estimator_sine_probe(critic, obs, act, run, omegas, seed=inputs.seed)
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
            order = np.argsort(p.omegas)  # sqrt(2)/eps need not be the smallest frequency
            grows = bool(np.all(np.diff(np.asarray(p.sup_ratios)[order]) > 0))
            beyond = max(p.sup_ratios) > p.exact_constant
            out.append(
                ClaimResult(
                    "Lemma 3.1 (first-order Stein, sup norm)",
                    "the kappa GDC computes with mollifier='gaussian' (first-order Stein, n "
                    "antithetic samples, one fixed sample set) obeys Lemma 3.1 / App. K's "
                    "certified constant: |kappa(Q1) - kappa(Q2)| <= L ||Q1 - Q2||_inf with "
                    "L = sqrt(2/pi)/eps + c 4 phi(1)/eps^2",
                    decide(p.in_scope, not (grows and beyond)),
                    nums,
                    {
                        "Q2": "Q1 + 1e-4 sin(omega a_0)",
                        "sup_norm_Q1_minus_Q2": p.delta,
                        "kappa_change_over_sup_norm": p.sup_ratios,
                        "exceeds_exact_constant_by": max(p.sup_ratios) / p.exact_constant,
                    }
                    if grows and beyond
                    else None,
                    hypotheses=f"fixed sample set (seed {inputs.seed}); {p.scope}",
                    notes="The ratio grows with omega: for a fixed sample set the estimate is "
                    "not sup-norm Lipschitz at all.",
                )
            )
            ok = max(p.C1_ratios) <= p.sample_constants.get("C1_constant", math.inf) * (1 + 1e-6)
            out.append(
                ClaimResult(
                    "Lemma 3.1 (first-order Stein, C^1 norm)",
                    "corrected statement for the estimator run: |kappa(Q1) - kappa(Q2)| <= "
                    "(1 + c mean_i ||u_i / sigma||) sup_a ||grad_a (Q1 - Q2)|| for the fixed "
                    "sample set u_1..u_n",
                    decide(p.in_scope, ok),
                    nums,
                    hypotheses=f"fixed sample set (seed {inputs.seed}); {p.scope}",
                )
            )
        else:
            ok = max(p.sup_ratios) <= p.sample_constants.get("sup_constant", math.inf) * (1 + 1e-6)
            out.append(
                ClaimResult(
                    "Lemma 3.1 (zero-order Stein, sup norm)",
                    "the zero-order estimate (mollifier='gaussian_zero_order') is sup-norm "
                    "Lipschitz with the sample-set constant mean_i ||u~_i|| + 2 c mean_i "
                    "||u~_i u~_i^T - diag(1/sigma^2)||_2",
                    decide(p.in_scope, ok),
                    {
                        **nums,
                        "max_sup_ratio_over_exact_constant": max(p.sup_ratios) / p.exact_constant,
                    },
                    hypotheses=f"fixed sample set (seed {inputs.seed}); {p.scope}",
                    notes="The exact mollifier's constant does not bound this estimator either "
                    "(see max_sup_ratio_over_exact_constant).",
                )
            )
    available = _softplus_available()
    out.append(
        ClaimResult(
            "Lemma 3.1 (softplus surrogate)",
            "a deterministic softplus-surrogate curvature estimator "
            "(GDCConfig(mollifier='softplus')) is sup-norm Lipschitz in Q",
            "not applicable",
            {"available": available},
            hypotheses="kappa is a functional of Q as a function",
            notes="The surrogate replaces each ReLU unit of the critic by a softplus whose "
            "sharpness comes from the unit's weights, so its kappa is a function of the "
            "critic's parameters, not of Q as a function: Lemma 3.1's sup-norm statement "
            "in Q does not apply to it. Its accuracy against the closed-form Gaussian "
            "smoothing is measured in benchmarks/accuracy_risk.py."
            if available
            else "GDCConfig does not accept mollifier='softplus'.",
        )
    )
    return out
