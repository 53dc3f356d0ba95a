"""Theorem 3.3 in :func:`~gdc_theory.report.verify`: is the GDC operator a contraction?

Contents:
    * :func:`check` - the claims ``Theorem 3.3 (source settings)``, ``(Algorithm 1)`` (greedy
      next action, mollified kappa), ``(Algorithm 1, literal)`` (the actor's next action, the
      unmollified kappa of line 8), ``(eq. 2.4)``, ``(fixed sigma)``, ``Theorem 3.3 proof, E.3
      (additive lag)`` (a proof step, refuted with an abstract map) and ``(inexact iteration)``
      (numbers from :mod:`gdc_theory.contraction`, :mod:`gdc_theory.lag` and
      :mod:`gdc_theory.mollified_risk`).
    * :func:`source_settings_verdict`, :func:`algorithm1_verdict`,
      :func:`algorithm1_literal_verdict`, :func:`eq24_verdict`, :func:`fixed_sigma_verdict`,
      :func:`additive_lag_verdict`, :func:`inexact_iteration_verdict` - each claim's verdict
      from its numbers (``check`` and the tests call them).
    * :class:`Theorem33Settings` - the settings of the checks.

A ratio ``||T Q1 - T Q2|| / ||Q1 - Q2||`` found by a search carries its floating-point
uncertainty ``rounding`` (:class:`~gdc_theory.contraction.ModulusWitness`): a bound is refuted
only by a ratio above it by more than that, and confirmed by one below it plus that.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gdc_theory.claims.base import CheckInputs, ClaimResult, Verdict, decide, sci

if TYPE_CHECKING:
    from gdc_theory.contraction import Theorem33Findings

__all__ = [
    "Theorem33Settings",
    "additive_lag_verdict",
    "algorithm1_literal_verdict",
    "algorithm1_verdict",
    "check",
    "eq24_verdict",
    "fixed_sigma_verdict",
    "inexact_iteration_verdict",
    "source_settings_verdict",
]


Q_THM33 = (
    '"Let T_G^tgt be the practical GDC operator implemented in Algorithm 1, using a lagged target '
    "network Q_tgt. [...] If gamma + k/4 L_kappa ||R||_inf + C_tau tau < 1 (3.2), where k is the "
    "sigmoid slope, L_kappa is the Lipschitz constant of kappa, and C_tau depends on "
    'policy/update stability, then T_G^tgt is a contraction." (Theorem 3.3)'
)
Q_E3 = (
    '"||T Q1 - T Q2||_inf <= (gamma + k/4 L_kappa ||R||_inf) Delta Q + C_tau tau. With rho := '
    "gamma + k/4 L_kappa ||R||_inf + C_tau tau, if rho < 1 (i.e., Eq. (A.3)), then T_G^tgt is a "
    "contraction. By Banach's fixed-point theorem, the fixed point is unique\" (App. E.3)"
)


@dataclass(frozen=True)
class Theorem33Settings:
    """The settings of the Theorem 3.3 checks (:meth:`for_run` gives those of a run; the
    source's discount is ``inputs.gamma``, :class:`~gdc_theory.claims.base.CheckInputs`).

    Attributes:
        source_eps: the source's bandwidth (before the feature-std factor ``1/sqrt(3)``).
        n_restarts, n_local: the modulus search at the source's settings.
        eq24_action_points: points of eq. 2.4's action grid on ``[-1, 1]``.
        eq24_states: states of eq. 2.4's random MDP.
        eq24_gamma: eq. 2.4's discount.
        eq24_eps: eq. 2.4's bandwidth.
        eq24_slope_term: ``k/4 L_kappa ||R||_inf`` after eq. 2.4's rewards are scaled.
        eq24_restarts, eq24_local: eq. 2.4's modulus search.
        eq24_pairs: eq. 2.4's random pairs of Q tables.
        lag_rho, lag_b: the modulus and the additive term of the lag map.
        inexact_rho, inexact_b: the contraction modulus and the error bound of the inexact
            iteration.
        literal_grid_points, literal_omegas, literal_delta: the action grid on ``[-1, 1]``, the
            sine-bump frequencies and amplitude of the literal Algorithm 1 reading.
    """

    source_eps: float = 1e-3
    n_restarts: int = 48
    n_local: int = 48
    eq24_action_points: int = 41
    eq24_states: int = 3
    eq24_gamma: float = 0.5
    eq24_eps: float = 0.1
    eq24_slope_term: float = 0.4
    eq24_restarts: int = 64
    eq24_local: int = 16
    eq24_pairs: int = 1000
    lag_rho: float = 0.5
    lag_b: float = 0.1
    inexact_rho: float = 0.9
    inexact_b: float = 0.05
    literal_grid_points: int = 20001
    literal_omegas: tuple[float, ...] = (10.0, 100.0, 1000.0)
    literal_delta: float = 1e-6

    @classmethod
    def for_run(cls, quick: bool) -> Theorem33Settings:
        """The settings of a full run, or of a quick one (shorter searches)."""
        if quick:
            return cls(n_restarts=12, n_local=8, eq24_restarts=16, eq24_pairs=100)
        return cls()


def source_settings_verdict(hypothesis_met: bool, ratio: float, rounding: float) -> Verdict:
    """``Theorem 3.3 (source settings)``: ``"vacuous"`` when (3.2) cannot be met; otherwise
    ``"false"`` when the searched pair expands, ``ratio - rounding > 1`` (a ratio above 1 by
    no more than its rounding refutes nothing), ``"holds"`` when it does not.

    Example:
        >>> source_settings_verdict(True, 1.0 + 1e-9, 1e-6), source_settings_verdict(True, 2.0, 1e-6)
        ('holds', 'false')
        >>> source_settings_verdict(False, 2017.0, 1e-6)
        'vacuous'
    """
    return decide(hypothesis_met, not ratio - rounding > 1.0)


def algorithm1_verdict(
    hypothesis_met: bool, sup_norms: Sequence[float], deltas: Sequence[float], max_ratio: float
) -> Verdict:
    """``Theorem 3.3 (Algorithm 1)``: ``"false"`` when (3.2) is met and some ratio exceeds 1,
    ``"holds"`` when none does, ``"vacuous"`` when (3.2) is not met.

    The witness pairs must be what they claim: each pair's measured sup norm equals its
    ``delta`` (to ``1e-15`` relative). A pair that is not is a broken witness, which says
    nothing either way: a ``ValueError`` (the report's ``"error"``), never ``"holds"``.

    Example:
        >>> algorithm1_verdict(True, [1e-3], [1e-3], 5.0)
        'false'
    """
    norms_ok = all(
        abs(a - b) <= 1e-15 * max(1.0, b) for a, b in zip(sup_norms, deltas, strict=True)
    )
    if hypothesis_met and not norms_ok:
        raise ValueError(
            f"Algorithm 1's witness pairs have sup norms {list(sup_norms)}, not their deltas "
            f"{list(deltas)}: the witness is broken and decides nothing"
        )
    return decide(hypothesis_met, not (hypothesis_met and max_ratio > 1.0))


def algorithm1_literal_verdict(premise_verdict: Verdict) -> Verdict:
    """``Theorem 3.3 (Algorithm 1, literal)``: ``"vacuous"`` when the premise check
    (:func:`~gdc_theory.claims.lemma31.no_mollifier_verdict` on the same numbers) finds that no
    sup-norm L_kappa exists for the unmollified kappa, so (3.2) cannot be met; otherwise
    ``"not applicable"`` (the premise check covers only ``c > 0``).

    Example:
        >>> algorithm1_literal_verdict("false"), algorithm1_literal_verdict("vacuous")
        ('vacuous', 'not applicable')
    """
    return "vacuous" if premise_verdict == "false" else "not applicable"


def eq24_verdict(rho_discrete: float, max_ratio: float, rounding: float) -> Verdict:
    """``Theorem 3.3 (eq. 2.4)``: ``"holds"`` when no ratio exceeds the printed ``rho`` by more
    than a relative ``1e-9`` plus the search's rounding; ``"vacuous"`` unless ``rho < 1``."""
    return decide(rho_discrete < 1.0, max_ratio <= rho_discrete * (1 + 1e-9) + rounding)


def fixed_sigma_verdict(
    gamma: float, search_max_ratio: float, rounding: float, constant_shift_ratio: float
) -> Verdict:
    """``Theorem 3.3 (fixed sigma)``: ``"holds"`` when the search stays below ``gamma`` plus its
    rounding and a constant shift attains ``gamma`` (to ``1e-9``)."""
    attained = abs(constant_shift_ratio - gamma) < 1e-9
    return decide(True, search_max_ratio <= gamma + rounding and attained)


def additive_lag_verdict(hypothesis_met: bool, has_fixed_point: bool) -> Verdict:
    """``Theorem 3.3 proof, E.3 (additive lag)``: ``"false"`` when the map meets E.3's hypothesis
    (``|T x - T y| <= r |x - y| + b``, ``r + b < 1``) and has no fixed point."""
    return decide(hypothesis_met, not (hypothesis_met and not has_fixed_point))


def inexact_iteration_verdict(max_excess_over_bound: float, equality_case_gap: float) -> Verdict:
    """``Theorem 3.3 (inexact iteration)``: ``"holds"`` when no iterate exceeds the bound and the
    equality case attains it (both to ``1e-9``)."""
    return decide(True, max_excess_over_bound <= 1e-9 and equality_case_gap <= 1e-9)


def _source_settings(
    inputs: CheckInputs, s: Theorem33Settings, f: Theorem33Findings
) -> ClaimResult:
    cfg = inputs.config
    d = f.to_dict()
    return ClaimResult(
        "Theorem 3.3 (source settings)",
        Q_THM33 + f" At gamma = {inputs.gamma:g}, eps = {sci(s.source_eps)} (times 1/sqrt(3)), "
        "rewards in [-1, 1].",
        source_settings_verdict(f.hypothesis_met, f.witness.ratio, f.witness.rounding),
        {
            "printed_rho_at_tau0": f.printed_rho,
            "printed_rho_continuum_at_tau0": f.printed_rho_continuum,
            "L_kappa_discrete": f.L_kappa,
            "L_kappa_continuum": f.L_kappa_continuum,
            "gamma": inputs.gamma,
            "k": cfg.k,
            "c": cfg.c,
            "eps_abs": d["settings"]["eps_abs"],
            "eps_needed_for_rho_below_1": f.eps_needed,
            "grid_points": d["settings"]["grid_points"],
            "non_contraction_pair": d["witness"],
        },
        hypotheses="(3.2) at tau = 0: gamma + k/4 L_kappa ||R||_inf < 1",
        reading="L_kappa as the sup-norm constant of Q -> kappa for the exactly mollified kappa "
        "(the one Lemma 3.1 provides), at the source's gamma, k, c and eps",
        notes="The hypothesis cannot be met (rho >> 1 with either constant), so the theorem says "
        "nothing here; the operator is not a contraction there either (non_contraction_pair).",
    )


def _algorithm1() -> ClaimResult:
    from gdc_theory.contraction import algorithm1_counterexample

    w = algorithm1_counterexample()
    verdict = algorithm1_verdict(w.hypothesis_met, w.sup_norms, w.deltas, w.max_ratio)
    return ClaimResult(
        "Theorem 3.3 (Algorithm 1)",
        Q_THM33 + " With sigma evaluated at the greedy next action (Algorithm 1), no lag.",
        verdict,
        {
            "rho_discrete": w.rho["discrete"],
            "rho_continuum": w.rho["continuum"],
            "max_ratio": w.max_ratio,
            "deltas": w.deltas,
            "ratios": w.ratios,
            "log_slope": w.log_slope,
        },
        w.summary() if verdict == "false" else None,
        hypotheses="(3.2) with tau = 0, checked with the grid's and the continuum's L_kappa",
        notes="Two near-tied greedy actions with different risks: a change of delta moves the "
        "argmax, sigma jumps, and the ratio grows like 1/delta. No modulus exists.",
        reading="L_kappa as the sup-norm constant of Q -> kappa at a fixed (s, a); the next "
        f"action a' = argmax_a Q(s', a) (greedy); kappa mollified (eps = {w.operator.mollifier.eps:g}) "
        "so that (3.2) can be met. Read literally (the actor's a', the unmollified kappa of "
        "line 8) the theorem is vacuous instead: Theorem 3.3 (Algorithm 1, literal)",
    )


def _algorithm1_literal(inputs: CheckInputs, s: Theorem33Settings) -> ClaimResult:
    from gdc_theory.claims.lemma31 import no_mollifier_verdict
    from gdc_theory.mollified_risk import sine_probe

    c = inputs.config.c
    grid = np.linspace(-1.0, 1.0, s.literal_grid_points)
    omegas = list(s.literal_omegas)
    ratios = sine_probe(grid, c, omegas, delta=s.literal_delta).tolist()
    premise = no_mollifier_verdict(c, omegas, ratios)
    return ClaimResult(
        "Theorem 3.3 (Algorithm 1, literal)",
        Q_THM33 + " With Algorithm 1 as printed: sigma at the actor's next action a' ~ pi(s') "
        "and kappa of eq. 2.1 from Q itself (line 8, no mollifier), no lag.",
        algorithm1_literal_verdict(premise),
        {"c": c, "omegas": omegas, "kappa_change_over_sup_norm": ratios},
        hypotheses="(3.2) with tau = 0: needs a finite sup-norm L_kappa of the unmollified kappa",
        notes="No such L_kappa exists (a sine bump of sup norm delta changes kappa by about "
        "c omega^2 delta; Theorem 3.3 premise (no mollifier)), so (3.2) cannot be met and "
        "the theorem says nothing; nothing is refuted.",
        reading="the actor's a' (fixed for one application of the operator) and the "
        "unmollified kappa of Algorithm 1, line 8; L_kappa in the sup norm of Q",
    )


def _eq24(inputs: CheckInputs, s: Theorem33Settings) -> ClaimResult:
    from gdc_theory.contraction import (
        GDCOperator,
        pair_ratio,
        printed_rho,
        random_mdp,
        search_modulus,
    )

    cfg, gamma, eps = inputs.config, s.eq24_gamma, s.eq24_eps
    # eq. 2.4: sigma at (s, a); (3.2) met by scaling the rewards
    g = np.linspace(-1.0, 1.0, s.eq24_action_points)
    rng = np.random.default_rng(inputs.seed)
    P, R = random_mdp(s.eq24_states, g, rng)
    probe = GDCOperator(P, R, gamma, g, k=cfg.k, c=cfg.c, eps=eps)
    L_kappa = max(probe.L_kappa(), printed_rho(probe)["L_kappa_continuum"])
    scale = s.eq24_slope_term / (cfg.k / 4.0 * L_kappa)
    op = GDCOperator(P, R * scale, gamma, g, k=cfg.k, c=cfg.c, eps=eps, evaluate_at="current")
    rho = printed_rho(op)
    found = search_modulus(op, seed=inputs.seed, n_restarts=s.eq24_restarts, n_local=s.eq24_local)
    worst = found.ratio
    for _ in range(s.eq24_pairs):
        q1 = rng.normal(size=op.shape)
        q2 = q1 + 10 ** rng.uniform(-6, 0) * rng.normal(size=op.shape)
        worst = max(worst, pair_ratio(op, q1, q2))
    return ClaimResult(
        "Theorem 3.3 (eq. 2.4)",
        Q_THM33 + " With sigma evaluated at (s, a) (eq. 2.4), no lag, discretised operator.",
        eq24_verdict(rho["discrete"], worst, found.rounding),
        {
            "rho_discrete": rho["discrete"],
            "rho_continuum": rho["continuum"],
            "certified_modulus": op.certified_modulus(),
            "max_ratio_found": worst,
        },
        hypotheses="(3.2) with tau = 0 (rewards scaled so that k/4 L_kappa ||R|| = "
        f"{s.eq24_slope_term:g}, gamma = {gamma:g})",
        notes="The proof's bound holds for this variant: gamma + k/4 L_kappa ||R+||_inf is a "
        "modulus (attained, see the tests).",
        reading="sigma at the current (s, a) as in eq. 2.4 (not Algorithm 1's a'), mollified "
        "kappa, sup-norm L_kappa, discretised operator",
    )


def _fixed_sigma(inputs: CheckInputs, f: Theorem33Findings) -> ClaimResult:
    return ClaimResult(
        "Theorem 3.3 (fixed sigma)",
        "with sigma frozen, T_G is a Bellman operator with reward R - sigma max(R, 0), hence a "
        "gamma-contraction, and the modulus gamma is attained",
        fixed_sigma_verdict(
            inputs.gamma,
            f.fixed_sigma_max_ratio,
            f.fixed_sigma_rounding,
            f.fixed_sigma_ratio_constant_shift,
        ),
        {
            "gamma": inputs.gamma,
            "search_max_ratio": f.fixed_sigma_max_ratio,
            "constant_shift_ratio": f.fixed_sigma_ratio_constant_shift,
        },
        hypotheses="gamma < 1; sigma independent of Q",
        kind="corrected",
        reading="the switch sigma frozen (not a function of Q): what holds without L_kappa",
    )


def _additive_lag(inputs: CheckInputs, s: Theorem33Settings) -> ClaimResult:
    from gdc_theory.lag import lag_witness

    lw = lag_witness(s.lag_rho, s.lag_b, seed=inputs.seed)
    verdict = additive_lag_verdict(lw.hypothesis_met, lw.has_fixed_point)
    return ClaimResult(
        "Theorem 3.3 proof, E.3 (additive lag)",
        Q_E3 + ": a map with ||T x - T y|| <= r ||x - y|| + b and r + b < 1 is a contraction "
        "with a unique fixed point",
        verdict,
        {
            "rho": lw.rho,
            "b": lw.b,
            "rho_plus_b": lw.hypothesis_rho_plus_b,
            "bound_max_excess": lw.bound_max_excess,
        },
        {
            "map": f"T(x) = {lw.rho:g} x - {lw.b / 2:g} sign(x)",
            "residual_at_0": lw.residual_at_zero,
            "residual_at_0_minus": lw.residual_below_zero,
            "residual_slope": lw.residual_slope,
            "two_cycle": list(lw.two_cycle),
            "ratio_across_0": lw.is_contraction_ratio,
        }
        if verdict == "false"
        else None,
        hypotheses="|T x - T y| <= r |x - y| + b for all x, y (sampled and at the worst pair); "
        "r + b < 1",
        notes="T(x) - x < 0 on [0, inf) and > 0 on (-inf, 0): no fixed point; iterates settle "
        "on a 2-cycle. This refutes the inference of the proof, not Theorem 3.3: the map is "
        "an abstract scalar map meeting E.3's bound, not a GDC operator. What holds with a lag "
        "is Theorem 3.3 (inexact iteration).",
        kind="proof step",
        reading="E.3's inference as a general step: every map meeting the additive bound with "
        "r + b < 1 is a contraction with a unique fixed point (an abstract scalar map, not a "
        "GDC operator)",
    )


def _inexact_iteration(inputs: CheckInputs, s: Theorem33Settings) -> ClaimResult:
    from gdc_theory.lag import inexact_iteration_check

    ii = inexact_iteration_check(rho=s.inexact_rho, b=s.inexact_b, seed=inputs.seed)
    return ClaimResult(
        "Theorem 3.3 (inexact iteration)",
        "corrected lag statement: Q_{k+1} = T Q_k + e_k, T a rho-contraction, ||e_k|| <= b: "
        "||Q_k - Q*|| <= rho^k ||Q_0 - Q*|| + b (1 - rho^k)/(1 - rho), with equality for "
        "T(x) = rho x, e_k = b",
        inexact_iteration_verdict(ii["max_excess_over_bound"], ii["equality_case_gap"]),
        ii,
        hypotheses="T a rho-contraction (frozen-switch GDC operator, rho = gamma = "
        f"{s.inexact_rho:g})",
        kind="corrected",
        reading="the lag as a bounded error added to each iterate of a contraction",
    )


def check(inputs: CheckInputs, settings: Theorem33Settings | None = None) -> list[ClaimResult]:
    """The Theorem 3.3 claims, on finite MDPs (the critic is not used; ``settings``:
    :meth:`Theorem33Settings.for_run` of ``inputs.quick`` when not given)."""
    from gdc_theory.contraction import theorem33_counterexample

    s = Theorem33Settings.for_run(inputs.quick) if settings is None else settings
    cfg = inputs.config
    f = theorem33_counterexample(
        gamma=inputs.gamma,
        k=cfg.k,
        c=cfg.c,
        eps=s.source_eps,
        seed=inputs.seed,
        n_restarts=s.n_restarts,
        n_local=s.n_local,
    )
    source = _source_settings(inputs, s, f)
    alg1 = _algorithm1()
    literal = _algorithm1_literal(inputs, s)
    current = _eq24(inputs, s)
    fixed = _fixed_sigma(inputs, f)
    lag = _additive_lag(inputs, s)
    inexact = _inexact_iteration(inputs, s)
    return [source, alg1, literal, current, fixed, lag, inexact]
