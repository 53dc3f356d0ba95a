"""App. K's logged contraction margin in :func:`~gdc_theory.report.verify`.

Contents:
    * :func:`check` - the claim ``App. K margin`` (numbers from :mod:`gdc_theory.margin`
      and a sine bump of :mod:`gdc_theory.estimator_risk`).
    * :func:`margin_verdict` - its verdict from its numbers (``check`` and the tests call it).
    * :class:`MarginSettings` - the settings of the check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gdc_theory.claims.base import CheckInputs, ClaimResult, Verdict, decide
from gdc_theory.estimator_risk import SineBump

__all__ = ["MarginSettings", "check", "margin_verdict"]


@dataclass(frozen=True)
class MarginSettings:
    """The settings of the App. K check (:meth:`for_run` gives those of a run; the discount is
    ``inputs.gamma``, :class:`~gdc_theory.claims.base.CheckInputs`).

    Attributes:
        tau: the lag ``tau`` of the margin (K.1).
        C_tau: its constant ``C_tau``.
        n_perturbations: critic perturbations of the estimate of ``L_kappa``.
        delta: the sine bump's amplitude (the sup-norm change of Q).
        omega_without_mollifier: the bump's frequency when there is no mollifier (otherwise
            ``sqrt(2)/eps``).
    """

    tau: float = 0.0
    C_tau: float = 1.0
    n_perturbations: int = 16
    delta: float = 1e-4
    omega_without_mollifier: float = 100.0

    @classmethod
    def for_run(cls, quick: bool) -> MarginSettings:
        """The settings of a full run, or of a quick one (fewer perturbations)."""
        return cls(n_perturbations=4) if quick else cls()


Q_APPK = (
    '"We estimate L_kappa^Q via small critic perturbations on a validation buffer [...] '
    'Margin = 1 - [gamma + k/4 L_kappa^Q ||R||_inf + C_tau tau] (K.1)" (App. K), logged as the '
    'contraction margin of Theorem 3.3 (Sec. 2.2: "positive margins correlate with lower '
    'violations")'
)


def margin_verdict(perturbation_L: float, sine_ratio: float) -> Verdict:
    """``App. K margin``: ``"false"`` when a sine bump changes kappa per change of Q (sup norm) by
    more than the perturbation estimate ``perturbation_L``; ``"vacuous"`` unless that estimate is
    finite.

    Example:
        >>> margin_verdict(12678.8, 994814.7), margin_verdict(float("inf"), 994814.7)
        ('false', 'vacuous')
    """
    return decide(math.isfinite(perturbation_L), not sine_ratio > perturbation_L)


def check(inputs: CheckInputs, settings: MarginSettings | None = None) -> list[ClaimResult]:
    """The App. K claim on ``inputs.critic``'s batch (``settings``:
    :meth:`MarginSettings.for_run` of ``inputs.quick`` when not given)."""
    from gdc_theory.estimator_risk import risk_kappa
    from gdc_theory.margin import contraction_margin

    s = MarginSettings.for_run(inputs.quick) if settings is None else settings
    cfg = inputs.config
    critic, obs, act = inputs.critic, inputs.obs, inputs.actions
    m = contraction_margin(
        critic,
        cfg,
        obs,
        act,
        inputs.gamma,
        inputs.R_inf,
        tau=s.tau,
        C_tau=s.C_tau,
        seed=inputs.seed,
        n_perturbations=s.n_perturbations,
    )
    eps_abs = m.eps_abs
    omega = s.omega_without_mollifier if cfg.mollifier == "none" else math.sqrt(2.0) / eps_abs
    delta = s.delta
    bump = SineBump(critic, delta, omega)
    k0 = risk_kappa(critic, obs, act, cfg, None, inputs.seed).detach()
    k1 = risk_kappa(bump, obs, act, cfg, None, inputs.seed).detach()
    sine_ratio = float((k1 - k0).abs().max()) / delta
    beaten = sine_ratio > m.perturbation_L
    return [
        ClaimResult(
            "App. K margin",
            Q_APPK + ": the perturbation estimate bounds every change of kappa per change of Q "
            "(sup norm), so the logged margin is a contraction margin",
            margin_verdict(m.perturbation_L, sine_ratio),
            {
                "perturbation_L": m.perturbation_L,
                "certified_L": m.certified_L,
                "exact_mollifier_L": m.exact_mollifier_L,
                "perturbation_margin": m.perturbation_margin,
                "certified_margin": m.certified_margin,
                "R_inf": inputs.R_inf,
                "eps_abs": eps_abs,
                "mollifier": cfg.mollifier,
                "n_nonfinite": m.n_nonfinite,
                "notes": m.notes,
            },
            {
                "Q2": f"Q1 + {delta:g} sin({omega:.4g} a_0)",
                "sup_norm_Q1_minus_Q2": delta,
                "kappa_change_over_sup_norm": sine_ratio,
                "exceeds_perturbation_L_by": sine_ratio / m.perturbation_L,
            }
            if beaten
            else None,
            hypotheses="a finite perturbation estimate on the batch",
            notes="Parameter perturbations move Q smoothly; a sine bump moves kappa far more. "
            "certified_L is a constant the toolkit has proven for the estimator run (inf where "
            "none exists); exact_mollifier_L bounds only the exactly mollified kappa.",
            reading="App. K's perturbation estimate taken as Theorem 3.3's L_kappa (sup norm "
            "of Q), for the estimator the configuration runs",
            critic=inputs.critic_kind,
        )
    ]
