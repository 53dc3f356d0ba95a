"""gdc_theory: numerical checks of the theory behind Geodesic Duality Control.

Each module checks one family of the source's claims and reports what holds and what does
not, with a witness (``THEORY.md`` is generated from :func:`verify`'s report):

* :mod:`.mollified_risk` - Lemma 3.1: the exactly mollified risk is sup-norm Lipschitz in Q
  (discrete and continuum constants); without a mollifier it is not.
* :mod:`.estimator_risk` - Lemma 3.1 for the Monte-Carlo estimators GDC runs.
* :mod:`.gradient_lipschitz` - Lemma 3.2 (gradient): spectral-norm products, LipSDP certificates.
* :mod:`.hessian_lipschitz` - Lemma 3.2 (Hessian): the homogeneity counterexample, layerwise
  and mollified bounds.
* :mod:`.contraction` - Theorem 3.3 on finite MDPs (source settings, Algorithm 1, eq. 2.4).
* :mod:`.lag` - Theorem 3.3's lag term: no fixed point from an additive bound; inexact iteration.
* :mod:`.margin` - App. K's logged contraction margin.
* :mod:`.safety_margin` - Proposition 4.1 as printed and corrected, on exact models.
* :mod:`.rollout_margin` - Proposition 4.1 on Dynamic-Optimal-Trap rollouts, and a calibrated margin.
* :mod:`.mlp`, :mod:`.symbolic` - MLP layer lists; exact constants with sympy.
* :mod:`.report` - :func:`verify`, the report behind ``gdc verify``; :mod:`.render` writes
  ``THEORY.md`` from its JSON.
* :mod:`.claims` - the report's checks, one module per claim, each with the functions that
  decide its verdicts; :mod:`.critics` - the critics it checks.
* :mod:`.strategies` - hypothesis strategies for the tests (need hypothesis when called).

Names are loaded on first use, so ``import gdc_theory`` imports neither torch, sympy nor cvxpy.

Example:
    >>> import gdc_theory
    >>> gdc_theory.certified_modulus(0.9, 1.0, 0.0, 1.0)
    0.9
"""

from __future__ import annotations

import importlib
from typing import Any

#: Public name -> defining module (relative to this package).
_LAZY: dict[str, str] = {
    # contraction
    "Algorithm1Witness": ".contraction",
    "GDCOperator": ".contraction",
    "ModulusWitness": ".contraction",
    "Theorem33Findings": ".contraction",
    "algorithm1_counterexample": ".contraction",
    "certified_modulus": ".contraction",
    "empirical_modulus": ".contraction",
    "eps_needed_for_contraction": ".contraction",
    "pair_ratio": ".contraction",
    "printed_rho": ".contraction",
    "random_mdp": ".contraction",
    "search_modulus": ".contraction",
    "theorem33_counterexample": ".contraction",
    "tightness_pair": ".contraction",
    # estimator_risk
    "EstimatorProbe": ".estimator_risk",
    "estimator_scope": ".estimator_risk",
    "estimator_sine_probe": ".estimator_risk",
    "exact_mollified_constant": ".estimator_risk",
    "risk_kappa": ".estimator_risk",
    "sample_set_constants": ".estimator_risk",
    # gradient_lipschitz
    "LipSDPResult": ".gradient_lipschitz",
    "lipsdp_certificate": ".gradient_lipschitz",
    "lipsdp_compositional": ".gradient_lipschitz",
    "lipsdp_matrix": ".gradient_lipschitz",
    "sampled_gradient_lipschitz": ".gradient_lipschitz",
    "spectral_norm_product": ".gradient_lipschitz",
    "verify_lipsdp": ".gradient_lipschitz",
    # hessian_lipschitz
    "HomogeneityWitness": ".hessian_lipschitz",
    "SmoothBounds": ".hessian_lipschitz",
    "gradient_lipschitz_bound": ".hessian_lipschitz",
    "hessian_lipschitz_bound": ".hessian_lipschitz",
    "lemma32_homogeneity_check": ".hessian_lipschitz",
    "mollified_bounds": ".hessian_lipschitz",
    "mollified_hessian_lipschitz": ".hessian_lipschitz",
    "printed_hessian_form_witness": ".hessian_lipschitz",
    "relu_smoothed_hessian": ".hessian_lipschitz",
    "relu_smoothed_hessian_derivative": ".hessian_lipschitz",
    "sampled_hessian_lipschitz": ".hessian_lipschitz",
    "sampled_hessian_norm": ".hessian_lipschitz",
    "smooth_mlp_bounds": ".hessian_lipschitz",
    # lag
    "LagWitness": ".lag",
    "LaggedMap": ".lag",
    "inexact_iteration": ".lag",
    "inexact_iteration_bound": ".lag",
    "inexact_iteration_check": ".lag",
    "lag_witness": ".lag",
    "lagged_map_without_fixed_point": ".lag",
    # margin
    "ContractionMargin": ".margin",
    "contraction_margin": ".margin",
    # mlp
    "EPS64": ".mlp",
    "REDUCED_DENSE_LIMIT": ".mlp",
    "Layer": ".mlp",
    "act_consts": ".mlp",
    "as_critic": ".mlp",
    "check_layers": ".mlp",
    "columns": ".mlp",
    "layers_to_module": ".mlp",
    "mlp_layers": ".mlp",
    "param_dtype": ".mlp",
    "restricted": ".mlp",
    "spectral_norms": ".mlp",
    "up": ".mlp",
    # mollified_risk
    "ActionMollifier": ".mollified_risk",
    "L_kappa_continuum": ".mollified_risk",
    "L_kappa_continuum_exact": ".mollified_risk",
    "L_kappa_mollified": ".mollified_risk",
    "discretisation_gap": ".mollified_risk",
    "finite_positive": ".mollified_risk",
    "sine_probe": ".mollified_risk",
    "smoothed_sine_ratio": ".mollified_risk",
    # render
    "render_theory": ".render",
    # report
    "ClaimResult": ".report",
    "ConcatCritic": ".report",
    "MinCritic": ".report",
    "SineBump": ".report",
    "VerificationReport": ".report",
    "decide": ".report",
    "load_sb3_critic": ".report",
    "make_critic": ".report",
    "verify": ".report",
    # rollout_margin
    "CalibratedMargin": ".rollout_margin",
    "RolloutCheck": ".rollout_margin",
    "calibrated_margin": ".rollout_margin",
    "conformal_quantile": ".rollout_margin",
    "rollout_check": ".rollout_margin",
    # safety_margin
    "QuadraticModel": ".safety_margin",
    "corrected_bounds": ".safety_margin",
    "printed_C_tau_a_needed": ".safety_margin",
    "printed_bound": ".safety_margin",
    "printed_monotonicity_witness": ".safety_margin",
    "search_printed_violation": ".safety_margin",
    "static_boundary_witness": ".safety_margin",
    # strategies
    "action_grids": ".strategies",
    "finite_mdps": ".strategies",
    "gdc_operators": ".strategies",
    "q_tables": ".strategies",
    "quadratic_models": ".strategies",
    # symbolic
    "ACTIVATIONS": ".symbolic",
    "ActivationSup": ".symbolic",
    "UNIT_SYMBOLS": ".symbolic",
    "UnitsCheck": ".symbolic",
    "activation_derivative_info": ".symbolic",
    "activation_derivative_sup": ".symbolic",
    "activation_slope_bounds": ".symbolic",
    "correlated_product_abs_moment": ".symbolic",
    "eig2x2": ".symbolic",
    "gaussian_abs_moment": ".symbolic",
    "gaussian_norm_mean": ".symbolic",
    "mollified_hessian_lipschitz_constant": ".symbolic",
    "mollified_hessian_norm_constant": ".symbolic",
    "safety_margin_units": ".symbolic",
    "sigmoid_max_slope": ".symbolic",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
