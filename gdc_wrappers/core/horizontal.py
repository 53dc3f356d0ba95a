"""Horizontal action subspace of an MLP critic (near-seam null space).

Functions:
    * :func:`find_mlp` - locate the ``nn.Sequential`` MLP inside a critic and check that
      ``critic(obs, a) == mlp(cat([obs, a], -1))`` on the batch.
    * :func:`seam_gradients` - hidden pre-activations and their action-gradients, batched.
    * :func:`horizontal_basis` - orthonormal basis ``U_a`` of the horizontal subspace per sample.

Classes:
    * :class:`HorizontalBasis` - zero-padded bases ``(B, d, d)`` and their dimensions ``(B,)``.

Definition used here (ERRATA.md, item 5). The source's Definition D.1
calls a direction *activation-stable* if the ReLU mask stays fixed along
``a + t d`` for all small ``|t|``. At any action that is not exactly on a seam,
*every* direction is activation-stable, so the definition restricts nothing
almost everywhere; for a finite step the mask-preserving set is a polytope, not a
subspace. We therefore use a tolerance version that is a subspace:

    ``D_tol(s, a) = { d in R^|A| : grad_a z_k(s, a) . d = 0 for every hidden neuron k
    with |z_k(s, a)| <= tol }``

where ``z_k`` are the pre-activations of all hidden layers (every ``nn.Linear``
that feeds an activation). Moving along ``d`` leaves every near-seam
pre-activation unchanged to first order, so those neurons do not cross their
seam. At ``tol = 0`` this is exactly Definition D.1 at points on a seam.
``U_a`` is built from the eigen-decomposition of ``G^T G`` (``G`` the stacked
near-seam gradients), so it is orthonormal and batched. Note what this does to
the curvature term: a mollified ReLU critic's curvature comes from the seams, and
it lies along the near-seam gradients that ``D_tol`` removes, so the horizontal
restriction removes most of it (the tests measure this on a closed form).

Only ``nn.Sequential`` stacks of ``nn.Linear`` and elementwise activations are
supported, fed with ``cat([obs.flatten(1), actions], -1)``; anything else is a ``TypeError``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import nn

__all__ = ["HorizontalBasis", "find_mlp", "horizontal_basis", "seam_gradients"]

#: Elementwise activations the introspection understands (seam at pre-activation 0).
ELEMENTWISE_ACTIVATIONS: tuple[type[nn.Module], ...] = (
    nn.ReLU,
    nn.LeakyReLU,
    nn.ELU,
    nn.SiLU,
    nn.Tanh,
    nn.Sigmoid,
    nn.Softplus,
    nn.GELU,
    nn.Identity,
)


@dataclass(frozen=True)
class HorizontalBasis:
    """Per-sample orthonormal bases of the horizontal subspace.

    Attributes:
        basis: ``(B, d, d)``; the first ``dim[b]`` columns of ``basis[b]`` are orthonormal and
            span the subspace, the remaining columns are exactly zero.
        dim: ``(B,)`` long, the subspace dimension.
        n_near_seam: ``(B,)`` long, number of hidden neurons within the tolerance of their seam.
    """

    basis: torch.Tensor
    dim: torch.Tensor
    n_near_seam: torch.Tensor


def _is_supported_mlp(module: nn.Module) -> bool:
    if not isinstance(module, nn.Sequential) or len(module) == 0:
        return False
    layers = list(module)
    if not isinstance(layers[0], nn.Linear) or not isinstance(layers[-1], nn.Linear):
        return False
    return all(isinstance(m, (nn.Linear, *ELEMENTWISE_ACTIVATIONS)) for m in layers)


def _mlp_input(obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    return torch.cat([obs.reshape(obs.shape[0], -1).to(actions.dtype), actions], dim=-1)


def find_mlp(
    critic: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    obs: torch.Tensor,
    actions: torch.Tensor,
) -> nn.Sequential:
    """The ``nn.Sequential`` MLP that ``critic`` applies to ``cat([obs, actions], -1)``.

    Candidates are the critic itself and its submodules that are a stack of
    ``nn.Linear`` and elementwise activations, whose first layer takes
    ``obs_features + action_dim`` inputs and whose last layer has one output. A
    candidate is accepted only if it reproduces ``critic(obs, actions)`` on the batch.

    Raises:
        TypeError: the critic is not an ``nn.Module`` or no candidate matches.

    Example:
        >>> mlp = nn.Sequential(nn.Linear(3, 8), nn.ReLU(), nn.Linear(8, 1))
        >>> class Critic(nn.Module):
        ...     def __init__(self):
        ...         super().__init__(); self.net = mlp
        ...     def forward(self, s, a):
        ...         return self.net(torch.cat([s, a], -1))
        >>> find_mlp(Critic(), torch.zeros(2, 1), torch.zeros(2, 2)) is mlp
        True
    """
    if not isinstance(critic, nn.Module):
        raise TypeError(
            "horizontal=True needs a critic that is an nn.Module containing an nn.Sequential "
            f"MLP applied to cat([obs, actions], -1); received {type(critic).__name__}"
        )
    n_in = obs.reshape(obs.shape[0], -1).shape[1] + actions.shape[1]
    with torch.no_grad():
        reference = critic(obs, actions).reshape(-1)
        x = _mlp_input(obs, actions)
        for module in critic.modules():
            if not _is_supported_mlp(module):
                continue
            layers = list(module)
            if layers[0].in_features != n_in or layers[-1].out_features != 1:
                continue
            out = module(x).reshape(-1)
            if out.shape == reference.shape and torch.allclose(
                out, reference, rtol=1e-5, atol=1e-6, equal_nan=True
            ):
                return module
    raise TypeError(
        "horizontal=True: found no nn.Sequential of nn.Linear and elementwise activations in "
        f"{type(critic).__name__} with {n_in} inputs and 1 output that reproduces "
        "critic(obs, actions) from cat([obs, actions], -1)"
    )


def seam_gradients(
    mlp: nn.Sequential, obs: torch.Tensor, actions: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Hidden pre-activations and their action-gradients (forward mode, batched).

    Returns:
        ``(z, jac)`` with ``z`` of shape ``(B, N)`` (all hidden pre-activations, layer by layer)
        and ``jac`` of shape ``(B, N, d)``, ``jac[b, k] = grad_a z_k(s_b, a_b)``.
    """
    d = actions.shape[1]
    x = _mlp_input(obs, actions)
    n_obs = x.shape[1] - d
    # Tangents: (B, d, features); tangent k is the unit vector of action k.
    tangent = x.new_zeros(x.shape[0], d, x.shape[1])
    tangent[:, :, n_obs:] = torch.eye(d, dtype=x.dtype, device=x.device)
    pre: list[torch.Tensor] = []
    jac: list[torch.Tensor] = []
    layers = list(mlp)
    with torch.no_grad():
        for i, layer in enumerate(layers):
            if isinstance(layer, nn.Linear):
                x = layer(x)
                tangent = tangent @ layer.weight.T
                if i + 1 < len(layers):
                    pre.append(x)
                    jac.append(tangent.transpose(1, 2))
            else:
                slope = torch.func.jvp(layer, (x,), (torch.ones_like(x),))[1]
                x = layer(x)
                tangent = tangent * slope[:, None, :]
    if not pre:
        return x.new_zeros(x.shape[0], 0), x.new_zeros(x.shape[0], 0, d)
    return torch.cat(pre, dim=1), torch.cat(jac, dim=1)


def horizontal_basis(
    mlp: nn.Sequential, obs: torch.Tensor, actions: torch.Tensor, tol: float
) -> HorizontalBasis:
    """Orthonormal basis of ``D_tol(s, a)`` (see the module docstring) for every sample.

    Example (one neuron exactly on its seam removes its direction):
        >>> mlp = nn.Sequential(nn.Linear(2, 1), nn.ReLU(), nn.Linear(1, 1))
        >>> with torch.no_grad():
        ...     _ = mlp[0].weight.copy_(torch.tensor([[1.0, 0.0]])); _ = mlp[0].bias.zero_()
        >>> hb = horizontal_basis(mlp, torch.zeros(1, 0), torch.zeros(1, 2), tol=1e-3)
        >>> hb.dim.tolist(), hb.basis[0, :, 0].abs().tolist()
        ([1], [0.0, 1.0])
    """
    z, jac = seam_gradients(mlp, obs, actions)
    d = actions.shape[1]
    near = z.abs() <= tol
    rows = jac * near[..., None]
    gram = torch.einsum("bnd,bne->bde", rows, rows)
    finite = torch.isfinite(gram).flatten(1).all(dim=1)
    gram = torch.where(finite[:, None, None], gram, 0.0)
    evals, evecs = torch.linalg.eigh(gram)
    threshold = 100.0 * d * torch.finfo(gram.dtype).eps * evals[:, -1:].clamp_min(0.0)
    null = evals <= threshold
    null = null & finite[:, None]
    basis = evecs * null[:, None, :]
    return HorizontalBasis(basis=basis, dim=null.sum(dim=1), n_near_seam=near.sum(dim=1))
