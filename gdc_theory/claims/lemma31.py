"""Lemma 3.1 in :func:`~gdc_theory.report.verify`: the exactly mollified risk is sup-norm
Lipschitz in Q; without a mollifier it is not.

Contents:
    * :func:`check` - the claims ``Theorem 3.3 premise (no mollifier)`` (not a statement of
      the source: what Theorem 3.3 needs when read with Algorithm 1's unmollified kappa) and
      ``Lemma 3.1 (mollified)``
      (numbers from :mod:`gdc_theory.mollified_risk` and :mod:`gdc_theory.contraction`).
    * :func:`no_mollifier_verdict`, :func:`mollified_verdict` - each claim's verdict from its
      numbers (``check`` and the tests call them).
    * :class:`Lemma31Settings` - the settings of the checks.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gdc_theory.claims.base import CheckInputs, ClaimResult, Verdict, decide, sci

__all__ = ["Lemma31Settings", "check", "mollified_verdict", "no_mollifier_verdict"]


@dataclass(frozen=True)
class Lemma31Settings:
    """The settings of the Lemma 3.1 checks (:meth:`for_run` gives those of a run).

    Attributes:
        grid_points: points of the no-mollifier probe's action grid on ``[-1, 1]``.
        omegas: that probe's sine-bump frequencies, increasing.
        delta: the sine bump's amplitude (the sup-norm change of Q).
        eps: the mollifier's bandwidth of the mollified check.
        action_points: points of the finite-MDP operators' action grid on ``[-1, 1]``.
        gamma: those operators' discount.
        k: their sigmoid slope.
        n_pairs: random pairs of Q tables against the grid constant.
        continuum_omegas: ``(lowest, highest, count)`` of the log-spaced frequencies of the
            continuum sine ratio.
    """

    grid_points: int = 20001
    omegas: tuple[float, ...] = (10.0, 100.0, 1000.0)
    delta: float = 1e-6
    eps: float = 0.1
    action_points: int = 41
    gamma: float = 0.9
    k: float = 1.0
    n_pairs: int = 2000
    continuum_omegas: tuple[float, float, int] = (0.1, 1e3, 400)

    @classmethod
    def for_run(cls, quick: bool) -> Lemma31Settings:
        """The settings of a full run, or of a quick one (fewer random pairs)."""
        return cls(n_pairs=200) if quick else cls()


Q_LEMMA31 = (
    '"Let Q^eps := Q * p_eps denote its convolution with a Gaussian mollifier of radius eps > 0. '
    "Assume Q^eps in C^2 on the domain of interest. Define kappa^eps via Eq. (2.1) but computed "
    'from Q^eps. Then kappa^eps is Lipschitz continuous." (Lemma 3.1), used by the proof of '
    'Theorem 3.3 as "|sigma_Q1 - sigma_Q2| <= k/4 |kappa_Q1 - kappa_Q2| <= k/4 L_kappa^Q Delta Q" '
    "(E.3): read as Lipschitz continuity of Q -> kappa in the sup norm."
)


def _grows_like_c_omega2(c: float, omegas: Sequence[float], ratios: Sequence[float]) -> bool:
    return bool(c > 0 and np.all(np.diff(ratios) > 0) and ratios[-1] >= 0.99 * c * omegas[-1] ** 2)


def no_mollifier_verdict(c: float, omegas: Sequence[float], ratios: Sequence[float]) -> Verdict:
    """``Theorem 3.3 premise (no mollifier)``: ``"false"`` when the sine-bump ratios
    ``|kappa(delta sin(omega a)) - kappa(0)| / delta`` (increasing ``omegas``) keep growing and
    the last reaches ``0.99 c omega^2``, so no sup-norm constant exists; ``"vacuous"`` when
    ``c <= 0`` (no curvature term).

    Example:
        >>> no_mollifier_verdict(0.5, [10.0, 100.0], [51.0, 5001.0])
        'false'
    """
    return decide(c > 0, not _grows_like_c_omega2(c, omegas, ratios))


def mollified_verdict(
    eps: float,
    L_kappa_discrete: float,
    max_ratio_random_pairs: float,
    L_kappa_continuum_exact: float,
    max_ratio_continuum_sine: float,
) -> Verdict:
    """``Lemma 3.1 (mollified)``: ``"holds"`` when no measured ratio exceeds its constant (up to a
    relative ``1e-9`` on the grid and ``1e-12`` in the closed form); ``"vacuous"`` unless
    ``eps > 0``.

    Example:
        >>> mollified_verdict(0.1, 48.9, 48.9, 48.88, 37.2)
        'holds'
    """
    on_grid = max_ratio_random_pairs <= L_kappa_discrete * (1 + 1e-9)
    in_continuum = max_ratio_continuum_sine <= L_kappa_continuum_exact * (1 + 1e-12)
    return decide(eps > 0, on_grid and in_continuum)


def check(inputs: CheckInputs, settings: Lemma31Settings | None = None) -> list[ClaimResult]:
    """The Lemma 3.1 claims on the exactly mollified risk and without a mollifier
    (``settings``: :meth:`Lemma31Settings.for_run` of ``inputs.quick`` when not given)."""
    from gdc_theory.contraction import GDCOperator, pair_ratio, random_mdp, tightness_pair
    from gdc_theory.mollified_risk import (
        L_kappa_continuum,
        L_kappa_continuum_exact,
        discretisation_gap,
        sine_probe,
        smoothed_sine_ratio,
    )

    s = Lemma31Settings.for_run(inputs.quick) if settings is None else settings
    c = inputs.config.c
    grid = np.linspace(-1.0, 1.0, s.grid_points)
    omegas = list(s.omegas)
    raw = sine_probe(grid, c, omegas, delta=s.delta)
    closed = [smoothed_sine_ratio(w, 0.0, c) for w in omegas]
    verdict = no_mollifier_verdict(c, omegas, raw)
    res = [
        ClaimResult(
            "Theorem 3.3 premise (no mollifier)",
            "Theorem 3.3's L_kappa exists for kappa of eq. 2.1 computed from Q itself (no "
            'mollifier): "L_kappa is the Lipschitz constant of kappa" (Theorem 3.3), in the sup '
            "norm of Q. The source does not state this (its Lemma 3.1 assumes a mollifier); "
            "Theorem 3.3 needs it when read with the unmollified kappa of Algorithm 1, line 8",
            verdict,
            {
                "ratio_at_largest_omega": float(raw[-1]),
                "c": c,
                "omegas": omegas,
                "ratios": raw.tolist(),
                "closed_form_ratios": closed,
            },
            {
                "Q1": "0",
                "Q2": f"{sci(s.delta)} sin(omega a) on [-1, 1], omega = {omegas}",
                "sup_norm_Q1_minus_Q2": s.delta,
                "kappa_change_over_sup_norm": raw.tolist(),
                "growth": "ratio = omega sqrt(1 + c^2 omega^2) >= c omega^2: unbounded",
            }
            if verdict == "false"
            else None,
            hypotheses="Q bounded and C^2; c > 0 (the curvature term is present)",
            notes="No constant exists: the ratio grows like c omega^2. This refutes no statement "
            "of the source; it makes Theorem 3.3 read literally (Algorithm 1's kappa) vacuous, "
            "see Theorem 3.3 (Algorithm 1, literal).",
            kind="premise",
            reading="L_kappa as the sup-norm Lipschitz constant of Q -> kappa, kappa of eq. 2.1 "
            "with exact derivatives of Q (no mollifier)",
        )
    ]
    eps, n, gamma, k = s.eps, s.action_points, s.gamma, s.k
    g = np.linspace(-1.0, 1.0, n)
    rng = np.random.default_rng(inputs.seed)
    P = np.zeros((2, n, 2))
    P[0, :, 1] = P[1, :, 0] = 1.0
    op = GDCOperator(P, np.ones((2, n)), gamma, g, k=k, c=max(c, 1e-12), eps=eps)
    gap = discretisation_gap(eps, max(c, 1e-12), g)
    Q1, Q2, kappa0 = tightness_pair(op, 0, n // 2)
    op_t = GDCOperator(P, np.ones((2, n)), gamma, g, k=k, c=max(c, 1e-12), eps=eps, kappa0=kappa0)
    P2, R2 = random_mdp(2, g, rng)
    op_r = GDCOperator(P2, R2, gamma, g, k=k, c=c, eps=eps)
    worst = 0.0
    for _ in range(s.n_pairs):
        q1 = rng.normal(size=(2, n))
        q2 = q1 + 10 ** rng.uniform(-6, 0) * rng.choice([-1.0, 1.0], size=(2, n))
        worst = max(
            worst, float(np.abs(op_r.kappa(q1) - op_r.kappa(q2)).max() / np.abs(q1 - q2).max())
        )
    ws = np.geomspace(*s.continuum_omegas)
    cont_sine = max(smoothed_sine_ratio(float(w), eps, c) for w in ws)
    L_cont = L_kappa_continuum_exact(eps, c)
    res.append(
        ClaimResult(
            "Lemma 3.1 (mollified)",
            Q_LEMMA31 + " Checked for the exactly mollified kappa in one action dimension: on the "
            "discretised operator of the finite-MDP checks (grid constant) and in the continuum "
            "(closed-form constant).",
            mollified_verdict(eps, gap["discrete"], worst, L_cont, cont_sine),
            {
                "eps": eps,
                "L_kappa_discrete": gap["discrete"],
                "L_kappa_continuum_exact": L_cont,
                "L_kappa_continuum_bound": L_kappa_continuum(eps, max(c, 1e-12)),
                "discretisation_relative_gap": gap["relative_gap"],
                "max_ratio_random_pairs": worst,
                "max_ratio_continuum_sine": cont_sine,
                "certified_modulus_attained_fraction": pair_ratio(op_t, Q1, Q2)
                / op_t.certified_modulus(),
            },
            hypotheses="Gaussian mollifier with eps > 0; Q bounded (sup norm)",
            reading="Lipschitz continuity of Q -> kappa^eps in the sup norm of Q (the sense of "
            "E.3), for the exactly mollified kappa (the expectation over the mollifier, not a "
            "Monte-Carlo estimate) in one action dimension",
            notes="L = (2/eps^2) [F(x-) - F(x+)], F(x) = (eps - c x) phi(x) in the continuum; "
            "grows like sqrt(2/pi)/eps + c 4 phi(1)/eps^2. The grid constant certifies the "
            "discretised operator only.",
        )
    )
    return res
