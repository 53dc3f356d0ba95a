"""Proposition 4.1 in :func:`~gdc_theory.report.verify`: the safety distance under a moving
boundary.

Contents:
    * :func:`check` - the claims ``Proposition 4.1 (printed)``, ``(corrected, exact models)``,
      ``(corrected, rollouts)`` and ``(calibrated margin)`` (numbers from
      :mod:`gdc_theory.safety_margin` and :mod:`gdc_theory.rollout_margin`).
    * :func:`printed_verdict`, :func:`corrected_models_verdict`, :func:`rollouts_verdict`,
      :func:`calibrated_margin_verdict` - each claim's verdict from its numbers (``check`` and
      the tests call them); :func:`coverage_tolerance` - the calibrated margin's tolerance.
    * :class:`Prop41Settings` - the settings of the checks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gdc_theory.claims.base import CheckInputs, ClaimResult, Verdict, decide

__all__ = [
    "Prop41Settings",
    "calibrated_margin_verdict",
    "check",
    "corrected_models_verdict",
    "coverage_tolerance",
    "printed_verdict",
    "rollouts_verdict",
]


Q_PROP41 = (
    '"letting Delta Q_min be the minimum value drop at failure, the squared safety distance '
    "satisfies d^2 >= 2 (Delta Q_min - eta_approx) / (gamma ||B'_hat(t)||_g + L_{grad Q} eps_p + "
    'C_tau_a V_max tau_a) (4.1)" (Proposition 4.1, under Assumption 4.1: boundary speed <= '
    "V_max, predictor error <= eps_p, reaction lag tau_a >= 0)"
)


@dataclass(frozen=True)
class Prop41Settings:
    """The settings of the Proposition 4.1 checks (:meth:`for_run` gives those of a run).

    Attributes:
        n_models: random exact quadratic models for the printed and the corrected bounds.
        n_episodes: rollout episodes of ``GDC/DynamicOptimalTrap-v0``.
        alpha: the calibrated margin's miscoverage.
        lag_steps: its reaction lag ``tau_a``, in steps.
        n_calibration, n_test: its calibration and held-out episodes.
    """

    n_models: int = 3000
    n_episodes: int = 3
    alpha: float = 0.1
    lag_steps: int = 5
    n_calibration: int = 100
    n_test: int = 100

    @classmethod
    def for_run(cls, quick: bool) -> Prop41Settings:
        """The settings of a full run, or of a quick one (fewer models and episodes)."""
        return cls(n_models=300, n_episodes=1) if quick else cls()


def printed_verdict(hypotheses_met: bool, violated_for_all: bool) -> Verdict:
    """``Proposition 4.1 (printed)``: ``"false"`` when Assumption 4.1 is met and eq. 4.1 fails
    for every constant tried (``d^2 <`` its right-hand side)."""
    return decide(hypotheses_met, not (hypotheses_met and violated_for_all))


def corrected_models_verdict(models: int, holds_fraction: float) -> Verdict:
    """``Proposition 4.1 (corrected, exact models)``: ``"holds"`` when the corrected bounds hold
    on every model; ``"vacuous"`` when there is no model."""
    return decide(models > 0, holds_fraction == 1.0)


def rollouts_verdict(applicable_states: int, holds_fraction_applicable: float) -> Verdict:
    """``Proposition 4.1 (corrected, rollouts)``: ``"not applicable"`` when (A1)-(A2) hold at no
    state; otherwise ``"holds"`` when the corrected bounds hold at every state where they do."""
    if applicable_states == 0:
        return "not applicable"
    return decide(True, holds_fraction_applicable == 1.0)


def coverage_tolerance(alpha: float, n_test: int) -> float:
    """Two binomial standard errors of a coverage of ``1 - alpha`` on ``n_test`` episodes.

    Example:
        >>> round(coverage_tolerance(0.1, 100), 12)
        0.06
    """
    return 2.0 * math.sqrt(alpha * (1 - alpha) / n_test)


def calibrated_margin_verdict(q: float, test_coverage: float, alpha: float, n_test: int) -> Verdict:
    """``Proposition 4.1 (calibrated margin)``: ``"holds"`` when the held-out coverage is at least
    ``1 - alpha`` less :func:`coverage_tolerance`; ``"vacuous"`` unless the quantile ``q`` is
    finite."""
    tol = coverage_tolerance(alpha, n_test)
    return decide(math.isfinite(q), test_coverage >= (1 - alpha) - tol)


def check(inputs: CheckInputs, settings: Prop41Settings | None = None) -> list[ClaimResult]:
    """The Proposition 4.1 claims: exact models, rollouts of ``inputs.dynamic_critic``
    (``settings``: :meth:`Prop41Settings.for_run` of ``inputs.quick`` when not given)."""
    from gdc_theory.rollout_margin import calibrated_margin, rollout_check
    from gdc_theory.safety_margin import (
        printed_C_tau_a_needed,
        search_printed_violation,
        static_boundary_witness,
    )

    s = Prop41Settings.for_run(inputs.quick) if settings is None else settings
    model, nums = search_printed_violation(seed=inputs.seed, n_models=s.n_models)
    sw = static_boundary_witness()
    verdict = printed_verdict(sw["hypotheses_met"], sw["violated_for_all"])
    printed = ClaimResult(
        "Proposition 4.1 (printed)",
        Q_PROP41,
        verdict,
        {
            "static_boundary_d": sw["d"],
            "static_boundary_printed_rhs": sw["rows"][0]["printed_rhs"],
            "constants_tried": [r["C_tau_a"] for r in sw["rows"]],
            "random_models": nums["models"],
            "random_models_printed_holds_fraction": nums["printed_holds_fraction"],
            "worst_random_model_C_tau_a_needed": printed_C_tau_a_needed(model)
            if model is not None
            else None,
        },
        sw if verdict == "false" else None,
        hypotheses="Assumption 4.1 with a static boundary (V_max = 0) and an exact predictor "
        "(eps_p = 0, ||B'_hat|| = 0); exact quadratic value along the normal, eta = 0",
        notes="Every term of the denominator vanishes, so eq. 4.1 demands d^2 >= inf for any "
        "L_{grad Q} and C_tau_a, while d is finite. (Random-model violations are not robust: "
        "a large enough C_tau_a repairs them.)",
        reading="eq. 4.1 as printed, for every value of the unspecified constants L_{grad Q} "
        "and C_tau_a, in a setting that meets Assumption 4.1",
    )
    corrected = ClaimResult(
        "Proposition 4.1 (corrected, exact models)",
        "2D/(G + sqrt(G^2 + 2 lam_upper D)) - V_max tau_a - eps_pos <= d <= sqrt(2 (dQ_max + "
        "eta)/lam_lower) + V_max tau_a + eps_pos, D = max(dQ_min - eta, 0)",
        corrected_models_verdict(nums["models"], nums["corrected_holds_fraction"]),
        {
            "models": nums["models"],
            "holds_fraction_models": nums["corrected_holds_fraction"],
        },
        None
        if nums["corrected_holds_fraction"] == 1.0
        else {"holds_fraction": nums["corrected_holds_fraction"]},
        hypotheses="(A1) -q'' in [lam_lower, lam_upper], -q'(0) in [0, G]; (A2) learned drop in "
        "[dQ_min - eta, dQ_max + eta]; (A3) learned boundary tau_a old, within eps_pos, speed <= "
        "V_max",
        kind="corrected",
        reading="this toolkit's corrected two-sided bound, on exact quadratic value models",
    )
    roll = rollout_check(
        inputs.dynamic_critic, n_episodes=s.n_episodes, seed=inputs.seed, dQ_min=inputs.dQ_min
    )
    rollouts = ClaimResult(
        "Proposition 4.1 (corrected, rollouts)",
        "the corrected bounds at the states of GDC/DynamicOptimalTrap-v0 rollouts (detour "
        "policy), with the critic's measured curvature",
        rollouts_verdict(roll.n_applicable, roll.corrected_holds_fraction_applicable),
        {
            "states": roll.n_states,
            "hypotheses_hold_fraction": roll.hypotheses_fraction,
            "applicable_states": roll.n_applicable,
            "lower_holds_fraction": roll.corrected_lower_holds_fraction,
            "upper_holds_fraction": roll.corrected_upper_holds_fraction,
            "upper_over_d_median": roll.upper_over_d_median,
            "printed_holds_fraction": roll.printed_holds_fraction,
            "critic": inputs.dynamic_critic_kind,
            "dQ_min": roll.settings["dQ_min"],
            "eta": roll.settings["eta"],
        },
        hypotheses="(A1) lambda_neg > 0 at the state; (A2) the critic's drop over d along its "
        "steepest-descent action direction within dQ_min +- eta",
        notes="Where (A1)-(A2) fail at every state the corrected bound says nothing about this "
        "critic; the calibrated margin below is the usable form.",
        kind="corrected",
        reading="this toolkit's corrected bound at rollout states, with the curvature of the "
        "critic named in critic",
        critic=inputs.dynamic_critic_kind,
    )
    cm = calibrated_margin(
        alpha=s.alpha,
        lag_steps=s.lag_steps,
        n_calibration=s.n_calibration,
        n_test=s.n_test,
        seed=inputs.seed,
    )
    tol = coverage_tolerance(cm.alpha, cm.n_test)
    margin = ClaimResult(
        "Proposition 4.1 (calibrated margin)",
        "data-driven replacement: d(t) >= d(t - tau_a) - q with q the split-conformal "
        "(1 - alpha) quantile of d(t - tau_a) - d(t) over calibration episodes; P >= 1 - alpha "
        f"on a fresh episode (alpha = {s.alpha:g}, tau_a = {s.lag_steps} steps)",
        calibrated_margin_verdict(cm.q, cm.test_coverage, cm.alpha, cm.n_test),
        {
            "q": cm.q,
            "test_coverage": cm.test_coverage,
            "coverage_tolerance": tol,
            "median_bound_over_d": cm.median_bound_over_d,
            "kinematic_q": cm.kinematic_q,
            "kinematic_coverage": cm.kinematic_coverage,
            "median_kinematic_bound_over_d": cm.median_kinematic_bound_over_d,
            "n_calibration": cm.n_calibration,
            "n_test": cm.n_test,
        },
        hypotheses="calibration and test episodes exchangeable (same policy and environment, "
        "independent seeds, one uniformly drawn state per episode)",
        notes="Held-out coverage within two binomial standard errors of 1 - alpha; "
        "median_bound_over_d is the share of the true distance the bound keeps with "
        "probability 1 - alpha (the worst-case kinematic bound, which always holds, keeps "
        "median_kinematic_bound_over_d).",
        kind="project",
        reading="the project's data-driven replacement of eq. 4.1 (no critic involved), "
        "coverage on held-out episodes",
    )
    return [printed, corrected, rollouts, margin]
