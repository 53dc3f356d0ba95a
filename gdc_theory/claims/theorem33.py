"""Theorem 3.3 in :func:`~gdc_theory.report.verify`: is the GDC operator a contraction?

Contents:
    * :func:`check` - the claims ``Theorem 3.3 (source settings)``, ``(Algorithm 1)``,
      ``(eq. 2.4)``, ``(fixed sigma)``, ``(additive lag)`` and ``(inexact iteration)``
      (numbers from :mod:`gdc_theory.contraction` and :mod:`gdc_theory.lag`).
"""

from __future__ import annotations

import numpy as np

from gdc_theory.claims.base import CheckInputs, ClaimResult, decide

__all__ = ["check"]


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


def check(inputs: CheckInputs) -> list[ClaimResult]:
    from gdc_theory.contraction import (
        GDCOperator,
        algorithm1_counterexample,
        pair_ratio,
        printed_rho,
        random_mdp,
        search_modulus,
        theorem33_counterexample,
    )
    from gdc_theory.lag import inexact_iteration_check, lag_witness

    cfg = inputs.config
    quick = inputs.quick
    f = theorem33_counterexample(
        k=cfg.k,
        c=cfg.c,
        eps=1e-3,
        seed=inputs.seed,
        n_restarts=12 if quick else 48,
        n_local=8 if quick else 48,
    )
    d = f.to_dict()
    source = ClaimResult(
        "Theorem 3.3 (source settings)",
        Q_THM33 + " At gamma = 0.99, eps = 1e-3 (times 1/sqrt(3)), rewards in [-1, 1].",
        decide(f.hypothesis_met, f.witness.ratio <= 1.0),
        {
            "printed_rho_at_tau0": f.printed_rho,
            "printed_rho_continuum_at_tau0": f.printed_rho_continuum,
            "L_kappa_discrete": f.L_kappa,
            "L_kappa_continuum": f.L_kappa_continuum,
            "gamma": 0.99,
            "k": cfg.k,
            "c": cfg.c,
            "eps_abs": d["settings"]["eps_abs"],
            "eps_needed_for_rho_below_1": f.eps_needed,
            "grid_points": d["settings"]["grid_points"],
            "non_contraction_pair": d["witness"],
        },
        hypotheses="(3.2) at tau = 0: gamma + k/4 L_kappa ||R||_inf < 1",
        notes="The hypothesis cannot be met (rho >> 1 with either constant), so the theorem says "
        "nothing here; the operator is not a contraction there either (non_contraction_pair).",
    )
    w = algorithm1_counterexample()
    norms_ok = all(
        abs(a - b) <= 1e-15 * max(1.0, b) for a, b in zip(w.sup_norms, w.deltas, strict=True)
    )
    alg1_false = w.hypothesis_met and norms_ok and w.max_ratio > 1.0
    alg1 = ClaimResult(
        "Theorem 3.3 (Algorithm 1)",
        Q_THM33 + " With sigma evaluated at the greedy next action (Algorithm 1), no lag.",
        decide(w.hypothesis_met, not alg1_false),
        {
            "rho_discrete": w.rho["discrete"],
            "rho_continuum": w.rho["continuum"],
            "max_ratio": w.max_ratio,
            "deltas": w.deltas,
            "ratios": w.ratios,
            "log_slope": w.log_slope,
        },
        w.summary() if alg1_false else None,
        hypotheses="(3.2) with tau = 0, checked with the grid's and the continuum's L_kappa",
        notes="Two near-tied greedy actions with different risks: a change of delta moves the "
        "argmax, sigma jumps, and the ratio grows like 1/delta. No modulus exists.",
    )
    # eq. 2.4: sigma at (s, a); (3.2) met by scaling the rewards
    n = 41
    g = np.linspace(-1.0, 1.0, n)
    rng = np.random.default_rng(inputs.seed)
    P, R = random_mdp(3, g, rng)
    probe = GDCOperator(P, R, 0.5, g, k=cfg.k, c=cfg.c, eps=0.1)
    scale = 0.4 / (cfg.k / 4.0 * max(probe.L_kappa(), printed_rho(probe)["L_kappa_continuum"]))
    op = GDCOperator(P, R * scale, 0.5, g, k=cfg.k, c=cfg.c, eps=0.1, evaluate_at="current")
    rho = printed_rho(op)
    found = search_modulus(op, seed=inputs.seed, n_restarts=16 if quick else 64, n_local=16)
    worst = found.ratio
    for _ in range(100 if quick else 1000):
        q1 = rng.normal(size=op.shape)
        q2 = q1 + 10 ** rng.uniform(-6, 0) * rng.normal(size=op.shape)
        worst = max(worst, pair_ratio(op, q1, q2))
    current = ClaimResult(
        "Theorem 3.3 (eq. 2.4)",
        Q_THM33 + " With sigma evaluated at (s, a) (eq. 2.4), no lag, discretised operator.",
        decide(rho["discrete"] < 1.0, worst <= rho["discrete"] * (1 + 1e-9) + found.rounding),
        {
            "rho_discrete": rho["discrete"],
            "rho_continuum": rho["continuum"],
            "certified_modulus": op.certified_modulus(),
            "max_ratio_found": worst,
        },
        hypotheses="(3.2) with tau = 0 (rewards scaled so that k/4 L_kappa ||R|| = 0.4, gamma = "
        "0.5)",
        notes="The proof's bound holds for this variant: gamma + k/4 L_kappa ||R+||_inf is a "
        "modulus (attained, see the tests).",
    )
    fixed = ClaimResult(
        "Theorem 3.3 (fixed sigma)",
        "with sigma frozen, T_G is a Bellman operator with reward R - sigma max(R, 0), hence a "
        "gamma-contraction, and the modulus gamma is attained",
        decide(
            True,
            f.fixed_sigma_max_ratio <= 0.99 + f.fixed_sigma_rounding
            and abs(f.fixed_sigma_ratio_constant_shift - 0.99) < 1e-9,
        ),
        {
            "gamma": 0.99,
            "search_max_ratio": f.fixed_sigma_max_ratio,
            "constant_shift_ratio": f.fixed_sigma_ratio_constant_shift,
        },
        hypotheses="gamma < 1; sigma independent of Q",
    )
    lw = lag_witness(0.5, 0.1, seed=inputs.seed)
    lag_false = lw.hypothesis_met and not lw.has_fixed_point
    lag = ClaimResult(
        "Theorem 3.3 (additive lag)",
        Q_E3 + ": a map with ||T x - T y|| <= r ||x - y|| + b and r + b < 1 is a contraction "
        "with a unique fixed point",
        decide(lw.hypothesis_met, not lag_false),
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
        if lag_false
        else None,
        hypotheses="|T x - T y| <= r |x - y| + b for all x, y (sampled and at the worst pair); "
        "r + b < 1",
        notes="T(x) - x < 0 on [0, inf) and > 0 on (-inf, 0): no fixed point; iterates settle "
        "on a 2-cycle.",
    )
    ii = inexact_iteration_check(seed=inputs.seed)
    inexact = ClaimResult(
        "Theorem 3.3 (inexact iteration)",
        "corrected lag statement: Q_{k+1} = T Q_k + e_k, T a rho-contraction, ||e_k|| <= b: "
        "||Q_k - Q*|| <= rho^k ||Q_0 - Q*|| + b (1 - rho^k)/(1 - rho), with equality for "
        "T(x) = rho x, e_k = b",
        decide(True, ii["max_excess_over_bound"] <= 1e-9 and ii["equality_case_gap"] <= 1e-9),
        ii,
        hypotheses="T a rho-contraction (frozen-switch GDC operator, rho = gamma = 0.9)",
    )
    return [source, alg1, current, fixed, lag, inexact]
