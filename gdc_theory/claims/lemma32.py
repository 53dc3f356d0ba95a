"""Lemma 3.2 in :func:`~gdc_theory.report.verify`: the architectural bounds via spectral norms.

Contents:
    * :func:`check` - the claims ``Lemma 3.2 (gradient)``, ``Lemma 3.2 (Hessian)`` (the second
      part as a bound at every weight scale) and ``Lemma 3.2 (Hessian, prod >= 1)`` (as
      ``O(prod ||W_l||^2)`` for networks whose product is at least 1) (numbers from
      :mod:`gdc_theory.gradient_lipschitz` and :mod:`gdc_theory.hessian_lipschitz`).
    * :func:`gradient_verdict`, :func:`hessian_verdict`, :func:`hessian_scale_verdict` - each
      claim's verdict from its numbers (``check`` and the tests call them).
    * :class:`Lemma32Settings` - the settings of the checks.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import torch

from gdc_theory.claims.base import CheckInputs, ClaimResult, Verdict, decide
from gdc_theory.critics import ConcatCritic, first_mlp

__all__ = [
    "Lemma32Settings",
    "check",
    "gradient_verdict",
    "hessian_scale_verdict",
    "hessian_verdict",
]


@dataclass(frozen=True)
class Lemma32Settings:
    """The settings of the Lemma 3.2 checks (:meth:`for_run` gives those of a run).

    Attributes:
        sdp_max_width: the widest layer LipSDP-Neuron certifies whole; a wider critic gets
            the compositional certificate.
        hessian_points: states of the batch the Hessian-Lipschitz constant is sampled at.
        eps: the Gaussian mollifier's bandwidth of a ReLU critic's Hessian.
        n_samples: Stein samples of that mollified Hessian.
        constants: the constants ``C`` of the printed form the witness family is tried with.
        large_scales: last-layer scales ``t`` of the ``prod >= 1`` reading.
    """

    sdp_max_width: int = 64
    hessian_points: int = 64
    eps: float = 0.05
    n_samples: int = 256
    constants: tuple[float, ...] = (1e-3, 1.0, 1e3)
    large_scales: tuple[float, ...] = (1.0, 4.0, 16.0)

    @classmethod
    def for_run(cls, quick: bool) -> Lemma32Settings:
        """The settings of a full run, or of a quick one (fewer points and samples)."""
        return cls(hessian_points=16, n_samples=64) if quick else cls()


Q_LEMMA32 = (
    '"suppose Q^eps has L layers with weight matrices {W_l} and activations with bounded '
    "derivatives. Then L_{grad Q^eps} <= O(prod_l ||W_l||_2), L_{H Q^eps} <= "
    'O((prod_l ||W_l||_2)^2)." (Lemma 3.2, eq. 3.1)'
)


def gradient_verdict(
    sampled_lower_bound: float, sdp_bound: float, sdp_certified: bool, spectral_norm_product: float
) -> Verdict:
    """``Lemma 3.2 (gradient)``: ``"holds"`` when sampled lower bound <= LipSDP certificate <=
    spectral-norm product (each step up to a relative ``1e-6``; the certificate only when it
    was verified), ``"false"`` otherwise.

    Example:
        >>> gradient_verdict(0.17, 0.43, True, 1.25), gradient_verdict(2.0, 0.43, True, 1.25)
        ('holds', 'false')
    """
    sampled, product = sampled_lower_bound, spectral_norm_product
    in_order = sampled <= product * (1 + 1e-6) and (
        not sdp_certified or (sampled <= sdp_bound * (1 + 1e-6) <= product * (1 + 1e-6) ** 2)
    )
    return decide(True, in_order)


def _all_violated(rows: Sequence[Mapping[str, Any]]) -> bool:
    return bool(rows and all(r["violated"] for r in rows))


def hessian_verdict(lipschitz_at_t1: float, rows: Sequence[Mapping[str, Any]]) -> Verdict:
    """``Lemma 3.2 (Hessian)``: ``"false"`` when every row of the printed-form witness (one
    constant ``C`` each, :func:`~gdc_theory.hessian_lipschitz.printed_hessian_form_witness`)
    is ``violated``; ``"vacuous"`` unless the measured Hessian-Lipschitz constant at ``t = 1``
    is positive."""
    return decide(lipschitz_at_t1 > 0, not _all_violated(rows))


def hessian_scale_verdict(mollified: bool, rows: Sequence[Mapping[str, Any]]) -> Verdict:
    """``Lemma 3.2 (Hessian, prod >= 1)``: ``"not applicable"`` unless the critic is
    Gaussian-mollified (the toolkit's bound ``Lip(H_eps) <= C L_a / eps^2`` is for that case);
    ``"vacuous"`` unless some row has ``prod >= 1``; ``"holds"`` when every such row's
    ``sampled`` stays within ``bound`` (``C prod^2 / eps^2``, relative ``1e-9``).

    Example:
        >>> hessian_scale_verdict(True, [{"prod": 1.2, "sampled": 4.3, "bound": 558.0}])
        'holds'
        >>> hessian_scale_verdict(True, [{"prod": 0.5, "sampled": 4.3, "bound": 90.0}])
        'vacuous'
    """
    if not mollified:
        return "not applicable"
    big = [r for r in rows if r["prod"] >= 1.0]
    return decide(bool(big), all(r["sampled"] <= r["bound"] * (1 + 1e-9) for r in big))


def check(inputs: CheckInputs, settings: Lemma32Settings | None = None) -> list[ClaimResult]:
    """The Lemma 3.2 claims on the first MLP head of ``inputs.critic``
    (``settings``: :meth:`Lemma32Settings.for_run` of ``inputs.quick`` when not given)."""
    from gdc_theory.gradient_lipschitz import (
        lipsdp_certificate,
        lipsdp_compositional,
        sampled_gradient_lipschitz,
        spectral_norm_product,
    )
    from gdc_theory.hessian_lipschitz import (
        mollified_hessian_lipschitz,
        printed_hessian_form_witness,
        sampled_hessian_lipschitz,
    )
    from gdc_theory.mlp import layers_to_module, mlp_layers

    if settings is None:
        settings = Lemma32Settings.for_run(inputs.quick)
    critic, obs, act = inputs.critic, inputs.obs, inputs.actions
    layers = mlp_layers(first_mlp(critic))
    od = obs.shape[-1]
    sl = slice(od, od + act.shape[-1])
    t0 = time.perf_counter()
    sampled = float(
        sampled_gradient_lipschitz(ConcatCritic(first_mlp(critic)), obs, act, seed=inputs.seed)
    )
    product = float(spectral_norm_product(layers, sl))
    widest = max(L.W.shape[0] for L in layers)
    if widest <= settings.sdp_max_width:
        sdp = lipsdp_certificate(layers, sl)
        sdp_bound, sdp_kind, sdp_ok = float(sdp.bound), "lipsdp_neuron", bool(sdp.certified)
    else:
        sdp_bound, _, results = lipsdp_compositional(layers, sl)
        sdp_bound, sdp_kind = float(sdp_bound), "lipsdp_compositional"
        sdp_ok = bool(results) and all(r.certified for r in results)
    verdict = gradient_verdict(sampled, sdp_bound, sdp_ok, product)
    out = [
        ClaimResult(
            "Lemma 3.2 (gradient)",
            Q_LEMMA32
            + " First part, read as L_a <= C prod ||W_l||_2 with C = prod sup|act'| (L_a the "
            "action-Lipschitz constant of Q): sampled lower bound <= LipSDP certificate "
            "(re-verified in numpy) <= spectral-norm product",
            verdict,
            {
                "sampled_lower_bound": sampled,
                "sdp_bound": sdp_bound,
                "spectral_norm_product": product,
                "sdp_kind": sdp_kind,
                "sdp_certified": sdp_ok,
                "seconds": time.perf_counter() - t0,
            },
            None
            if verdict == "holds"
            else {"sampled": sampled, "sdp": sdp_bound, "product": product},
            hypotheses="activations with bounded derivatives (ReLU: slope in [0, 1])",
            reading="L_a <= C prod ||W_l||_2 with C = prod sup|act'|, for this critic",
            critic=inputs.critic_kind,
        )
    ]
    n_h = settings.hessian_points
    relu = any(L.activation == "relu" for L in layers)
    s_obs, s_act = obs[:n_h].double(), act[:n_h].double()
    eps = settings.eps
    if relu:

        def lip(ls: Any) -> float:
            net = layers_to_module(ls)
            return mollified_hessian_lipschitz(
                lambda s, a: net(torch.cat([s, a], -1)),
                s_obs,
                s_act,
                eps,
                n_samples=settings.n_samples,
                seed=inputs.seed,
            )

        what = (
            f"ReLU critic, Gaussian-mollified (eps={eps}): first-order Stein H_eps, fixed samples"
        )
    else:

        def lip(ls: Any) -> float:
            return sampled_hessian_lipschitz(list(ls), s_obs, s_act, seed=inputs.seed)

        what = "smooth critic: exact autodiff Hessians"
    s1 = lip(layers)
    rows = printed_hessian_form_witness(lip, layers, settings.constants, sl)
    out.append(
        ClaimResult(
            "Lemma 3.2 (Hessian)",
            Q_LEMMA32
            + " Second part: there is a C with Lip(H Q^eps) <= C (prod ||W_l||_2)^2 for every "
            "such network. Witness family: the critic with its last layer scaled by t.",
            hessian_verdict(s1, rows),
            {
                "critic": what,
                "sampled_hessian_lipschitz_at_t1": s1,
                "scales_t": [r["t"] for r in rows],
                "constants_C": [r["C"] for r in rows],
            },
            {"rows": rows, "statement": "C (prod ||W(t)||)^2 < sampled Lip(H) at scale t"}
            if _all_violated(rows)
            else None,
            hypotheses="activations with bounded derivatives; a nonzero Hessian-Lipschitz "
            "constant at t = 1 (measured)",
            reading="one C for every network, at every weight scale (the witness needs the "
            "small scales t, where prod ||W_l|| < 1); the other natural reading, for "
            "prod ||W_l|| >= 1 only, is Lemma 3.2 (Hessian, prod >= 1)",
            critic=inputs.critic_kind,
            notes="Scaling the last layer by t scales Lip(H) by t and the printed form by t^2: "
            "for every C it fails once t < Lip(H)/(C prod^2). Corrected: Lip(H_eps) <= "
            "4/sqrt(2 pi e) L_a/eps^2 (mollified, sharp); layerwise sup|act''| bounds (smooth)."
            + (" The mollified value is a Monte-Carlo estimate." if relu else ""),
        )
    )
    out.append(_hessian_large_scales(inputs, settings, layers, sl, lip, relu, what))
    return out


def _hessian_large_scales(
    inputs: CheckInputs,
    settings: Lemma32Settings,
    layers: Sequence[Any],
    sl: slice,
    lip: Any,
    relu: bool,
    what: str,
) -> ClaimResult:
    from gdc_theory.gradient_lipschitz import spectral_norm_product
    from gdc_theory.hessian_lipschitz import mollified_bounds
    from gdc_theory.mlp import Layer

    eps = settings.eps
    rows: list[dict[str, Any]] = []
    if relu:
        last = layers[-1]
        for t in settings.large_scales:
            scaled = [*layers[:-1], Layer(last.W * t, last.b * t, last.activation)]
            prod = float(spectral_norm_product(scaled, sl))
            proven = mollified_bounds(prod, eps)[1]  # C L_a / eps^2 with L_a <= prod
            rows.append(
                {
                    "t": t,
                    "prod": prod,
                    "sampled": float(lip(scaled)),
                    "proven_bound": proven,
                    "bound": proven * max(prod, 1.0),
                }
            )
    verdict = hessian_scale_verdict(relu, rows)
    return ClaimResult(
        "Lemma 3.2 (Hessian, prod >= 1)",
        Q_LEMMA32 + " Second part, read as a big-O for large weights: there is a C with "
        "Lip(H Q^eps) <= C (prod ||W_l||_2)^2 for every such network with prod ||W_l||_2 >= 1. "
        "Family: the critic with its last layer scaled by t >= 1.",
        verdict,
        {
            "critic": what,
            "eps": eps,
            "C": mollified_bounds(1.0, eps)[1],
            "rows": rows,
        },
        {"rows": rows} if verdict == "false" else None,
        hypotheses="a Gaussian-mollified ReLU critic (bandwidth eps); prod ||W_l||_2 >= 1",
        notes="Holds by the toolkit's bound Lip(H_eps) <= 4/sqrt(2 pi e) L_a/eps^2 (sharp) with "
        "L_a <= prod ||W_l|| (ReLU) <= prod^2 once prod >= 1, so C = 4/sqrt(2 pi e)/eps^2; "
        "the sampled values check it (sampled <= proven_bound <= bound). With the every-scale "
        "reading (Lemma 3.2 (Hessian)) it is false."
        if relu
        else "The toolkit's big-O bound is for Gaussian-mollified critics; this critic is "
        "smooth (for smooth activations, scaling the first layer by t scales Lip(H) like t^3).",
        reading="for prod ||W_l||_2 >= 1 only (a big-O in the large-weight regime), C allowed "
        "to depend on the mollifier's bandwidth",
        critic=inputs.critic_kind,
    )
