"""Action-derivatives of the smoothed critic ``Q_eps``: one interface, one class per estimator.

Classes:
    * :class:`DerivativeEstimator` - the interface: a batch's action-gradient and Hessian, or
      Hessian-vector products, of the smoothed critic, optionally restricted to a subspace.
    * :class:`ActionDerivatives` - what one call of an estimator returns.
    * :class:`ExactAutodiff` - exact autodiff derivatives of the critic (``mollifier="none"``).
    * :class:`SoftplusAutodiff` - autodiff derivatives of the softplus surrogate.
    * :class:`SoftplusClosedForm` - the softplus surrogate's derivatives in closed form, for a
      critic that is a plain MLP chain.
    * :class:`SteinFirstOrder` - Stein estimates from action-gradients at antithetic points
      (``mollifier="gaussian"``).
    * :class:`SteinZeroOrder` - Stein estimates from critic values only
      (``mollifier="gaussian_zero_order"``).

Functions:
    * :func:`estimator_for` - the estimator a :class:`~gdc_wrappers.config.GDCConfig` asks
      for on a batch, and the curvature form it delivers.

The estimators:

* :class:`ExactAutodiff`: the per-sample gradients are ``torch.func.grad`` of the batch
  sum (a critic that treats rows independently has a block-diagonal Jacobian, so this
  gives every sample's own gradient in one batched backward). Hessian-vector products
  for all samples at once come from ``torch.func.vjp`` of that gradient function: the
  gradient graph is built once and re-used by every product (reverse-over-reverse, the
  batched form of the source's Algorithm 2). Forward-over-reverse (``jvp`` of ``grad``)
  computes the same ``H v`` but re-runs the forward and backward pass for every product.
  This is correct for smooth critics (tanh, SiLU, ...). **For a ReLU critic the Hessian
  is exactly zero almost everywhere** (ERRATA.md item 3).
* :class:`SoftplusAutodiff`: the same autodiff, of the critic's deterministic softplus
  surrogate (:func:`~gdc_wrappers.core.surrogate.softplus_surrogate`): every ReLU unit
  becomes ``softplus_beta`` with ``beta`` set per unit from the action bandwidth. No Monte
  Carlo: repeated calls on one batch agree exactly.
* :class:`SoftplusClosedForm`: the same surrogate's value, gradient and *full* Hessian in
  closed form (:func:`~gdc_wrappers.core.surrogate.chain_from_parsed`), for a critic whose
  evaluation is a plain MLP chain on ``cat([features, actions])``.
* :class:`SteinFirstOrder` / :class:`SteinZeroOrder`: Stein estimators of the derivatives
  of ``Q_eps`` from ``n_samples`` antithetic pairs (:mod:`gdc_wrappers.core.mollifier`).
  One call draws one set of samples; they define one fixed symmetric matrix, so every
  product of the Hessian-vector function a call returns (a whole Lanczos run) sees the
  same matrix.

Shapes. ``obs`` is ``(..., *obs_shape)`` and ``actions`` is ``(..., d)`` with the same
leading batch dimensions ``...``; the critic maps them to ``(...)`` or ``(..., 1)`` and
treats every leading index independently. An optional ``basis`` ``(..., d, k)`` restricts
the curvature to its columns' span (``k = d`` without one). A call returns
:class:`ActionDerivatives` with ``gradient (..., d)`` (never restricted), ``finite (...)``,
and ``hessian (..., k, k)`` or ``hvp: (..., k) -> (..., k)``. :class:`ExactAutodiff`
takes any number of leading dimensions (a critic stacked over seeds on ``(S, B, ...)``);
the softplus and Stein estimators take exactly one, ``(B, d)``: the surrogate measures
its per-unit scales on the batch's first row and parses an MLP with 2-D weights, and the
Stein samples are drawn as ``(B, n, d)``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar, Literal

import torch
from torch.func import grad, vjp, vmap

from ..config import GDCConfig
from .mollifier import (
    SampledHessian,
    antithetic_actions,
    bandwidth,
    draw_directions,
    first_order_stein,
    zero_order_stein,
)
from .surrogate import (
    ParsedChain,
    chain_from_parsed,
    compiled_chain_from_parsed,
    parse_chain,
    relu_sites,
    softplus_surrogate,
)

__all__ = [
    "ActionDerivatives",
    "DerivativeEstimator",
    "ExactAutodiff",
    "SoftplusAutodiff",
    "SoftplusClosedForm",
    "SteinFirstOrder",
    "SteinZeroOrder",
    "estimator_for",
]

Critic = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
Matvec = Callable[[torch.Tensor], torch.Tensor]
#: The curvature form an estimator's call delivers: none, a dense Hessian, or an HVP.
Curvature = Literal["none", "exact", "lanczos"]


@dataclass(frozen=True)
class ActionDerivatives:
    """Action-derivatives of the smoothed critic on one batch (leading dimensions ``...``).

    Attributes:
        gradient: ``(..., d)`` action-gradient, in the full action space.
        finite: ``(...)`` bool, the values the estimate is built from are finite (the critic
            values; for the Stein estimators also the sampled gradients or values).
        hessian: ``(..., k, k)`` the Hessian restricted to the basis, ``U^T H U`` (``H``
            itself without a basis), symmetric up to rounding; ``None`` when not formed.
        hvp: ``v (..., k) -> U^T H U v (..., k)``; ``None`` when not formed.
    """

    gradient: torch.Tensor
    finite: torch.Tensor
    hessian: torch.Tensor | None = None
    hvp: Matvec | None = None


class DerivativeEstimator(ABC):
    """How one estimator obtains the action-derivatives of the smoothed critic.

    Each call of the three methods works on the batch it is given; a Stein estimator draws
    fresh samples for each. Shapes as in the module docstring.

    Attributes:
        mollifier: the smoothing, as :attr:`~gdc_wrappers.core.risk.RiskEstimate.mollifier`
            reports it.
        full_hessian: the estimator forms the full Hessian whatever is asked, so
            ``curvature_method="auto"`` takes its exact ``lambda_min`` at any dimension.
        curvature: what calling the estimator delivers: ``"none"`` (the gradient only),
            ``"exact"`` (a dense Hessian) or ``"lanczos"`` (a Hessian-vector function).
    """

    mollifier: ClassVar[str]
    full_hessian: ClassVar[bool] = False

    def __init__(self, *, curvature: Curvature = "exact") -> None:
        self.curvature = curvature

    def __call__(
        self, obs: torch.Tensor, actions: torch.Tensor, basis: torch.Tensor | None = None
    ) -> ActionDerivatives:
        """The gradient, and the curvature in the form :attr:`curvature` names."""
        if self.curvature == "none":
            return self.gradient(obs, actions)
        if self.curvature == "exact":
            return self.gradient_and_hessian(obs, actions, basis)
        return self.gradient_and_hvp(obs, actions, basis)

    @abstractmethod
    def gradient(self, obs: torch.Tensor, actions: torch.Tensor) -> ActionDerivatives:
        """The gradient alone (``hessian`` and ``hvp`` are ``None``)."""

    @abstractmethod
    def gradient_and_hessian(
        self, obs: torch.Tensor, actions: torch.Tensor, basis: torch.Tensor | None = None
    ) -> ActionDerivatives:
        """The gradient and the dense (restricted) Hessian."""

    @abstractmethod
    def gradient_and_hvp(
        self, obs: torch.Tensor, actions: torch.Tensor, basis: torch.Tensor | None = None
    ) -> ActionDerivatives:
        """The gradient and the (restricted) Hessian-vector function."""


# ----------------------------------------------------------------- critic access
def _critic_values(critic: Critic, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    out = critic(obs, actions)
    if not isinstance(out, torch.Tensor):
        raise TypeError(f"critic must return a torch.Tensor, returned {type(out).__name__}")
    if not out.is_floating_point():
        raise TypeError(
            f"critic must return floating-point values (derivatives need them), returned {out.dtype}"
        )
    rows = tuple(actions.shape[:-1])
    if out.shape == (*rows, 1):
        return out[..., 0]
    if out.shape != rows:
        raise ValueError(
            f"critic(obs, actions) must return shape {rows} or {(*rows, 1)} for a batch of "
            f"{' x '.join(map(str, rows))}, returned {tuple(out.shape)}"
        )
    return out


def _gradient_fn(
    critic: Critic, obs: torch.Tensor
) -> Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]:
    """``a -> (per-row action-gradients, per-row values)`` via the gradient of the batch sum."""

    def total(a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        q = _critic_values(critic, obs, a)
        return q.sum(), q

    return grad(total, has_aux=True)


def _rows_finite(t: torch.Tensor) -> torch.Tensor:
    return torch.isfinite(t.reshape(t.shape[0], -1)).all(dim=1)


def _restrict_matvec(matvec: Matvec, basis: torch.Tensor | None) -> Matvec:
    if basis is None:
        return matvec
    return lambda w: torch.einsum(
        "...dk,...d->...k", basis, matvec(torch.einsum("...dk,...k->...d", basis, w))
    )


def _restrict_dense(hess: torch.Tensor, basis: torch.Tensor | None) -> torch.Tensor:
    if basis is None:
        return hess
    return basis.transpose(-1, -2) @ hess @ basis


def _dense_matvec(hess: torch.Tensor) -> Matvec:
    return lambda v: (hess @ v[..., None])[..., 0]


# ------------------------------------------------------------------- autodiff
class ExactAutodiff(DerivativeEstimator):
    """Exact derivatives of the critic: gradient of the batch sum, HVPs by ``vjp`` of it.

    Any leading batch dimensions (see the module docstring).

    Example:
        >>> A = torch.diag(torch.tensor([-1.0, 2.0]))
        >>> q = lambda s, a: 0.5 * ((a @ A) * a).sum(-1)
        >>> out = ExactAutodiff(q).gradient_and_hessian(torch.zeros(5, 3, 1), torch.ones(5, 3, 2))
        >>> out.gradient.shape, out.hessian.shape, out.hessian[0, 0].tolist()
        (torch.Size([5, 3, 2]), torch.Size([5, 3, 2, 2]), [[-1.0, 0.0], [0.0, 2.0]])
    """

    mollifier = "none"

    def __init__(self, critic: Critic, *, curvature: Curvature = "exact") -> None:
        super().__init__(curvature=curvature)
        self.critic = critic

    def _differentiated(self, obs: torch.Tensor, actions: torch.Tensor) -> Critic:
        """The function whose derivatives are taken on this batch."""
        return self.critic

    def _with_hvp(
        self, obs: torch.Tensor, actions: torch.Tensor
    ) -> tuple[torch.Tensor, Matvec, torch.Tensor]:
        grad_fn = _gradient_fn(self._differentiated(obs, actions), obs)
        # The gradient graph is built once; every HVP re-uses it.
        gradient, hvp_fn, values = vjp(grad_fn, actions, has_aux=True)
        return gradient, lambda v: hvp_fn(v)[0], torch.isfinite(values)

    def gradient(self, obs: torch.Tensor, actions: torch.Tensor) -> ActionDerivatives:
        gradient, values = _gradient_fn(self._differentiated(obs, actions), obs)(actions)
        return ActionDerivatives(gradient, torch.isfinite(values))

    def gradient_and_hessian(
        self, obs: torch.Tensor, actions: torch.Tensor, basis: torch.Tensor | None = None
    ) -> ActionDerivatives:
        gradient, hvp, finite = self._with_hvp(obs, actions)
        *rows, d = actions.shape
        if basis is None:
            columns = torch.eye(d, dtype=actions.dtype, device=actions.device)
        else:
            columns = basis
        tangents = columns.expand(*rows, d, columns.shape[-1]).movedim(-1, 0)
        h_u = vmap(hvp)(tangents).movedim(0, -1)  # (..., d, k): H u_k
        hessian = h_u if basis is None else basis.transpose(-1, -2) @ h_u
        return ActionDerivatives(gradient, finite, hessian=hessian)

    def gradient_and_hvp(
        self, obs: torch.Tensor, actions: torch.Tensor, basis: torch.Tensor | None = None
    ) -> ActionDerivatives:
        gradient, hvp, finite = self._with_hvp(obs, actions)
        return ActionDerivatives(gradient, finite, hvp=_restrict_matvec(hvp, basis))


class SoftplusAutodiff(ExactAutodiff):
    """Exact autodiff derivatives of the critic's softplus surrogate at bandwidth ``sigma``.

    The surrogate is built on each call's batch (its first row fixes the per-unit scales),
    so ``actions`` is ``(B, d)``.
    """

    mollifier = "softplus"

    def __init__(
        self, critic: Critic, sigma: torch.Tensor, *, curvature: Curvature = "exact"
    ) -> None:
        super().__init__(critic, curvature=curvature)
        self.sigma = sigma

    def _differentiated(self, obs: torch.Tensor, actions: torch.Tensor) -> Critic:
        return softplus_surrogate(self.critic, obs, actions, self.sigma)


class SoftplusClosedForm(DerivativeEstimator):
    """The softplus surrogate's gradient and full Hessian in closed form (an MLP chain).

    ``parsed`` is the critic already evaluated and parsed on exactly the batch the
    estimator is called on (:func:`~gdc_wrappers.core.surrogate.parse_chain`); without it
    each call parses its batch. A Hessian-vector function is a product with the dense
    (restricted) Hessian, so an explicit ``curvature_method="lanczos"`` runs Lanczos on it.
    ``actions`` is ``(B, d)``. A stacked ``parsed`` (``S`` members on ``B_m`` rows each, see
    :class:`~gdc_wrappers.core.surrogate.ParsedChain`) serves a batch of ``B = S B_m``
    rows, member ``0``'s rows first.
    """

    mollifier = "softplus"
    full_hessian = True

    def __init__(
        self,
        critic: Critic,
        sigma: torch.Tensor,
        *,
        parsed: ParsedChain | None = None,
        curvature: Curvature = "exact",
    ) -> None:
        super().__init__(curvature=curvature)
        self.critic = critic
        self.sigma = sigma
        self.parsed = parsed

    def _closed_form(
        self, obs: torch.Tensor, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        parsed = self.parsed if self.parsed is not None else parse_chain(self.critic, obs, actions)
        if parsed is None:
            raise TypeError(
                "SoftplusClosedForm needs a critic whose evaluation is a plain MLP chain on "
                "cat([features, actions]); use SoftplusAutodiff for this one"
            )
        closed_form = compiled_chain_from_parsed() if parsed.compiled else chain_from_parsed
        values, gradient, hessian = closed_form(parsed, self.sigma)
        if values.ndim == 2:  # a stacked chain: its rows are its members' rows, in order
            d = gradient.shape[-1]
            values, gradient = values.reshape(-1), gradient.reshape(-1, d)
            hessian = hessian.reshape(-1, d, d)
        return gradient, torch.isfinite(values), hessian

    def gradient(self, obs: torch.Tensor, actions: torch.Tensor) -> ActionDerivatives:
        gradient, finite, _ = self._closed_form(obs, actions)
        return ActionDerivatives(gradient, finite)

    def gradient_and_hessian(
        self, obs: torch.Tensor, actions: torch.Tensor, basis: torch.Tensor | None = None
    ) -> ActionDerivatives:
        gradient, finite, hessian = self._closed_form(obs, actions)
        return ActionDerivatives(gradient, finite, hessian=_restrict_dense(hessian, basis))

    def gradient_and_hvp(
        self, obs: torch.Tensor, actions: torch.Tensor, basis: torch.Tensor | None = None
    ) -> ActionDerivatives:
        gradient, finite, hessian = self._closed_form(obs, actions)
        return ActionDerivatives(
            gradient, finite, hvp=_dense_matvec(_restrict_dense(hessian, basis))
        )


# ---------------------------------------------------------------------- Stein
class _Stein(DerivativeEstimator):
    """The Stein estimators' common part: one draw of antithetic samples per call."""

    def __init__(
        self,
        critic: Critic,
        sigma: torch.Tensor,
        n_samples: int,
        generator: torch.Generator,
        *,
        low: torch.Tensor | None = None,
        high: torch.Tensor | None = None,
        curvature: Curvature = "exact",
    ) -> None:
        super().__init__(curvature=curvature)
        self.critic = critic
        self.sigma = sigma
        self.n_samples = n_samples
        self.generator = generator
        self.low = low
        self.high = high

    def _antithetic(
        self, obs: torch.Tensor, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(u (B, n, d), obs rows (B 2n, ...), action rows (B 2n, d))``."""
        batch, d = actions.shape
        n = self.n_samples
        u = draw_directions(self.generator, batch, n, d, dtype=actions.dtype, device=actions.device)
        rows = antithetic_actions(actions, u, self.sigma, low=self.low, high=self.high)
        return u, obs.repeat_interleave(2 * n, dim=0), rows.reshape(batch * 2 * n, d)

    @abstractmethod
    def _estimate(
        self, obs: torch.Tensor, actions: torch.Tensor
    ) -> tuple[torch.Tensor, SampledHessian, torch.Tensor]:
        """``(gradient, Hessian operator, finite)`` from one draw."""

    def gradient(self, obs: torch.Tensor, actions: torch.Tensor) -> ActionDerivatives:
        gradient, _, finite = self._estimate(obs, actions)
        return ActionDerivatives(gradient, finite)

    def gradient_and_hessian(
        self, obs: torch.Tensor, actions: torch.Tensor, basis: torch.Tensor | None = None
    ) -> ActionDerivatives:
        gradient, hess, finite = self._estimate(obs, actions)
        return ActionDerivatives(gradient, finite, hessian=_restrict_dense(hess.dense(), basis))

    def gradient_and_hvp(
        self, obs: torch.Tensor, actions: torch.Tensor, basis: torch.Tensor | None = None
    ) -> ActionDerivatives:
        gradient, hess, finite = self._estimate(obs, actions)
        return ActionDerivatives(gradient, finite, hvp=_restrict_matvec(hess.matvec, basis))


class SteinFirstOrder(_Stein):
    """Stein estimates from autodiff action-gradients at ``2 n`` antithetic points.

    ``actions`` is ``(B, d)``; each call draws ``(B, n, d)`` directions from ``generator``.
    """

    mollifier = "gaussian"

    def _estimate(
        self, obs: torch.Tensor, actions: torch.Tensor
    ) -> tuple[torch.Tensor, SampledHessian, torch.Tensor]:
        batch, d = actions.shape
        u, obs_rows, rows = self._antithetic(obs, actions)
        grads, values = _gradient_fn(self.critic, obs_rows)(rows)
        grads = grads.reshape(batch, 2 * self.n_samples, d)
        gradient, hess = first_order_stein(grads, u, self.sigma)
        finite = _rows_finite(grads) & _rows_finite(values.reshape(batch, -1))
        return gradient, hess, finite


class SteinZeroOrder(_Stein):
    """Stein estimates from critic values at ``2 n`` antithetic points and at the action.

    ``actions`` is ``(B, d)``; each call draws ``(B, n, d)`` directions from ``generator``.
    """

    mollifier = "gaussian_zero_order"

    def _estimate(
        self, obs: torch.Tensor, actions: torch.Tensor
    ) -> tuple[torch.Tensor, SampledHessian, torch.Tensor]:
        batch = actions.shape[0]
        u, obs_rows, rows = self._antithetic(obs, actions)
        values = _critic_values(self.critic, obs_rows, rows)
        center = _critic_values(self.critic, obs, actions)
        gradient, hess = zero_order_stein(
            values.reshape(batch, 2 * self.n_samples), center, u, self.sigma
        )
        finite = torch.isfinite(center) & _rows_finite(values.reshape(batch, -1))
        return gradient, hess, finite


# ------------------------------------------------------------------- the choice
def _curvature_form(
    config: GDCConfig, need_curvature: bool, subspace_dim: int, full_hessian: bool
) -> Curvature:
    if not need_curvature:
        return "none"
    if config.curvature_method != "auto":
        return config.curvature_method
    return "exact" if full_hessian or subspace_dim <= config.lanczos_steps else "lanczos"


def estimator_for(
    critic: Critic,
    obs: torch.Tensor,
    actions: torch.Tensor,
    config: GDCConfig,
    *,
    need_curvature: bool,
    subspace_dim: int,
    generator: torch.Generator,
    chain: ParsedChain | None = None,
    feature_std: torch.Tensor | float | None = None,
    low: torch.Tensor | None = None,
    high: torch.Tensor | None = None,
) -> DerivativeEstimator:
    """The estimator ``config`` asks for on the batch ``(obs, actions)``, chosen once.

    The rules:

    * ``mollifier="auto"`` is ``"softplus"`` when ``chain`` is given or one evaluation of
      the critic (one probe row) makes a ReLU call, ``"none"`` otherwise;
    * ``"none"``: :class:`ExactAutodiff`; ``"gaussian"``: :class:`SteinFirstOrder`;
      ``"gaussian_zero_order"``: :class:`SteinZeroOrder` (``n_samples`` pairs, ``generator``,
      clipped to ``[low, high]`` when given);
    * ``"softplus"``: :class:`SoftplusClosedForm` when the curvature is needed and the critic
      parses as an MLP chain (``chain``, or a parse of this batch), else
      :class:`SoftplusAutodiff`;
    * the bandwidth is :func:`~gdc_wrappers.core.mollifier.bandwidth` of ``eps``,
      ``eps_scale`` and ``feature_std``;
    * the curvature form is ``"none"`` without ``need_curvature``, else an explicit
      ``curvature_method``, else (``"auto"``) ``"exact"`` when the estimator forms the full
      Hessian or ``subspace_dim <= lanczos_steps``, ``"lanczos"`` otherwise.

    Args:
        critic: ``critic(obs, actions)``, pure and row-independent.
        obs: ``(B, ...)`` observations.
        actions: ``(B, d)`` actions.
        config: the risk settings.
        need_curvature: some sample has a positive curvature weight.
        subspace_dim: the largest dimension of the subspace the curvature is restricted to
            (``d`` without a restriction).
        generator: CPU generator of the Stein samples.
        chain: ``critic`` already evaluated and parsed on exactly this batch.
        feature_std: per-action-dimension std for ``eps_scale="feature_std"``.
        low: lower action bound the Stein samples are clipped to, or ``None``.
        high: upper action bound the Stein samples are clipped to, or ``None``.

    Example:
        >>> net = torch.nn.Sequential(torch.nn.Linear(3, 8), torch.nn.ReLU(), torch.nn.Linear(8, 1))
        >>> q = lambda s, a: net(torch.cat([s, a], 1))
        >>> s, a, g = torch.zeros(4, 1), torch.rand(4, 2), torch.Generator()
        >>> est = estimator_for(q, s, a, GDCConfig(), need_curvature=True, subspace_dim=2, generator=g)
        >>> type(est).__name__, est.mollifier, est.curvature
        ('SoftplusClosedForm', 'softplus', 'exact')
        >>> lanczos = GDCConfig(curvature_method="lanczos")
        >>> estimator_for(q, s, a, lanczos, need_curvature=True, subspace_dim=2, generator=g).curvature
        'lanczos'
        >>> est = estimator_for(q, s, a, GDCConfig(), need_curvature=False, subspace_dim=2, generator=g)
        >>> type(est).__name__, est.curvature
        ('SoftplusAutodiff', 'none')
    """
    mollifier = config.mollifier
    if mollifier == "auto":
        found = chain is not None or relu_sites(critic, obs, actions) > 0
        mollifier = "softplus" if found else "none"
    estimator: DerivativeEstimator
    if mollifier == "none":
        estimator = ExactAutodiff(critic)
    else:
        d = actions.shape[-1]
        sigma = bandwidth(
            config.eps, config.eps_scale, feature_std, d, dtype=actions.dtype, device=actions.device
        )
        if mollifier == "softplus":
            parsed = None
            if need_curvature:
                parsed = chain if chain is not None else parse_chain(critic, obs, actions)
            if parsed is None:
                estimator = SoftplusAutodiff(critic, sigma)
            else:
                estimator = SoftplusClosedForm(critic, sigma, parsed=parsed)
        else:
            stein = SteinFirstOrder if mollifier == "gaussian" else SteinZeroOrder
            estimator = stein(critic, sigma, config.n_samples, generator, low=low, high=high)
    estimator.curvature = _curvature_form(
        config, need_curvature, subspace_dim, estimator.full_hessian
    )
    return estimator
