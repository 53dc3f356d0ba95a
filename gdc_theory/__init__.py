"""gdc_theory: numerical checks of the theory behind Geodesic Duality Control.

Each module turns one group of the source's claims into statements that a
computer can check, and reports what holds and what does not, with a witness:

* :mod:`.symbolic` - exact constants (activation derivative suprema, Gaussian moments, units).
* :mod:`.lipschitz` - Lemma 3.2: spectral-norm products, LipSDP certificates, mollified bounds.
* :mod:`.contraction` - Theorem 3.3 on finite MDPs, and App. K's contraction margin.
* :mod:`.safety_margin` - Proposition 4.1 as printed and corrected.
* :mod:`.report` - :func:`verify`, the report behind ``gdc verify``.
* :mod:`.strategies` - hypothesis strategies for the tests (needs hypothesis).

Names are loaded on first use, so ``import gdc_theory`` imports neither torch,
sympy nor cvxpy.

Example:
    >>> import gdc_theory
    >>> gdc_theory.certified_modulus(0.9, 1.0, 0.0, 1.0)
    0.9
"""

from __future__ import annotations

from gdc_wrappers._lazy import lazy_loader

#: Public name -> defining module (relative to this package).
_LAZY: dict[str, str] = {
    # contraction
    "ActionMollifier": ".contraction",
    "ContractionMargin": ".contraction",
    "GDCOperator": ".contraction",
    "L_kappa_continuum": ".contraction",
    "L_kappa_mollified": ".contraction",
    "LaggedMap": ".contraction",
    "ModulusWitness": ".contraction",
    "Theorem33Findings": ".contraction",
    "certified_modulus": ".contraction",
    "contraction_margin": ".contraction",
    "empirical_modulus": ".contraction",
    "eps_needed_for_contraction": ".contraction",
    "inexact_iteration": ".contraction",
    "inexact_iteration_bound": ".contraction",
    "lagged_map_without_fixed_point": ".contraction",
    "pair_ratio": ".contraction",
    "random_mdp": ".contraction",
    "risk_kappa": ".contraction",
    "search_modulus": ".contraction",
    "sine_probe": ".contraction",
    "theorem33_counterexample": ".contraction",
    "tightness_pair": ".contraction",
    # safety_margin
    "QuadraticModel": ".safety_margin",
    "RolloutCheck": ".safety_margin",
    "corrected_bounds": ".safety_margin",
    "printed_bound": ".safety_margin",
    "printed_monotonicity_witness": ".safety_margin",
    "rollout_check": ".safety_margin",
    "search_printed_violation": ".safety_margin",
    # report
    "ClaimResult": ".report",
    "ConcatCritic": ".report",
    "MinCritic": ".report",
    "SineBump": ".report",
    "VerificationReport": ".report",
    "load_sb3_critic": ".report",
    "make_critic": ".report",
    "verify": ".report",
    # strategies
    "action_grids": ".strategies",
    "finite_mdps": ".strategies",
    "gdc_operators": ".strategies",
    "q_tables": ".strategies",
    "quadratic_models": ".strategies",
    # symbolic
    "ACTIVATIONS": ".symbolic",
    "ActivationSup": ".symbolic",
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
    "UNIT_SYMBOLS": ".symbolic",
    "sigmoid_max_slope": ".symbolic",
    # lipschitz
    "HomogeneityWitness": ".lipschitz",
    "Layer": ".lipschitz",
    "LipSDPResult": ".lipschitz",
    "SmoothBounds": ".lipschitz",
    "gradient_lipschitz_bound": ".lipschitz",
    "hessian_lipschitz_bound": ".lipschitz",
    "layers_to_module": ".lipschitz",
    "lemma32_homogeneity_check": ".lipschitz",
    "lipsdp_certificate": ".lipschitz",
    "lipsdp_compositional": ".lipschitz",
    "lipsdp_matrix": ".lipschitz",
    "mlp_layers": ".lipschitz",
    "mollified_bounds": ".lipschitz",
    "relu_smoothed_hessian": ".lipschitz",
    "relu_smoothed_hessian_derivative": ".lipschitz",
    "sampled_gradient_lipschitz": ".lipschitz",
    "sampled_hessian_lipschitz": ".lipschitz",
    "sampled_hessian_norm": ".lipschitz",
    "smooth_mlp_bounds": ".lipschitz",
    "spectral_norm_product": ".lipschitz",
    "spectral_norms": ".lipschitz",
    "verify_lipsdp": ".lipschitz",
}

__all__ = sorted(_LAZY)


__getattr__, __dir__ = lazy_loader(__name__, _LAZY, globals())
