"""The batched geometric risk metric ``kappa`` of a critic (eq. 2.1).

Functions:
    * :func:`geometric_risk` - ``kappa = g + c * max(0, -(lambda_min(H) - delta))`` for a batch.
    * :func:`min_eigenvalue` - the smallest eigenvalue of a batch of symmetric matrices.

Classes:
    * :class:`RiskEstimate` - ``kappa`` and its parts, per sample, plus fallback bookkeeping.

Here ``g = ||grad_a Q_eps(s, a)||`` (or its square, ``grad_norm="squared"``,
Lemma A.1's form) and ``H = hess_aa Q_eps(s, a)``, optionally restricted to the
horizontal subspace (:mod:`gdc_wrappers.core.horizontal`): ``g = ||U^T grad||`` and
``H = U^T hess U``.

How the derivatives are obtained: one estimator of
:mod:`gdc_wrappers.core.derivatives`, chosen once per call from the config by
:func:`~gdc_wrappers.core.derivatives.estimator_for`, batched, no loop over samples:

* ``mollifier="none"``: exact autodiff derivatives of the critic. This is correct for
  smooth critics (tanh, SiLU, ...). **For a ReLU critic the Hessian is exactly zero
  almost everywhere** (ERRATA.md item 3).
* ``mollifier="softplus"``: the same exact derivatives, of the critic's deterministic
  softplus surrogate (:mod:`gdc_wrappers.core.surrogate`): every ReLU unit becomes
  ``softplus_beta`` with ``beta`` set per unit from the action bandwidth, in closed form
  for an MLP chain. No Monte Carlo: repeated calls on one batch agree exactly.
* ``mollifier="auto"`` (the default): ``"softplus"`` when one evaluation of the critic
  makes a ReLU call, ``"none"`` otherwise, so a ReLU critic never gets a silent zero
  curvature. The choice is made per call (one cheap probe row) and reported in
  :attr:`RiskEstimate.mollifier`.
* ``mollifier="gaussian"`` / ``"gaussian_zero_order"``: Stein estimators of the
  derivatives of ``Q_eps`` from ``n_samples`` antithetic pairs
  (:mod:`gdc_wrappers.core.mollifier`); the same samples define one fixed symmetric
  matrix for the whole Lanczos run. Pass a running ``generator`` so that consecutive
  calls draw fresh directions.

Curvature: ``curvature_method="exact"`` forms the (restricted) ``d x d`` matrix
(``d`` HVPs, batched with ``vmap``) and takes ``torch.linalg.eigvalsh``;
``"lanczos"`` runs :func:`gdc_wrappers.core.lanczos.lanczos_min_eig` for
``lanczos_steps`` steps (its Ritz value is ``>= lambda_min``, so ``m < d``
under-reports negative curvature); ``"auto"`` is exact when the (horizontal)
dimension is at most ``lanczos_steps``, and always with the closed-form softplus
surrogate of an MLP critic (which yields the full Hessian anyway; an explicit
``"lanczos"`` still runs Lanczos on it). ``c == 0`` skips the curvature entirely.

Requirements on the critic: ``critic(obs, actions)`` returns ``(B,)`` or ``(B, 1)``,
is a pure function of its inputs and treats the rows of a batch independently.
A module whose output for one row depends on other rows (batch normalisation in
training mode, for instance) gives wrong per-sample derivatives: put it in
``eval()`` mode first. The critic's parameters are never differentiated and their
``.grad`` is left untouched.

Numerical trouble (a non-finite critic value, gradient, Hessian entry or Lanczos
coefficient for a sample) never raises: that sample gets ``kappa = +inf``
(maximally risky, the cautious side), ``fallback = True``, and is counted in
``n_fallback``; a warning is logged.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import torch

from ..config import GDCConfig
from .derivatives import ActionDerivatives, estimator_for
from .horizontal import find_mlp, horizontal_basis
from .lanczos import lanczos_min_eig
from .surrogate import ParsedChain

__all__ = ["RiskEstimate", "geometric_risk", "min_eigenvalue"]

logger = logging.getLogger(__name__)

Critic = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


@dataclass(frozen=True)
class RiskEstimate:
    """Geometric risk of a batch and its parts (all tensors detached, shape ``(B,)``).

    Attributes:
        kappa: ``g + c * curvature`` (``g`` left out when ``use_gradient=False``);
            ``+inf`` where the sample fell back, never NaN.
        grad_norm: ``||grad_a Q_eps||`` (its square for ``grad_norm="squared"``);
            ``+inf`` where the sample fell back.
        lambda_min: estimate of ``lambda_min(hess_aa Q_eps)`` minus ``delta``; NaN where the
            sample fell back, and NaN everywhere when the curvature was skipped (``c == 0``).
        curvature: ``max(0, -lambda_min)``; zeros when skipped, ``+inf`` where the sample fell back.
        fallback: bool, the sample had non-finite values and is treated as maximally risky.
        n_fallback: number of fallback samples.
        horizontal_dim: ``(B,)`` long, dimension of the horizontal subspace used, or ``None``.
        method: ``"exact"``, ``"lanczos"`` or ``"none"`` (curvature skipped, ``c == 0``).
        mollifier: the smoothing actually used (``"auto"`` resolved: ``"none"``,
            ``"softplus"``, ``"gaussian"`` or ``"gaussian_zero_order"``).
        values: ``(K, B)`` values of the ``K`` critics at the evaluation point, when
            :func:`~gdc_wrappers.core.hook.min_critic_risk` evaluated ``K >= 2`` of them to
            pick each sample's minimum (the values a SAC target needs at ``(s', a')``);
            ``None`` otherwise.
    """

    kappa: torch.Tensor
    grad_norm: torch.Tensor
    lambda_min: torch.Tensor
    curvature: torch.Tensor
    fallback: torch.Tensor
    n_fallback: int
    horizontal_dim: torch.Tensor | None
    method: str
    mollifier: str = "none"
    values: torch.Tensor | None = None


# --------------------------------------------------------------------- validation
def _check_tensor(name: str, value: object) -> torch.Tensor:
    if not isinstance(value, torch.Tensor):
        raise TypeError(f"geometric_risk: {name} must be a torch.Tensor, received {type(value)}")
    return value


def _validate(obs: torch.Tensor, actions: torch.Tensor) -> None:
    _check_tensor("obs", obs)
    _check_tensor("actions", actions)
    if actions.ndim != 2 or actions.shape[0] == 0 or actions.shape[1] == 0:
        raise ValueError(
            f"geometric_risk: actions must have shape (B, action_dim) with B, action_dim >= 1, "
            f"received {tuple(actions.shape)}"
        )
    if not actions.is_floating_point():
        raise ValueError(
            f"geometric_risk: actions must be floating point, received {actions.dtype}"
        )
    if obs.ndim < 1 or obs.shape[0] != actions.shape[0]:
        raise ValueError(
            f"geometric_risk: obs must have shape (B, ...) with B = {actions.shape[0]} rows like "
            f"actions, received {tuple(obs.shape)}"
        )
    if not bool(torch.isfinite(actions).all()):
        raise ValueError("geometric_risk: actions contain NaN or inf")
    if obs.is_floating_point() and not bool(torch.isfinite(obs).all()):
        raise ValueError("geometric_risk: obs contain NaN or inf")


def _curvature_weight(
    c: float | torch.Tensor | None, config: GDCConfig, batch: int, like: torch.Tensor
) -> torch.Tensor:
    value = config.c if c is None else c
    weight = torch.as_tensor(value, dtype=like.dtype, device=like.device)
    if weight.ndim == 0:
        weight = weight.expand(batch)
    elif weight.shape == (batch, 1):
        weight = weight[:, 0]
    elif weight.shape != (batch,):
        raise ValueError(
            f"geometric_risk: c must be a scalar or have shape ({batch},), received "
            f"{tuple(weight.shape)}"
        )
    if not bool(torch.all(torch.isfinite(weight) & (weight >= 0))):
        raise ValueError("geometric_risk: c must be finite and >= 0")
    return weight


def _box(
    config: GDCConfig, low: object, high: object, like: torch.Tensor
) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    if config.out_of_box != "clip" or config.mollifier not in ("gaussian", "gaussian_zero_order"):
        return None, None
    if low is None or high is None:
        raise ValueError(
            "geometric_risk: out_of_box='clip' with a mollifier needs action_low and action_high"
        )
    d = like.shape[1]
    lo = torch.as_tensor(low, dtype=like.dtype, device=like.device).expand(d)
    hi = torch.as_tensor(high, dtype=like.dtype, device=like.device).expand(d)
    if not bool(torch.all(lo < hi)):
        raise ValueError(f"geometric_risk: need action_low < action_high, received {lo}, {hi}")
    return lo, hi


_ZERO_WARNING_GIVEN = False


# ------------------------------------------------------------------ composition
def _horizontal(
    critic: Critic, obs: torch.Tensor, actions: torch.Tensor, config: GDCConfig
) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    """``(basis (B, d, d), dim (B,))`` of the horizontal subspace, or ``(None, None)``."""
    if not config.horizontal:
        return None, None
    mlp = find_mlp(critic, obs, actions)
    hb = horizontal_basis(mlp, obs, actions, config.horizontal_tol)
    return hb.basis, hb.dim


def _min_eig_dense(
    hess: torch.Tensor, dim: torch.Tensor | None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Smallest eigenvalue of a batch of (restricted, zero-padded) matrices; ``(lam, ok)``."""
    hess = 0.5 * (hess + hess.transpose(-1, -2))
    ok = torch.isfinite(hess).flatten(1).all(dim=1)
    hess = torch.where(ok[:, None, None], hess, 0.0)
    if dim is not None:
        d = hess.shape[-1]
        padded = torch.arange(d, device=hess.device)[None, :] >= dim[:, None]
        shift = torch.linalg.matrix_norm(hess) + 1.0  # Frobenius norm >= spectral norm
        hess = hess + torch.diag_embed(padded * shift[:, None])
    lam = min_eigenvalue(hess)
    return torch.where(ok, lam, torch.nan), ok


def min_eigenvalue(sym: torch.Tensor) -> torch.Tensor:
    """Smallest eigenvalue of each symmetric matrix of a ``(B, d, d)`` batch.

    ``d <= 2`` in closed form, ``(a + c) / 2 - hypot((a - c) / 2, b)`` for
    ``[[a, b], [b, c]]`` (no LAPACK call per matrix: the common case of the Optimal Trap's
    2-D actions); larger ``d`` by ``torch.linalg.eigvalsh``. Only the lower triangle is
    read, as ``eigvalsh`` does.

    Example:
        >>> min_eigenvalue(torch.tensor([[[2.0, 1.0], [1.0, 2.0]]]))
        tensor([1.])
    """
    d = sym.shape[-1]
    if d == 1:
        return sym[:, 0, 0]
    if d == 2:
        a, b, c = sym[:, 0, 0], sym[:, 1, 0], sym[:, 1, 1]
        return 0.5 * (a + c) - torch.hypot(0.5 * (a - c), b)
    return torch.linalg.eigvalsh(sym)[:, 0]


def _lambda_min(
    derivs: ActionDerivatives,
    dim: torch.Tensor | None,
    steps: int,
    generator: torch.Generator,
    like: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(lambda_min, ok)`` of the (restricted) Hessian: ``eigvalsh`` of a dense one,
    Lanczos on a Hessian-vector function from a start vector drawn from ``generator``."""
    if derivs.hessian is not None:
        lam, ok = _min_eig_dense(derivs.hessian, dim)
    elif derivs.hvp is not None:
        batch, d = like.shape
        v0 = torch.randn(batch, d, generator=generator, dtype=torch.float64)
        v0 = v0.to(device=like.device, dtype=like.dtype)
        if dim is not None:
            v0 = v0 * (torch.arange(d, device=like.device)[None, :] < dim[:, None])
        result = lanczos_min_eig(derivs.hvp, v0, steps, dim=dim)
        lam, ok = result.ritz_min, ~result.breakdown
    else:  # pragma: no cover - an estimator asked for curvature delivers one of them
        raise RuntimeError("geometric_risk: the estimator delivered no curvature")
    if dim is not None:  # no horizontal direction: the restricted form is 0
        lam = torch.where(dim == 0, torch.zeros_like(lam), lam)
        ok = ok | (dim == 0)
    return lam, ok & torch.isfinite(lam)


def _gradient_norm(
    derivs: ActionDerivatives, basis: torch.Tensor | None, squared: bool
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(gradient, g, ok)``: the (projected) gradient, its norm or squared norm, and which
    samples have finite values and gradient."""
    gradient = derivs.gradient
    if basis is not None:
        gradient = torch.einsum("bdk,bd->bk", basis, gradient)
    ok = derivs.finite & torch.isfinite(gradient).all(dim=1)
    gnorm = gradient.norm(dim=-1)
    return gradient, gnorm.square() if squared else gnorm, ok


def _curvature_term(
    derivs: ActionDerivatives,
    form: str,
    dim: torch.Tensor | None,
    config: GDCConfig,
    generator: torch.Generator,
    like: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(lambda_min - delta, max(0, -(lambda_min - delta)), ok)``; NaN, zeros and all
    ``True`` when the curvature is skipped (``form == "none"``)."""
    batch = like.shape[0]
    if form == "none":
        lam = torch.full((batch,), torch.nan, dtype=like.dtype, device=like.device)
        curvature = torch.zeros(batch, dtype=like.dtype, device=like.device)
        return lam, curvature, torch.ones(batch, dtype=torch.bool, device=like.device)
    lam, ok = _lambda_min(derivs, dim, config.lanczos_steps, generator, like)
    lam = lam - config.delta
    return lam, torch.clamp(-lam, min=0.0), ok


def _with_fallback(
    kappa: torch.Tensor,
    gnorm: torch.Tensor,
    lam: torch.Tensor,
    curvature: torch.Tensor,
    ok: torch.Tensor,
    dim: torch.Tensor | None,
    method: str,
    mollifier: str,
) -> RiskEstimate:
    """The estimate, with ``+inf`` risk (NaN ``lambda_min``) where ``ok`` is false."""
    fallback = ~ok
    n_fallback = int(fallback.sum())
    if n_fallback:
        logger.warning(
            "geometric_risk: %d of %d samples had non-finite critic values or derivatives; "
            "they get kappa=+inf (treated as maximally risky)",
            n_fallback,
            fallback.shape[0],
        )
    inf = torch.tensor(torch.inf, dtype=kappa.dtype, device=kappa.device)
    return RiskEstimate(
        kappa=torch.where(fallback, inf, kappa).detach(),
        grad_norm=torch.where(fallback, inf, gnorm).detach(),
        lambda_min=torch.where(fallback, torch.nan, lam).detach(),
        curvature=torch.where(fallback, inf, curvature).detach(),
        fallback=fallback.detach(),
        n_fallback=n_fallback,
        horizontal_dim=None if dim is None else dim.detach(),
        method=method,
        mollifier=mollifier,
    )


def _warn_if_all_zero(
    gradient: torch.Tensor, curvature: torch.Tensor, ok: torch.Tensor, delta: float | None
) -> None:
    """Warn (once per process) when every healthy sample of a batch has a zero gradient
    and no curvature beyond ``delta`` (``delta=None``: the curvature was skipped)."""
    global _ZERO_WARNING_GIVEN
    batch = gradient.shape[0]
    if _ZERO_WARNING_GIVEN or batch <= 1 or not bool((gradient[ok] == 0).all()):
        return
    if delta is not None and not bool((curvature[ok] <= delta).all()):
        return
    _ZERO_WARNING_GIVEN = True
    warnings.warn(
        f"geometric_risk: the critic's action-gradient and curvature are exactly 0 for all "
        f"{batch} samples, so kappa = 0 everywhere; a critic with no gradient path to the "
        "actions (a .detach(), .item() or numpy round trip inside it) gives this silently",
        RuntimeWarning,
        stacklevel=3,
    )


# ---------------------------------------------------------------------- main
def geometric_risk(
    critic: Critic,
    obs: torch.Tensor,
    actions: torch.Tensor,
    config: GDCConfig,
    *,
    feature_std: torch.Tensor | float | None = None,
    c: float | torch.Tensor | None = None,
    action_low: torch.Tensor | float | None = None,
    action_high: torch.Tensor | float | None = None,
    generator: torch.Generator | None = None,
    chain: ParsedChain | None = None,
) -> RiskEstimate:
    """Geometric risk ``kappa(s, a)`` of ``critic`` for a batch (eq. 2.1, Algorithm 1 line 8).

    Args:
        critic: callable ``critic(obs, actions) -> (B,)`` or ``(B, 1)`` (an ``nn.Module``, or
            e.g. ``lambda s, a: torch.min(q1(s, a), q2(s, a))``), pure and row-independent.
        obs: ``(B, ...)`` observations.
        actions: ``(B, d)`` actions (floating point; sets the output dtype and device).
        config: :class:`~gdc_wrappers.config.GDCConfig`.
        feature_std: per-action-dimension std (scalar or ``(d,)``) used for the bandwidth when
            ``config.eps_scale == "feature_std"`` (required then, unless ``mollifier="none"``:
            :meth:`~gdc_wrappers.config.GDCConfig.check_feature_std`); refused with
            ``"absolute"``, which would not use it.
        c: curvature weight overriding ``config.c`` (scalar, ``(B,)`` or ``(B, 1)``; for a dynamic schedule).
        action_low: lower action bound, used only with ``config.out_of_box == "clip"``.
        action_high: upper action bound, used only with ``config.out_of_box == "clip"``.
        generator: CPU ``torch.Generator`` for the Stein mollifier's samples and the
            Lanczos start vectors. Pass one that lives as long as the training run, so
            that consecutive calls draw fresh directions; without one a fresh generator
            seeded with ``config.seed`` is used (every call then draws the same samples).
            The softplus surrogate with the exact Hessian draws nothing.
        chain: ``critic`` already evaluated and parsed on exactly this batch
            (:func:`~gdc_wrappers.core.surrogate.parse_chain`); the softplus surrogate
            then skips its own evaluation. Ignored by the other mollifiers.

    Returns:
        :class:`RiskEstimate`.

    Raises:
        ValueError: bad shapes, NaN/inf inputs, a critic output that is not ``(B,)``/``(B, 1)``,
            ``eps_scale="feature_std"`` without a ``feature_std``.
        TypeError: ``horizontal=True`` with a critic that is not an introspectable MLP.
        UnsupportedCritic: ``mollifier="softplus"`` (or ``"auto"`` on a ReLU critic) with a
            critic that has no ReLU or uses a piecewise-linear operation it cannot smooth.

    Example:
        >>> A = torch.diag(torch.tensor([-1.0, 2.0]))
        >>> critic = lambda s, a: 0.5 * ((a @ A) * a).sum(-1)
        >>> cfg = GDCConfig(c=1.0, delta=0.0)
        >>> est = geometric_risk(critic, torch.zeros(3, 1), torch.tensor([[1.0, 0.0]] * 3), cfg)
        >>> est.method, est.lambda_min.tolist(), est.kappa.tolist()
        ('exact', [-1.0, -1.0, -1.0], [2.0, 2.0, 2.0])
    """
    _validate(obs, actions)
    if not isinstance(config, GDCConfig):
        raise TypeError(f"geometric_risk: config must be a GDCConfig, received {type(config)}")
    config.check_feature_std(feature_std, "geometric_risk")
    actions = actions.detach()
    obs = obs.detach()
    batch, d = actions.shape
    weight = _curvature_weight(c, config, batch, actions)
    low, high = _box(config, action_low, action_high, actions)
    if generator is None:
        generator = torch.Generator().manual_seed(config.seed)

    # Function transforms ignore the outer no_grad; it keeps the critic's parameters
    # out of any autograd graph (their .grad is never touched).
    with torch.no_grad():
        basis, dim = _horizontal(critic, obs, actions, config)
        estimator = estimator_for(
            critic,
            obs,
            actions,
            config,
            need_curvature=bool((weight > 0).any()),
            subspace_dim=int(dim.max()) if dim is not None else d,
            generator=generator,
            chain=chain,
            feature_std=feature_std,
            low=low,
            high=high,
        )
        derivs = estimator(obs, actions, basis)
        form = estimator.curvature
        gradient, gnorm, ok = _gradient_norm(derivs, basis, config.grad_norm == "squared")
        lam, curvature, lam_ok = _curvature_term(derivs, form, dim, config, generator, actions)
        ok = ok & lam_ok
        if basis is None:  # (with a basis a zero projected gradient is a real answer)
            _warn_if_all_zero(gradient, curvature, ok, None if form == "none" else config.delta)
        kappa = weight * curvature
        if config.use_gradient:
            kappa = kappa + gnorm
        return _with_fallback(kappa, gnorm, lam, curvature, ok, dim, form, estimator.mollifier)
