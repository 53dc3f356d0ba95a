"""Derivatives of the smoothed critic for :func:`~gdc_wrappers.core.risk.geometric_risk`."""

from __future__ import annotations

from collections.abc import Callable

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
from .surrogate import ParsedChain, relu_sites

Critic = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


# ----------------------------------------------------------------- critic access
def _critic_values(critic: Critic, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    out = critic(obs, actions)
    if not isinstance(out, torch.Tensor):
        raise TypeError(f"critic must return a torch.Tensor, returned {type(out).__name__}")
    if not out.is_floating_point():
        raise TypeError(
            f"critic must return floating-point values (derivatives need them), returned {out.dtype}"
        )
    rows = actions.shape[0]
    if out.shape == (rows, 1):
        return out[:, 0]
    if out.shape != (rows,):
        raise ValueError(
            f"critic(obs, actions) must return shape ({rows},) or ({rows}, 1) for a batch of "
            f"{rows}, returned {tuple(out.shape)}"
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


def _restrict_matvec(
    matvec: Callable[[torch.Tensor], torch.Tensor], basis: torch.Tensor | None
) -> Callable[[torch.Tensor], torch.Tensor]:
    if basis is None:
        return matvec
    return lambda w: torch.einsum("bdk,bd->bk", basis, matvec(torch.einsum("bdk,bk->bd", basis, w)))


def _restrict_dense(hess: torch.Tensor, basis: torch.Tensor | None) -> torch.Tensor:
    if basis is None:
        return hess
    return basis.transpose(-1, -2) @ hess @ basis


_Derivatives = tuple[
    torch.Tensor,
    torch.Tensor,
    torch.Tensor | None,
    Callable[[torch.Tensor], torch.Tensor] | None,
]
"""(gradient (B, d), finite (B,), dense restricted Hessian or None, restricted matvec or None)."""


def _autodiff_derivatives(
    critic: Critic,
    obs: torch.Tensor,
    actions: torch.Tensor,
    method: str,
    basis: torch.Tensor | None,
) -> _Derivatives:
    """Exact derivatives: gradient of the batch sum, HVPs by ``vjp`` of the gradient."""
    batch, d = actions.shape
    grad_fn = _gradient_fn(critic, obs)
    dense = matvec = None
    if method == "none":
        gradient, values = grad_fn(actions)
    else:
        # The gradient graph is built once; every HVP below re-uses it.
        gradient, hvp_fn, values = vjp(grad_fn, actions, has_aux=True)
        if method == "exact":
            if basis is None:
                basis_or_eye = torch.eye(d, dtype=actions.dtype, device=actions.device)
            else:
                basis_or_eye = basis
            tangents = basis_or_eye.expand(batch, d, d).permute(2, 0, 1)
            h_cols = vmap(lambda t: hvp_fn(t)[0])(tangents)  # (k, B, d): H u_k
            h_u = h_cols.permute(1, 2, 0)
            dense = h_u if basis is None else basis.transpose(-1, -2) @ h_u
        else:
            matvec = _restrict_matvec(lambda v: hvp_fn(v)[0], basis)
    return gradient, torch.isfinite(values), dense, matvec


def _chain_derivatives(
    chain: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
    basis: torch.Tensor | None,
    method: str,
) -> _Derivatives:
    """The closed-form surrogate derivatives of an MLP chain (value, gradient, Hessian).

    With ``method == "lanczos"`` the (restricted) Hessian is handed to Lanczos as a
    matrix-vector product instead of to ``eigvalsh``, so ``lanczos_steps`` means what it
    says for this estimator too.
    """
    values, gradient, hess = chain
    dense = _restrict_dense(hess, basis)
    if method == "lanczos":
        return gradient, torch.isfinite(values), None, lambda v: (dense @ v[..., None])[..., 0]
    return gradient, torch.isfinite(values), dense, None


def _stein_derivatives(
    critic: Critic,
    obs: torch.Tensor,
    actions: torch.Tensor,
    config: GDCConfig,
    method: str,
    basis: torch.Tensor | None,
    feature_std: torch.Tensor | float | None,
    low: torch.Tensor | None,
    high: torch.Tensor | None,
    generator: torch.Generator,
) -> _Derivatives:
    """Stein estimates of the derivatives of ``Q_eps`` from ``n_samples`` antithetic pairs."""
    batch, d = actions.shape
    n = config.n_samples
    sigma = bandwidth(
        config.eps, config.eps_scale, feature_std, d, dtype=actions.dtype, device=actions.device
    )
    u = draw_directions(generator, batch, n, d, dtype=actions.dtype, device=actions.device)
    rows = antithetic_actions(actions, u, sigma, low=low, high=high).reshape(batch * 2 * n, d)
    obs_rows = obs.repeat_interleave(2 * n, dim=0)
    hess: SampledHessian
    if config.mollifier == "gaussian":
        grads, values = _gradient_fn(critic, obs_rows)(rows)
        grads = grads.reshape(batch, 2 * n, d)
        gradient, hess = first_order_stein(grads, u, sigma)
        ok = _rows_finite(grads)
    else:
        values = _critic_values(critic, obs_rows, rows)
        center = _critic_values(critic, obs, actions)
        gradient, hess = zero_order_stein(values.reshape(batch, 2 * n), center, u, sigma)
        ok = torch.isfinite(center)
    ok = ok & _rows_finite(values.reshape(batch, -1))
    dense = matvec = None
    if method == "exact":
        dense = _restrict_dense(hess.dense(), basis)
    elif method == "lanczos":
        matvec = _restrict_matvec(hess.matvec, basis)
    return gradient, ok, dense, matvec


def _resolve_mollifier(
    config: GDCConfig,
    critic: Critic,
    obs: torch.Tensor,
    actions: torch.Tensor,
    chain: ParsedChain | None = None,
) -> str:
    if config.mollifier != "auto":
        return config.mollifier
    if chain is not None:  # a parsed chain has at least one ReLU unit: no second probe
        return "softplus"
    return "softplus" if relu_sites(critic, obs, actions) > 0 else "none"
