"""MLP critics as layer lists: the common ground of the Lemma 3.2 checks.

Contents:

- :class:`Layer`, :func:`mlp_layers`, :func:`layers_to_module`: an
  ``nn.Sequential`` MLP as a list of ``(W, b, activation)`` and back.
- :func:`spectral_norms`: ``||W_l||_2`` per layer, optionally only for the action
  columns of the first layer (``action_slice``).
- Helpers of the Lemma 3.2 modules: :func:`check_layers` (validate a layer list),
  :func:`columns` and :func:`restricted` (the first layer on the ``action_slice`` columns),
  :func:`up` (round a bound upward), :func:`act_consts` (``sup |act^(order)|`` rounded
  upward), :func:`as_critic` (a layer list, ``nn.Sequential`` or callable as
  ``critic(obs, actions)``), :func:`param_dtype` (a critic's parameter dtype),
  :data:`EPS64` and :data:`REDUCED_DENSE_LIMIT`.

The claims live in :mod:`gdc_theory.gradient_lipschitz` (Lemma 3.2, gradient) and
:mod:`gdc_theory.hessian_lipschitz` (Lemma 3.2, Hessian).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import nn

from gdc_theory import symbolic

__all__ = [
    "EPS64",
    "REDUCED_DENSE_LIMIT",
    "Layer",
    "act_consts",
    "as_critic",
    "check_layers",
    "columns",
    "layers_to_module",
    "mlp_layers",
    "param_dtype",
    "restricted",
    "spectral_norms",
    "up",
]

#: Machine epsilon of float64.
EPS64 = float(np.finfo(np.float64).eps)
#: Above this many coefficients in the reduced LMI's dense term, LipSDP's ``"auto"``
#: formulation uses the full LMI.
REDUCED_DENSE_LIMIT = 300_000

_MODULE_NAMES: dict[type[nn.Module], str] = {
    nn.ReLU: "relu",
    nn.Tanh: "tanh",
    nn.Sigmoid: "sigmoid",
    nn.Softplus: "softplus",
    nn.SiLU: "silu",
    nn.Identity: "identity",
}
_NAME_MODULES: dict[str, Callable[[], nn.Module]] = {
    "relu": nn.ReLU,
    "tanh": nn.Tanh,
    "sigmoid": nn.Sigmoid,
    "softplus": nn.Softplus,
    "silu": nn.SiLU,
    "identity": nn.Identity,
}


class Layer(NamedTuple):
    """One affine layer followed by an elementwise activation: ``act(W x + b)``."""

    W: np.ndarray
    b: np.ndarray
    activation: str


# --------------------------------------------------------------------------- layers


def _flatten(module: nn.Module) -> list[nn.Module]:
    if isinstance(module, nn.Sequential):
        out: list[nn.Module] = []
        for child in module:
            out.extend(_flatten(child))
        return out
    return [module]


def mlp_layers(module: nn.Module) -> list[Layer]:
    """Extract ``[(W, b, activation), ...]`` (float64 numpy) from an ``nn.Sequential`` MLP.

    Supported modules: ``nn.Linear``, ``nn.ReLU``, ``nn.Tanh``, ``nn.Sigmoid``,
    ``nn.Softplus`` (``beta=1``), ``nn.SiLU``, ``nn.Identity`` (nested
    ``nn.Sequential`` is flattened). A Linear with no activation after it gets
    ``"identity"``.

    Example:
        >>> net = nn.Sequential(nn.Linear(3, 4), nn.Tanh(), nn.Linear(4, 1))
        >>> [(L.W.shape, L.activation) for L in mlp_layers(net)]
        [((4, 3), 'tanh'), ((1, 4), 'identity')]
    """
    if not isinstance(module, nn.Sequential):
        raise TypeError(
            f"mlp_layers expects an nn.Sequential of Linear layers and activations. "
            f"Received {type(module).__name__}"
        )
    layers: list[Layer] = []
    pending: tuple[np.ndarray, np.ndarray] | None = None
    for child in _flatten(module):
        if isinstance(child, nn.Linear):
            if pending is not None:
                layers.append(Layer(*pending, "identity"))
            w = child.weight.detach().to(torch.float64).cpu().numpy().copy()
            b = (
                child.bias.detach().to(torch.float64).cpu().numpy().copy()
                if child.bias is not None
                else np.zeros(w.shape[0])
            )
            pending = (w, b)
            continue
        name = _MODULE_NAMES.get(type(child))
        if name is None:
            raise TypeError(
                f"unsupported module {type(child).__name__} in the MLP; expected one of "
                f"Linear, {', '.join(t.__name__ for t in _MODULE_NAMES)}"
            )
        if isinstance(child, nn.Softplus) and float(child.beta) != 1.0:
            raise ValueError(f"only nn.Softplus(beta=1) is supported. Received beta={child.beta}")
        if name == "identity":
            continue
        if pending is None:
            raise ValueError(
                f"activation {type(child).__name__} must follow an nn.Linear "
                "(two activations in a row, or an activation first)"
            )
        layers.append(Layer(*pending, name))
        pending = None
    if pending is not None:
        layers.append(Layer(*pending, "identity"))
    if not layers:
        raise ValueError("the nn.Sequential holds no nn.Linear layer")
    return layers


def layers_to_module(layers: Sequence[Layer], dtype: torch.dtype = torch.float64) -> nn.Sequential:
    """Build the ``nn.Sequential`` that computes ``layers`` (inverse of :func:`mlp_layers`).

    Example:
        >>> net = nn.Sequential(nn.Linear(2, 3), nn.ReLU(), nn.Linear(3, 1))
        >>> back = layers_to_module(mlp_layers(net))
        >>> x = torch.randn(5, 2, dtype=torch.float64)
        >>> bool(torch.allclose(back(x), net.double()(x)))
        True
    """
    check_layers(layers)
    mods: list[nn.Module] = []
    for layer in layers:
        lin = nn.Linear(layer.W.shape[1], layer.W.shape[0], dtype=dtype)
        with torch.no_grad():
            lin.weight.copy_(torch.as_tensor(layer.W, dtype=dtype))
            lin.bias.copy_(torch.as_tensor(layer.b, dtype=dtype))
        mods.append(lin)
        if layer.activation != "identity":
            mods.append(_NAME_MODULES[layer.activation]())
    return nn.Sequential(*mods)


def check_layers(layers: Sequence[Layer]) -> None:
    """Raise ``TypeError``/``ValueError`` unless ``layers`` is a non-empty, chained list of
    :class:`Layer` with known activations."""
    if not isinstance(layers, Sequence) or not layers:
        raise TypeError(
            f"layers must be a non-empty list of Layer. Received {type(layers).__name__}"
        )
    for i, layer in enumerate(layers):
        if not isinstance(layer, tuple) or len(layer) != 3:
            raise TypeError(f"layer {i} must be a (W, b, activation) tuple. Received {layer!r}")
        w, b, act = layer
        if np.ndim(w) != 2 or np.shape(b) != (np.shape(w)[0],):
            raise ValueError(
                f"layer {i}: W must be 2-D and b of length W.shape[0]. "
                f"Received W {np.shape(w)}, b {np.shape(b)}"
            )
        if act not in _NAME_MODULES:
            raise ValueError(
                f"layer {i}: activation must be one of {tuple(_NAME_MODULES)}. Received {act!r}"
            )
        if i > 0 and np.shape(w)[1] != np.shape(layers[i - 1][0])[0]:
            raise ValueError(
                f"layer {i} takes {np.shape(w)[1]} inputs but layer {i - 1} has "
                f"{np.shape(layers[i - 1][0])[0]} outputs"
            )


def columns(action_slice: Any, n_in: int) -> np.ndarray:
    """Index array of the input columns selected by ``action_slice`` (all when None)."""
    if action_slice is None:
        return np.arange(n_in)
    if isinstance(action_slice, slice):
        idx = np.arange(n_in)[action_slice]
    else:
        idx = np.asarray(action_slice, dtype=int).reshape(-1)
        if idx.size and (idx.min() < -n_in or idx.max() >= n_in):
            raise ValueError(
                f"action_slice indices must lie in [0, {n_in}). Received {action_slice!r}"
            )
        idx = np.arange(n_in)[idx]
    if idx.size == 0:
        raise ValueError(
            f"action_slice selects no input column of {n_in}. Received {action_slice!r}"
        )
    return idx


def restricted(layers: Sequence[Layer], action_slice: Any) -> list[Layer]:
    """``layers`` as float arrays, the first layer on the ``action_slice`` input columns only."""
    check_layers(layers)
    first = layers[0]
    cols = columns(action_slice, first.W.shape[1])
    out = [Layer(np.asarray(first.W, float)[:, cols], np.asarray(first.b, float), first.activation)]
    out += [Layer(np.asarray(L.W, float), np.asarray(L.b, float), L.activation) for L in layers[1:]]
    return out


def up(x: float) -> float:
    """Round a float upward (so a bound computed from it stays a bound)."""
    return x if x in (0.0, math.inf) else math.nextafter(x, math.inf)


def act_consts(name: str, order: int) -> float:
    """``sup |act^(order)|`` of an activation (exact, from :mod:`gdc_theory.symbolic`), rounded
    upward; ``inf`` where it is unbounded."""
    val = symbolic.activation_derivative_sup(name, order)
    return math.inf if val == symbolic.sp.oo else up(float(val))


# --------------------------------------------------------------------------- norms


def spectral_norms(layers: Sequence[Layer], action_slice: Any = None) -> np.ndarray:
    """``||W_l||_2`` for every layer (the first restricted to the action columns).

    Example:
        >>> L = [Layer(np.array([[3.0, 4.0]]), np.zeros(1), "identity")]
        >>> spectral_norms(L).tolist(), spectral_norms(L, action_slice=[1]).tolist()
        ([5.0], [4.0])
    """
    return np.array([np.linalg.norm(L.W, 2) for L in restricted(layers, action_slice)])


# --------------------------------------------------------------------------- sampling


def as_critic(critic: Any) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """``critic(obs, actions)``: a list of :class:`Layer` or an ``nn.Sequential`` over
    ``concat(obs, actions)``, or any callable taking ``(obs, actions)`` as it is."""
    if isinstance(critic, Sequence) and critic and isinstance(critic[0], tuple):
        critic = layers_to_module(critic)
    if isinstance(critic, nn.Sequential):
        seq = critic
        return lambda s, a: seq(torch.cat([s, a], dim=-1))
    if callable(critic):
        return critic
    raise TypeError(
        f"critic must be an nn.Sequential, a list of Layer or a callable (obs, action). Received {type(critic).__name__}"
    )


def param_dtype(critic: Any) -> torch.dtype:
    """The dtype of a module's first parameter (``float64`` for anything else)."""
    if isinstance(critic, nn.Module):
        for p in critic.parameters():
            return p.dtype
    return torch.float64
