"""Lipschitz constants of MLP critics: sampled lower bounds, certificates, layerwise bounds.

Contents:

- :class:`Layer`, :func:`mlp_layers`, :func:`layers_to_module`: an
  ``nn.Sequential`` MLP as a list of ``(W, b, activation)`` and back.
- :func:`spectral_norms`, :func:`spectral_norm_product`: Lemma 3.2's
  ``prod ||W_l||_2`` (times the activations' slope bounds), optionally only for
  the action columns of the first layer (``action_slice``).
- :func:`sampled_gradient_lipschitz`: a sampled *lower* bound of the
  action-Lipschitz constant (max ``||grad_a Q||`` over samples, improved by a
  few ascent steps).
- :func:`lipsdp_certificate` -> :class:`LipSDPResult`: LipSDP-Neuron
  (Fazlyab et al., 2019) solved with cvxpy, then re-assembled and checked in
  numpy (for a scalar-output critic the LMI is solved in an exactly
  equivalent form with the last hidden layer eliminated by a Schur
  complement); :func:`lipsdp_matrix` builds the full LMI and
  :func:`verify_lipsdp` checks a certificate; :func:`lipsdp_compositional`
  is a cheaper chained bound for large or deep critics.
- :func:`smooth_mlp_bounds`, :func:`gradient_lipschitz_bound`,
  :func:`hessian_lipschitz_bound`: layerwise bounds on ``||H||`` and
  ``Lip(H)`` for smooth activations from ``sup|act'|``, ``sup|act''|``,
  ``sup|act'''|`` (:mod:`gdc_theory.symbolic`).
- :func:`sampled_hessian_norm`, :func:`sampled_hessian_lipschitz`,
  :func:`lemma32_homogeneity_check` -> :class:`HomogeneityWitness`: the
  counterexample to Lemma 3.2's ``O((prod ||W||)^2)`` Hessian-Lipschitz claim.
- :func:`mollified_bounds`, :func:`relu_smoothed_hessian`,
  :func:`relu_smoothed_hessian_derivative`: Gaussian-mollified ReLU critics.

Lemma 3.2 is wrong as printed: it bounds the Hessian's Lipschitz constant by
``O((prod_l ||W_l||)^2)``. Scaling the last layer by ``t`` scales the critic, and
so every derivative and every Lipschitz constant of a derivative, by ``t``,
while the printed bound scales by ``t^2``: whatever constant hides in the
``O``, the bound fails for small ``t``. The layerwise bounds here are of degree
one in the last layer (and of degree ``l + 2`` overall for the ``l``-th
derivative's Lipschitz constant, counting every layer).

A cvxpy answer is not a certificate (ERRATA.md, item 9): the LMI is rebuilt in
numpy with the returned multipliers, its largest eigenvalue must be
``<= -tol`` with ``tol = 16 n eps_64 ||M||_2`` (a bound on the rounding error of
a backward-stable symmetric eigensolver on an ``n x n`` matrix), and when it is
not, ``rho`` is raised (doubling, then bisection) with the multipliers fixed
until it is.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import nn

from gdc_theory import symbolic

__all__ = [
    "HomogeneityWitness",
    "Layer",
    "LipSDPResult",
    "SmoothBounds",
    "gradient_lipschitz_bound",
    "hessian_lipschitz_bound",
    "layers_to_module",
    "lemma32_homogeneity_check",
    "lipsdp_certificate",
    "lipsdp_compositional",
    "lipsdp_matrix",
    "mlp_layers",
    "mollified_bounds",
    "relu_smoothed_hessian",
    "relu_smoothed_hessian_derivative",
    "sampled_gradient_lipschitz",
    "sampled_hessian_lipschitz",
    "sampled_hessian_norm",
    "smooth_mlp_bounds",
    "spectral_norm_product",
    "spectral_norms",
    "verify_lipsdp",
]

_EPS64 = float(np.finfo(np.float64).eps)
# Above this many coefficients in the reduced LMI's dense term, "auto" uses the full LMI.
_REDUCED_DENSE_LIMIT = 300_000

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
    _check_layers(layers)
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


def _check_layers(layers: Sequence[Layer]) -> None:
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


def _columns(action_slice: Any, n_in: int) -> np.ndarray:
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


def _restricted(layers: Sequence[Layer], action_slice: Any) -> list[Layer]:
    _check_layers(layers)
    first = layers[0]
    cols = _columns(action_slice, first.W.shape[1])
    out = [Layer(np.asarray(first.W, float)[:, cols], np.asarray(first.b, float), first.activation)]
    out += [Layer(np.asarray(L.W, float), np.asarray(L.b, float), L.activation) for L in layers[1:]]
    return out


def _up(x: float) -> float:
    """Round a float upward (so a bound computed from it stays a bound)."""
    return x if x in (0.0, math.inf) else math.nextafter(x, math.inf)


def _act_consts(name: str, order: int) -> float:
    val = symbolic.activation_derivative_sup(name, order)
    return math.inf if val == symbolic.sp.oo else _up(float(val))


# --------------------------------------------------------------------------- norms


def spectral_norms(layers: Sequence[Layer], action_slice: Any = None) -> np.ndarray:
    """``||W_l||_2`` for every layer (the first restricted to the action columns).

    Example:
        >>> L = [Layer(np.array([[3.0, 4.0]]), np.zeros(1), "identity")]
        >>> spectral_norms(L).tolist(), spectral_norms(L, action_slice=[1]).tolist()
        ([5.0], [4.0])
    """
    return np.array([np.linalg.norm(L.W, 2) for L in _restricted(layers, action_slice)])


def spectral_norm_product(
    layers: Sequence[Layer], action_slice: Any = None, with_slopes: bool = True
) -> float:
    """Lemma 3.2's ``prod_l ||W_l||_2``, times ``prod_l sup|act_l'|`` when ``with_slopes``.

    With ``with_slopes=True`` (default) it is a valid Lipschitz bound for any
    activation (SiLU's slope reaches 1.0998, sigmoid's only 1/4); the bare
    product (``with_slopes=False``) is a bound only for activations with slopes
    in ``[-1, 1]``.

    Example:
        >>> L = [Layer(np.eye(2) * 2, np.zeros(2), "sigmoid"), Layer(np.ones((1, 2)), np.zeros(1), "identity")]
        >>> round(spectral_norm_product(L), 6), round(spectral_norm_product(L, with_slopes=False), 6)
        (0.707107, 2.828427)
    """
    norms = spectral_norms(layers, action_slice)
    prod = float(np.prod(norms))
    if with_slopes:
        for L in layers:
            lo, hi = symbolic.activation_slope_bounds(L.activation)
            prod *= max(abs(lo), abs(hi))
    return _up(prod)


# --------------------------------------------------------------------------- sampling


def _as_critic(critic: Any) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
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


def _param_dtype(critic: Any) -> torch.dtype:
    if isinstance(critic, nn.Module):
        for p in critic.parameters():
            return p.dtype
    return torch.float64


def sampled_gradient_lipschitz(
    critic: Any,
    obs: Any,
    actions: Any,
    ascent_steps: int = 20,
    step_size: float = 0.1,
    seed: int = 0,
    probes: int = 4,
) -> float:
    """A sampled LOWER bound of ``sup_{s,a} ||grad_a Q(s, a)||`` (the action-Lipschitz constant).

    ``critic`` is an ``nn.Sequential`` on ``concat(obs, action)``, a list of
    :class:`Layer` (same input), or a callable ``critic(obs, action)``.
    Starting from the given samples, each step moves ``(s, a)`` along the
    normalised gradient of ``||grad_a Q||^2`` plus an antithetic zero-order
    estimate of it from ``probes`` random directions (a ReLU critic's gradient
    norm is piecewise constant, so its analytic gradient does not move it) and
    keeps a move only where the norm grew. Every evaluated point is a real
    gradient, so the maximum is a lower bound. NaN gradients are ignored.

    Example:
        >>> net = nn.Sequential(nn.Linear(3, 1, bias=False)).double()
        >>> with torch.no_grad():
        ...     _ = net[0].weight.copy_(torch.tensor([[9.0, 3.0, 4.0]]))
        >>> sampled_gradient_lipschitz(net, torch.zeros(4, 1), torch.randn(4, 2))
        5.0
    """
    if isinstance(probes, bool) or not isinstance(probes, int) or probes < 0:
        raise ValueError(f"probes must be a non-negative int. Received {probes!r}")
    if isinstance(ascent_steps, bool) or not isinstance(ascent_steps, int) or ascent_steps < 0:
        raise ValueError(f"ascent_steps must be a non-negative int. Received {ascent_steps!r}")
    q = _as_critic(critic)
    dtype = _param_dtype(critic)
    s = torch.as_tensor(obs, dtype=dtype).clone()
    a = torch.as_tensor(actions, dtype=dtype).clone()
    if s.ndim != 2 or a.ndim != 2 or s.shape[0] != a.shape[0]:
        raise ValueError(
            f"obs and actions must be 2-D with equal batch sizes. Received {tuple(s.shape)}, {tuple(a.shape)}"
        )
    gen = torch.Generator().manual_seed(seed)

    def grad_norm(s_: torch.Tensor, a_: torch.Tensor, create: bool) -> torch.Tensor:
        a_ = a_.requires_grad_(True)
        out = q(s_, a_).sum()
        (g,) = torch.autograd.grad(out, a_, create_graph=create)
        return g.norm(dim=-1)

    best = torch.nan_to_num(grad_norm(s, a.clone(), False).detach(), nan=0.0)
    ds = s.shape[1]
    scale = float(step_size) * (1.0 + float(torch.cat([s, a], dim=1).abs().mean()))
    for _ in range(ascent_steps):
        s_var = s.clone().requires_grad_(True)
        a_var = a.clone().requires_grad_(True)
        n2 = grad_norm(s_var, a_var, True).pow(2).sum()
        gs, ga = torch.autograd.grad(n2, (s_var, a_var), allow_unused=True)
        gs = torch.zeros_like(s) if gs is None else torch.nan_to_num(gs)
        ga = torch.zeros_like(a) if ga is None else torch.nan_to_num(ga)
        direction = torch.cat([gs, ga], dim=1)
        # Zero-order (antithetic) ascent direction of the norm itself: moves across
        # ReLU regions, where the analytic gradient of the norm is zero.
        x = torch.cat([s, a], dim=1)
        zo = torch.zeros_like(x)
        for _k in range(probes):
            u = torch.randn(x.shape, generator=gen, dtype=dtype)
            xp, xm = x + scale * u, x - scale * u
            np_ = torch.nan_to_num(
                grad_norm(xp[:, :ds], xp[:, ds:].clone(), False).detach(), nan=-1.0
            )
            nm_ = torch.nan_to_num(
                grad_norm(xm[:, :ds], xm[:, ds:].clone(), False).detach(), nan=-1.0
            )
            zo += (np_ - nm_)[:, None] * u
            # Every probe is a real gradient: it counts towards the lower bound.
            for cand, pt in ((np_, xp), (nm_, xm)):
                better = cand > best
                x = torch.where(better[:, None], pt, x)
                best = torch.maximum(best, cand)
        s, a = x[:, :ds], x[:, ds:]
        unit = lambda v: v / v.norm(dim=1, keepdim=True).clamp_min(1e-30)  # noqa: E731
        step = scale * unit(unit(direction) + unit(zo))
        s_new, a_new = s + step[:, :ds], a + step[:, ds:]
        cand = torch.nan_to_num(grad_norm(s_new, a_new.clone(), False).detach(), nan=-1.0)
        better = cand > best
        s = torch.where(better[:, None], s_new, s).detach()
        a = torch.where(better[:, None], a_new, a).detach()
        best = torch.maximum(best, cand)
    return float(best.max())


def _hessians(critic: Any, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    q = _as_critic(critic)

    def f(s1: torch.Tensor, a1: torch.Tensor) -> torch.Tensor:
        return q(s1[None], a1[None]).reshape(())

    hess = torch.func.vmap(torch.func.hessian(f, argnums=1))
    return hess(obs, actions)


def sampled_hessian_norm(critic: Any, obs: Any, actions: Any) -> float:
    """``max_i ||hess_a Q(s_i, a_i)||_2`` over the samples: a lower bound of ``Lip(grad_a Q)``.

    Example:
        >>> f = lambda s, a: (a**2).sum(-1) * 1.5
        >>> sampled_hessian_norm(f, torch.zeros(3, 1), torch.randn(3, 2, dtype=torch.float64))
        3.0
    """
    dtype = _param_dtype(critic)
    s, a = torch.as_tensor(obs, dtype=dtype), torch.as_tensor(actions, dtype=dtype)
    h = _hessians(critic, s, a).detach()
    return float(torch.linalg.matrix_norm(h, ord=2).max())


def sampled_hessian_lipschitz(
    critic: Any, obs: Any, actions: Any, radius: float = 0.05, seed: int = 0
) -> float:
    """``max_i ||H(s_i, a_i) - H(s_i, a_i + d_i)||_2 / ||d_i||`` (random ``d_i`` of norm ``radius``).

    Every pair is an exact difference quotient, so the maximum is a lower bound
    of the Hessian's action-Lipschitz constant (operator norm). The pairs depend
    only on ``seed``, ``actions`` and ``radius``, so scaling the critic scales
    the result exactly.

    Example:
        >>> f = lambda s, a: (a**3).sum(-1)  # H = diag(6 a): Lipschitz constant 6
        >>> a = torch.zeros(8, 1, dtype=torch.float64)
        >>> round(sampled_hessian_lipschitz(f, torch.zeros(8, 1), a), 9)
        6.0
    """
    if not radius > 0:
        raise ValueError(f"radius must be positive. Received {radius!r}")
    dtype = _param_dtype(critic)
    s, a = torch.as_tensor(obs, dtype=dtype), torch.as_tensor(actions, dtype=dtype)
    gen = torch.Generator().manual_seed(seed)
    d = torch.randn(a.shape, generator=gen, dtype=dtype)
    d = radius * d / d.norm(dim=1, keepdim=True).clamp_min(1e-30)
    h0 = _hessians(critic, s, a).detach()
    h1 = _hessians(critic, s, a + d).detach()
    return float((torch.linalg.matrix_norm(h1 - h0, ord=2) / d.norm(dim=1)).max())


# --------------------------------------------------------------------------- LipSDP


@dataclass(frozen=True)
class LipSDPResult:
    """Outcome of :func:`lipsdp_certificate`.

    Attributes:
        bound: ``sqrt(rho)``: a certified Lipschitz bound when ``certified``
            (``inf`` when nothing verified).
        rho: the verified ``rho`` (after any upward bisection).
        solver_rho: ``rho`` as the solver returned it.
        multipliers: per hidden layer, the diagonal multipliers ``t_l >= 0``
            of the original (unnormalised) LMI.
        certified: True only when the numpy-assembled LMI at ``rho`` has
            largest eigenvalue ``<= -tolerance``.
        max_eigenvalue: that largest eigenvalue.
        tolerance: ``16 n eps_64 ||M||_2``.
        status: the cvxpy status string.
        solver: the solver name.
        bisection_steps: how many LMI re-checks the upward search needed.
        solve_seconds, total_seconds: cvxpy time and total time.
        note: what happened, in words.
    """

    bound: float
    rho: float
    solver_rho: float
    multipliers: list[np.ndarray]
    certified: bool
    max_eigenvalue: float
    tolerance: float
    status: str
    solver: str
    bisection_steps: int
    solve_seconds: float
    total_seconds: float
    note: str = ""


def _slopes(layer: Layer) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = symbolic.activation_slope_bounds(layer.activation)
    n = layer.W.shape[0]
    return np.full(n, lo), np.full(n, hi)


def lipsdp_matrix(
    layers: Sequence[Layer], rho: float, multipliers: Sequence[np.ndarray], action_slice: Any = None
) -> np.ndarray:
    """The LipSDP-Neuron matrix ``M(rho, T)``; ``M <= 0`` certifies ``Lip <= sqrt(rho)``.

    Variables ``z = (x_0, x_1, ..., x_{L-1})`` (input, then each hidden
    layer's output); with ``v_l = W_l x_{l-1}`` and slopes in ``[alpha, beta]``
    each neuron satisfies ``(x - alpha v)(beta v - x) >= 0``, i.e.
    ``[v; x]^T [[-2 alpha beta T, (alpha+beta) T], [(alpha+beta) T, -2 T]] [v; x] >= 0``.
    ``M = diag(-rho I, 0, ..., W_L^T W_L) + sum_l (that form written in z)``.
    Only the last layer may be without activation; the network is
    ``W_L act(... act(W_1 x))`` (biases do not matter).

    Example:
        >>> L = [Layer(np.array([[2.0]]), np.zeros(1), "relu"), Layer(np.array([[3.0]]), np.zeros(1), "identity")]
        >>> M = lipsdp_matrix(L, rho=36.0, multipliers=[np.array([9.0])])
        >>> bool(np.linalg.eigvalsh(M).max() <= 1e-12)
        True
    """
    layers = _restricted(layers, action_slice)
    hidden, last = layers[:-1], layers[-1]
    if last.activation != "identity":
        raise ValueError(
            f"the last layer must be linear for LipSDP. Received activation {last.activation!r}"
        )
    if len(multipliers) != len(hidden):
        raise ValueError(
            f"need one multiplier vector per hidden layer ({len(hidden)}). Received {len(multipliers)}"
        )
    sizes = [layers[0].W.shape[1]] + [L.W.shape[0] for L in hidden]
    offs = np.concatenate([[0], np.cumsum(sizes)])
    n = int(offs[-1])
    M = np.zeros((n, n))
    M[: sizes[0], : sizes[0]] -= rho * np.eye(sizes[0])
    for k, (layer, t) in enumerate(zip(hidden, multipliers, strict=True)):
        t = np.asarray(t, dtype=float).reshape(-1)
        if t.shape != (layer.W.shape[0],):
            raise ValueError(
                f"multipliers[{k}] must have length {layer.W.shape[0]}. Received {t.shape}"
            )
        lo, hi = _slopes(layer)
        W = layer.W
        i0, i1 = slice(offs[k], offs[k + 1]), slice(offs[k + 1], offs[k + 2])
        M[i0, i0] += W.T @ ((-2.0 * lo * hi * t)[:, None] * W)
        cross = W.T * ((lo + hi) * t)[None, :]
        M[i0, i1] += cross
        M[i1, i0] += cross.T
        M[i1, i1] -= np.diag(2.0 * t)
    j = slice(offs[-2], offs[-1])
    M[j, j] += last.W.T @ last.W
    return 0.5 * (M + M.T)


def _lmi_check(M: np.ndarray) -> tuple[float, float]:
    eig = np.linalg.eigvalsh(M)
    tol = 16.0 * M.shape[0] * _EPS64 * max(float(np.abs(eig).max()), 1e-300)
    return float(eig.max()), tol


def verify_lipsdp(
    layers: Sequence[Layer], rho: float, multipliers: Sequence[np.ndarray], action_slice: Any = None
) -> tuple[bool, float, float]:
    """Check a LipSDP certificate in numpy: ``(ok, lambda_max(M), tol)``.

    ``ok`` is ``lambda_max(M(rho, T)) <= -tol`` with ``tol = 16 n eps_64 ||M||_2``:
    the eigenvalue test passes only with room for the eigensolver's rounding,
    so a passing check means ``M`` is negative semidefinite, and
    ``sqrt(rho)`` bounds the Lipschitz constant.

    Example:
        >>> L = [Layer(np.array([[2.0]]), np.zeros(1), "relu"), Layer(np.array([[3.0]]), np.zeros(1), "identity")]
        >>> verify_lipsdp(L, 36.5, [np.array([9.0])])[0], verify_lipsdp(L, 35.0, [np.array([9.0])])[0]
        (True, False)
    """
    eig, tol = _lmi_check(lipsdp_matrix(layers, rho, multipliers, action_slice))
    return bool(eig <= -tol), eig, tol


class _LipSDPProblem:
    """The normalised LipSDP as a cvxpy problem with the margin as a parameter (warm restarts).

    ``reduced=True`` (scalar output only) eliminates the last hidden layer's
    block exactly by a Schur complement: with ``w`` the output row and
    ``D = -2T + w w^T`` that block, ``D < 0`` iff ``sum_i w_i^2 / (2 t_i) < 1``,
    and by Sherman-Morrison ``T (2T - w w^T)^{-1} T = T/2 + sigma w w^T`` with
    ``sigma = 1 / (4 (1 - sum_i w_i^2 / (2 t_i)))``. So ``M <= 0`` becomes an
    LMI one hidden layer smaller, ``+ W^T diag(t (beta-alpha)^2/2) W + sigma g g^T``
    on the previous block (``g = W^T ((alpha+beta) w)``), with the convex
    constraint ``sum_i w_i^2/(2 t_i) + 1/(4 sigma) <= 1``. Same optimum, and
    the PSD cone of the paper's ``[., 256, 256, 1]`` critic shrinks from 514 to 258.
    """

    def __init__(self, layers: list[Layer], reduced: bool = False) -> None:
        import cvxpy as cp

        self._cp = cp
        hidden, last = layers[:-1], layers[-1]
        if reduced and last.W.shape[0] != 1:
            raise ValueError("the reduced LipSDP needs a scalar output")
        sizes = [layers[0].W.shape[1]] + [L.W.shape[0] for L in hidden]
        self.rho = cp.Variable(nonneg=True)
        self.ts = [cp.Variable(L.W.shape[0], nonneg=True) for L in hidden]
        self.margin = cp.Parameter(nonneg=True)
        constraints: list[Any] = []
        keep = len(sizes) - 1 if reduced else len(sizes)
        blocks: list[list[Any]] = [[None] * keep for _ in range(keep)]
        diag_terms: list[Any] = [None] * keep
        diag_terms[0] = -self.rho * np.eye(sizes[0])
        for k, (layer, t) in enumerate(zip(hidden, self.ts, strict=True)):
            lo, hi = _slopes(layer)
            W = layer.W
            if reduced and k == len(hidden) - 1:
                w = last.W[0]
                coef = 0.5 * (hi - lo) ** 2
                g = W.T @ ((lo + hi) * w)
                sigma = cp.Variable(nonneg=True)
                term = sigma * np.outer(g, g)
                if np.any(coef != 0):
                    term = term + W.T @ cp.diag(cp.multiply(coef, t)) @ W
                diag_terms[k] = diag_terms[k] + term
                constraints.append(
                    cp.sum(cp.multiply(0.5 * w**2, cp.inv_pos(t))) + 0.25 * cp.inv_pos(sigma)
                    <= 1 - self.margin
                )
                constraints.append(t >= self.margin)
                continue
            ab = -2.0 * lo * hi
            if np.any(ab != 0):
                diag_terms[k] = diag_terms[k] + W.T @ cp.diag(cp.multiply(ab, t)) @ W
            blocks[k][k + 1] = W.T @ cp.diag(cp.multiply(lo + hi, t))
            diag_terms[k + 1] = -2 * cp.diag(t)
        if not reduced:
            diag_terms[-1] = diag_terms[-1] + last.W.T @ last.W
        n = sum(sizes[:keep])
        for i in range(keep):
            blocks[i][i] = diag_terms[i]
            for j in range(keep):
                if blocks[i][j] is None:
                    adjacent = j == i - 1
                    blocks[i][j] = blocks[j][i].T if adjacent else np.zeros((sizes[i], sizes[j]))
        M = cp.bmat(blocks)
        M = 0.5 * (M + M.T)
        constraints.append(M + self.margin * np.eye(n) << 0)
        self.problem = cp.Problem(cp.Minimize(self.rho), constraints)
        self._hidden = hidden

    def solve(
        self, margin: float, solver: str, options: dict[str, Any], warm: bool
    ) -> tuple[float, list[np.ndarray], str, float]:
        """Solve with ``M <= -margin I``; returns (rho, multipliers, status, seconds)."""
        self.margin.value = margin
        start = time.perf_counter()
        empty = [np.zeros(L.W.shape[0]) for L in self._hidden]
        try:
            self.problem.solve(solver=solver, warm_start=warm, **options)
        except self._cp.error.SolverError as exc:
            return math.nan, empty, f"solver_error: {exc}", time.perf_counter() - start
        seconds = time.perf_counter() - start
        if self.rho.value is None:
            return math.nan, empty, str(self.problem.status), seconds
        mult = [np.maximum(np.asarray(t.value, dtype=float).reshape(-1), 0.0) for t in self.ts]
        return float(self.rho.value), mult, str(self.problem.status), seconds


def lipsdp_certificate(
    layers: Sequence[Layer],
    action_slice: Any = None,
    solver: str = "SCS",
    margin: float = 1e-4,
    max_bisection: int = 80,
    solver_options: dict[str, Any] | None = None,
    retries: int = 2,
    formulation: str = "auto",
) -> LipSDPResult:
    """LipSDP-Neuron certificate of the (action-)Lipschitz constant, re-verified in numpy.

    Steps: (1) normalise every ``W_l`` to unit spectral norm (the SDP's value
    is invariant under ``W_l -> W_l / s``, ``W_{l+1} -> s W_{l+1}`` and scales
    with the last layer, so this only improves conditioning); (2) solve
    ``min rho s.t. M(rho, T) <= -margin I, T >= 0`` with cvxpy (``"SCS"`` or
    ``"CLARABEL"``); (3) map ``rho`` and ``T`` back to the original weights and
    assemble ``M`` in numpy (:func:`lipsdp_matrix`); (4) accept only if
    ``lambda_max(M) <= -tol`` (``tol = 16 n eps_64 ||M||_2``), otherwise raise
    ``rho`` with ``T`` fixed (doubling the step, then bisecting) until the
    check passes. ``M(rho)`` is non-increasing in ``rho``, so this terminates
    unless the hidden block itself is not negative definite, in which case the
    result is ``certified=False`` with ``bound=inf``.

    ``formulation="reduced"`` solves the exactly equivalent LMI with the last
    hidden layer eliminated (Schur complement, see ``_LipSDPProblem``; scalar
    output only), ``"full"`` the textbook LMI, and ``"auto"`` the reduced one
    while its dense ``W^T diag(t) W`` term has at most 3e5 coefficients
    (``n_{L-2}^2 n_{L-1}``: widths up to ~64 for two hidden layers; measured:
    at 128 it is no faster than the full LMI, at 256 much slower). The numpy
    check is always on the full LMI. If the check fails at the solver's
    multipliers (hidden block not negative definite), the solve is repeated
    warm-started with the margin times 10; if it passes only after raising
    ``rho`` by more than 1%, with the SCS tolerance divided by 10; at most
    ``retries`` times, and the smallest verified ``rho`` is kept. The default
    margin ``1e-4`` (relative to the normalised problem) costs about 0.1% of
    the bound and avoids most retries: with ``1e-5`` SCS's default accuracy
    left the hidden block slightly indefinite at width 128.
    Slope intervals come from
    :func:`gdc_theory.symbolic.activation_slope_bounds` (ReLU, tanh, softplus
    ``[0, 1]``, sigmoid ``[0, 1/4]``, SiLU ``[-0.0998, 1.0998]``).

    Example:
        >>> L = [Layer(np.array([[3.0, 4.0]]), np.zeros(1), "identity")]
        >>> r = lipsdp_certificate(L)  # a linear map: the bound is ||W|| = 5
        >>> r.certified, round(r.bound, 4)
        (True, 5.0)
    """
    t_start = time.perf_counter()
    layers = _restricted(layers, action_slice)
    if layers[-1].activation != "identity":
        raise ValueError(
            f"the last layer must be linear for LipSDP. Received activation {layers[-1].activation!r}"
        )
    if layers[-1].W.shape[0] < 1:
        raise ValueError("the last layer has no output")
    if not margin >= 0:
        raise ValueError(f"margin must be >= 0. Received {margin!r}")
    hidden = layers[:-1]
    norms = [float(np.linalg.norm(L.W, 2)) for L in layers]
    if min(norms) == 0.0:
        zero_mult = [np.zeros(L.W.shape[0]) for L in hidden]
        return LipSDPResult(
            bound=0.0,
            rho=0.0,
            solver_rho=0.0,
            multipliers=zero_mult,
            certified=True,
            max_eigenvalue=0.0,
            tolerance=0.0,
            status="trivial",
            solver="none",
            bisection_steps=0,
            solve_seconds=0.0,
            total_seconds=time.perf_counter() - t_start,
            note="a zero weight matrix: the network is constant",
        )
    if not hidden:
        # A linear map: ||W||_2 exactly, checked like any other certificate.
        return _verify_and_raise(
            layers, norms[0] ** 2, [], "closed_form", "none", 0.0, t_start, max_bisection
        )
    normed = [Layer(L.W / s, L.b, L.activation) for L, s in zip(layers, norms, strict=True)]
    # The normalised network's Lipschitz constant is at most prod max|slope|: scale the margin by it.
    scale = (
        float(
            np.prod(
                [
                    max(abs(v) for v in symbolic.activation_slope_bounds(L.activation))
                    for L in hidden
                ]
            )
        )
        ** 2
    )
    c = np.cumprod(norms)
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise ValueError(f"retries must be a non-negative int. Received {retries!r}")
    solve_total = 0.0
    attempt = 0
    if formulation not in ("auto", "full", "reduced"):
        raise ValueError(
            f"formulation must be 'auto', 'full' or 'reduced'. Received {formulation!r}"
        )
    scalar = layers[-1].W.shape[0] == 1
    sizes_in = [layers[0].W.shape[1]] + [L.W.shape[0] for L in hidden]
    if formulation == "reduced" and not scalar:
        raise ValueError("formulation='reduced' needs a scalar output (a critic)")
    if formulation == "auto":
        # The reduced LMI adds a dense W^T diag(t) W term (n_{L-2}^2 n_{L-1} coefficients)
        # when the slope interval has width: cheaper only while that stays small.
        dense = sizes_in[-2] ** 2 * sizes_in[-1]
        use_reduced = scalar and dense <= _REDUCED_DENSE_LIMIT
    else:
        use_reduced = formulation == "reduced"
    problem = _LipSDPProblem(normed, reduced=use_reduced)
    options = dict(solver_options or {})
    best: LipSDPResult | None = None
    m = margin * scale
    while True:
        rho_n, mult_n, status, solve_s = problem.solve(m, solver, options, warm=attempt > 0)
        solve_total += solve_s
        rho0 = float(c[-1] ** 2 * rho_n)
        mult = [c[-1] ** 2 * t / c[i] ** 2 for i, t in enumerate(mult_n)]
        result = _verify_and_raise(
            layers, rho0, mult, status, solver, solve_total, t_start, max_bisection
        )
        if result.certified and (best is None or result.rho < best.rho):
            best = result
        # Good enough: verified at (almost) the solver's own rho.
        if (best is not None and best.rho <= best.solver_rho * (1 + 1e-2)) or attempt >= retries:
            out = best if best is not None else result
            if attempt:
                out = replace(
                    out,
                    solve_seconds=solve_total,
                    total_seconds=time.perf_counter() - t_start,
                    note=out.note + f"; best of {attempt + 1} solves (margin up to {m:.1e})",
                )
            return out
        # Retry warm-started: a larger margin if nothing verified (the hidden block was
        # not negative definite), a tighter SCS tolerance if rho had to be raised a lot.
        attempt += 1
        if not result.certified:
            m *= 10.0
        elif solver.upper() == "SCS":
            tight = 0.1 * min(options.get("eps_abs", 1e-5), options.get("eps_rel", 1e-5))
            options = {**options, "eps_abs": tight, "eps_rel": tight}


def _verify_and_raise(
    layers: list[Layer],
    rho0: float,
    mult: list[np.ndarray],
    status: str,
    used: str,
    solve_s: float,
    t_start: float,
    max_bisection: int,
) -> LipSDPResult:
    """Check ``M(rho0, T)`` in numpy; raise ``rho`` with ``T`` fixed until it verifies."""

    def result(
        rho: float, certified: bool, eig: float, tol: float, steps: int, note: str
    ) -> LipSDPResult:
        return LipSDPResult(
            bound=math.sqrt(rho) if certified else math.inf,
            rho=rho if certified else math.inf,
            solver_rho=rho0,
            multipliers=mult,
            certified=certified,
            max_eigenvalue=eig,
            tolerance=tol,
            status=status,
            solver=used,
            bisection_steps=steps,
            solve_seconds=solve_s,
            total_seconds=time.perf_counter() - t_start,
            note=note,
        )

    if not math.isfinite(rho0):
        return result(
            math.inf, False, math.nan, math.nan, 0, f"the solver returned no rho ({status})"
        )
    n0 = layers[0].W.shape[1]
    M0 = lipsdp_matrix(layers, rho0, mult)
    eig, tol = _lmi_check(M0)
    steps = 1
    if eig <= -tol:
        return result(rho0, True, eig, tol, steps, "verified at the solver's rho")
    hid_eig, hid_tol = _lmi_check(M0[n0:, n0:]) if M0.shape[0] > n0 else (-math.inf, 0.0)
    if hid_eig > -hid_tol:
        return result(
            math.inf,
            False,
            eig,
            tol,
            steps,
            "the hidden block of the LMI is not negative definite with these "
            "multipliers: no rho verifies",
        )
    E = np.zeros_like(M0)
    E[:n0, :n0] = np.eye(n0)
    lo_rho, step = rho0, max(abs(rho0), 1e-12) * 1e-9
    hi_rho = None
    while steps < max_bisection:
        cand = rho0 + step
        e, t_ = _lmi_check(M0 - step * E)
        steps += 1
        if e <= -t_:
            hi_rho, eig, tol = cand, e, t_
            break
        lo_rho, step = cand, step * 2.0
    if hi_rho is None:
        return result(
            math.inf,
            False,
            eig,
            tol,
            steps,
            "raising rho did not verify within max_bisection checks",
        )
    while steps < max_bisection and (hi_rho - lo_rho) > 1e-10 * hi_rho:
        mid = 0.5 * (lo_rho + hi_rho)
        e, t_ = _lmi_check(M0 - (mid - rho0) * E)
        steps += 1
        if e <= -t_:
            hi_rho, eig, tol = mid, e, t_
        else:
            lo_rho = mid
    # The certificate is the LMI assembled afresh at the final rho, not the shifted copy.
    ok, eig, tol = verify_lipsdp(layers, hi_rho, mult)
    while not ok and steps < max_bisection:
        hi_rho *= 1.0 + 1e-9
        ok, eig, tol = verify_lipsdp(layers, hi_rho, mult)
        steps += 1
    if not ok:
        return result(math.inf, False, eig, tol, steps, "the re-assembled LMI did not verify")
    return result(
        hi_rho,
        True,
        eig,
        tol,
        steps,
        f"solver's rho failed the numpy check ({status}); raised "
        f"by a factor {hi_rho / rho0:.3g} until it verified",
    )


def _diag_block_bound(W: np.ndarray, layer_before: Layer) -> float:
    """Lipschitz bound of ``v -> W act(v)`` (slopes of ``layer_before``'s activation)."""
    lo, hi = _slopes(layer_before)
    amax = np.maximum(np.abs(lo), np.abs(hi))
    if W.shape[0] == 1:
        # sup over slopes of ||w diag(d)||_2 for a single output row: exact.
        return _up(float(np.sqrt(np.sum((W[0] * amax) ** 2))))
    return _up(float(np.linalg.norm(W, 2) * amax.max()))


def lipsdp_compositional(
    layers: Sequence[Layer], action_slice: Any = None, solver: str = "SCS", **kwargs: Any
) -> tuple[float, list[float], list[LipSDPResult]]:
    """A chained bound: LipSDP on the first block, closed forms after it.

    Blocks, split at pre-activations: ``x -> W_2 act_1(W_1 x)`` (one-hidden-layer
    LipSDP, matrix size ``n_0 + n_1``), then ``v_l -> W_{l+1} act_l(v_l)`` for
    each later hidden layer, bounded by ``sqrt(sum_i w_i^2 max slope^2)`` when
    ``W_{l+1}`` has one row (exact for that block) and by
    ``||W_{l+1}|| max|slope|`` otherwise. The product of the block bounds bounds
    the whole network (each block is certified on its own). Returns
    ``(bound, block_bounds, lipsdp_results)``; ``bound = inf`` if a block's
    certificate failed.

    Example:
        >>> rng = np.random.default_rng(0)
        >>> L = [Layer(rng.normal(size=(4, 2)), np.zeros(4), "relu"),
        ...      Layer(rng.normal(size=(4, 4)), np.zeros(4), "relu"),
        ...      Layer(rng.normal(size=(1, 4)), np.zeros(1), "identity")]
        >>> bound, blocks, _ = lipsdp_compositional(L)
        >>> len(blocks), bound >= lipsdp_certificate(L).bound
        (2, True)
    """
    layers = _restricted(layers, action_slice)
    if len(layers) <= 2:
        res = lipsdp_certificate(layers, solver=solver, **kwargs)
        return res.bound, [res.bound], [res]
    first = lipsdp_certificate(
        [layers[0], Layer(layers[1].W, layers[1].b, "identity")], solver=solver, **kwargs
    )
    bounds = [first.bound]
    for k in range(1, len(layers) - 1):
        bounds.append(_diag_block_bound(layers[k + 1].W, layers[k]))
    total = math.inf if not first.certified else _up(float(np.prod(bounds)))
    return total, bounds, [first]


# --------------------------------------------------------------------------- smooth bounds


@dataclass(frozen=True)
class SmoothBounds:
    """Layerwise bounds on the derivatives of a smooth MLP in its (action) input.

    Attributes:
        lipschitz: bound on ``sup ||grad f||`` (``prod a1_l ||W_l||``).
        gradient_lipschitz: bound on ``sup ||hess f||_2`` = ``Lip(grad f)``.
        hessian_lipschitz: bound on ``Lip(hess f)`` (operator norm).
        per_layer: the running ``(B1, B2, B3)`` after each layer.
        note: how they were obtained.
    """

    lipschitz: float
    gradient_lipschitz: float
    hessian_lipschitz: float
    per_layer: list[tuple[float, float, float]] = field(default_factory=list)
    note: str = ""


def _mul(*xs: float) -> float:
    """Product where ``0 * inf = 0`` (an absent term stays absent)."""
    if any(x == 0.0 for x in xs):
        return 0.0
    return float(np.prod(xs))


def smooth_mlp_bounds(layers: Sequence[Layer], action_slice: Any = None) -> SmoothBounds:
    """Bounds on ``||D f||``, ``||D^2 f||`` and ``||D^3 f||`` by the chain rule, layer by layer.

    For ``h = act(z)``, ``z = W h_prev + b`` with ``a_k = sup|act^(k)|``,
    ``w = ||W||_2`` and ``r`` the largest row norm of ``W`` (so
    ``||W x||_inf <= r ||x||``, used for the elementwise products):

    - ``B1 <- a1 w B1``
    - ``B2 <- a2 r w B1^2 + a1 w B2``
    - ``B3 <- a3 r^2 w B1^3 + 3 a2 r w B1 B2 + a1 w B3``

    starting from ``(1, 0, 0)`` at the (action) input. Every bound is of degree
    one in the last layer's weights (Lemma 3.2's ``(prod ||W||)^2`` is not).
    A ReLU layer makes ``B2``, ``B3`` infinite (its second derivative is a
    Dirac mass): mollify instead (:func:`mollified_bounds`).

    Example:
        >>> L = [Layer(np.array([[2.0]]), np.zeros(1), "tanh"), Layer(np.array([[3.0]]), np.zeros(1), "identity")]
        >>> b = smooth_mlp_bounds(L)  # f = 3 tanh(2x): f'' peaks at 12 * 4/(3 sqrt 3)
        >>> round(b.lipschitz, 6), round(b.gradient_lipschitz, 6), round(b.hessian_lipschitz, 6)
        (6.0, 9.237604, 48.0)
    """
    layers = _restricted(layers, action_slice)
    b1, b2, b3 = 1.0, 0.0, 0.0
    per: list[tuple[float, float, float]] = []
    for L in layers:
        a1, a2, a3 = (_act_consts(L.activation, k) for k in (1, 2, 3))
        w = _up(float(np.linalg.norm(L.W, 2)))
        r = _up(float(np.linalg.norm(L.W, axis=1).max()))
        n1 = _mul(a1, w, b1)
        n2 = _mul(a2, r, w, b1, b1) + _mul(a1, w, b2)
        n3 = _mul(a3, r, r, w, b1, b1, b1) + 3.0 * _mul(a2, r, w, b1, b2) + _mul(a1, w, b3)
        b1, b2, b3 = _up(n1), _up(n2), _up(n3)
        per.append((b1, b2, b3))
    return SmoothBounds(b1, b2, b3, per, "chain rule with sup|act^(k)| from gdc_theory.symbolic")


def gradient_lipschitz_bound(layers: Sequence[Layer], action_slice: Any = None) -> float:
    """Bound on ``sup ||hess_a f||_2`` (the Lipschitz constant of ``grad_a f``); see :func:`smooth_mlp_bounds`.

    Example:
        >>> L = [Layer(np.array([[1.0]]), np.zeros(1), "sigmoid"), Layer(np.array([[1.0]]), np.zeros(1), "identity")]
        >>> round(gradient_lipschitz_bound(L), 6)  # sup|sigmoid''| = sqrt(3)/18
        0.096225
    """
    return smooth_mlp_bounds(layers, action_slice).gradient_lipschitz


def hessian_lipschitz_bound(layers: Sequence[Layer], action_slice: Any = None) -> float:
    """Bound on ``Lip(hess_a f)`` in operator norm; see :func:`smooth_mlp_bounds`.

    Example:
        >>> L = [Layer(np.array([[1.0]]), np.zeros(1), "tanh"), Layer(np.array([[1.0]]), np.zeros(1), "identity")]
        >>> round(hessian_lipschitz_bound(L), 9)  # sup|tanh'''| = 2
        2.0
    """
    return smooth_mlp_bounds(layers, action_slice).hessian_lipschitz


# --------------------------------------------------------------------------- Lemma 3.2


@dataclass(frozen=True)
class HomogeneityWitness:
    """What :func:`lemma32_homogeneity_check` found.

    Attributes:
        t: the last-layer scale tested.
        sampled: sampled Hessian-Lipschitz constants ``(at 1, at t)``.
        sampled_ratio: ``sampled[1] / sampled[0]`` (equals ``t``).
        layerwise_ratio: ratio of :func:`hessian_lipschitz_bound` (equals ``t``).
        printed_ratio: ratio of ``(prod ||W_l||)^2`` (equals ``t^2``).
        printed_constant: the smallest ``C'`` with
            ``sampled(1) <= C' (prod ||W||)^2`` (calibrated at scale 1).
        printed_bound_at_t: ``C' (prod ||W(t)||)^2``.
        violated: ``printed_bound_at_t < sampled[1]``: the printed form,
            calibrated to hold at scale 1, fails at scale ``t`` (``t < 1``).
        homogeneity_refuted: the sampled ratio matches ``t`` and not ``t^2``.
    """

    t: float
    sampled: tuple[float, float]
    sampled_ratio: float
    layerwise_ratio: float
    printed_ratio: float
    printed_constant: float
    printed_bound_at_t: float
    violated: bool
    homogeneity_refuted: bool

    def refuting_scale(self, constant: float) -> float:
        """A last-layer scale below which ``constant (prod ||W||)^2`` is not a bound.

        With ``P`` the product at scale 1 and ``S`` the sampled constant, the
        true constant at scale ``s`` is at least ``s S`` while the printed bound
        is ``constant s^2 P^2``: it fails for ``s < S / (constant P^2)``.
        """
        if not constant > 0:
            raise ValueError(f"constant must be positive. Received {constant!r}")
        p2 = self.sampled[0] / self.printed_constant
        return self.sampled[0] / (constant * p2)


def _scale_last(layers: Sequence[Layer], t: float) -> list[Layer]:
    out = list(layers)
    last = out[-1]
    out[-1] = Layer(last.W * t, last.b * t, last.activation)
    return out


def lemma32_homogeneity_check(
    layers: Sequence[Layer],
    obs: Any,
    actions: Any,
    t: float = 0.1,
    action_slice: Any = None,
    radius: float = 0.05,
    seed: int = 0,
    rtol: float = 1e-6,
) -> HomogeneityWitness:
    """Refute Lemma 3.2's ``L_H <= O((prod ||W||)^2)`` with a computed witness.

    The critic is ``layers`` on ``concat(obs, action)``; the last layer is
    scaled by ``t``. The sampled Hessian-Lipschitz constants (same sample
    pairs) scale by ``t``, the layerwise bound by ``t``, the printed form by
    ``t^2``. Calibrating the printed constant so that it holds at scale 1
    (``C' = sampled(1) / P^2``), it is violated at any ``t < 1``.

    Example:
        >>> rng = np.random.default_rng(0)
        >>> L = [Layer(rng.normal(size=(8, 3)), rng.normal(size=8), "tanh"),
        ...      Layer(rng.normal(size=(1, 8)), np.zeros(1), "identity")]
        >>> w = lemma32_homogeneity_check(L, torch.zeros(16, 1), torch.randn(16, 2), t=0.1, action_slice=slice(1, 3))
        >>> round(w.sampled_ratio, 9), round(w.printed_ratio, 9), w.violated, w.homogeneity_refuted
        (0.1, 0.01, True, True)
    """
    if not (isinstance(t, (int, float)) and 0 < t and math.isfinite(t)):
        raise ValueError(f"t must be a positive finite scale. Received {t!r}")
    _check_layers(layers)
    if any(L.activation == "relu" for L in layers):
        raise ValueError(
            "lemma32_homogeneity_check needs smooth activations (a ReLU critic's Hessian is 0 a.e.)"
        )
    scaled = _scale_last(layers, float(t))
    s1 = sampled_hessian_lipschitz(list(layers), obs, actions, radius=radius, seed=seed)
    st = sampled_hessian_lipschitz(scaled, obs, actions, radius=radius, seed=seed)
    h1 = hessian_lipschitz_bound(layers, action_slice)
    ht = hessian_lipschitz_bound(scaled, action_slice)
    p1 = float(np.prod(spectral_norms(layers, action_slice))) ** 2
    pt = float(np.prod(spectral_norms(scaled, action_slice))) ** 2
    sampled_ratio = st / s1 if s1 > 0 else math.nan
    c_print = s1 / p1
    printed_t = c_print * pt
    refuted = bool(
        abs(sampled_ratio - t) <= rtol * max(1.0, t)
        and abs(sampled_ratio - t * t) > rtol * max(1.0, t)
    )
    return HomogeneityWitness(
        float(t),
        (s1, st),
        sampled_ratio,
        ht / h1,
        pt / p1,
        c_print,
        printed_t,
        bool(printed_t < st),
        refuted,
    )


# --------------------------------------------------------------------------- mollified


def mollified_bounds(L_a: float, eps: float, sharp: bool = True) -> tuple[float, float]:
    """``(||H_eps|| bound, Lip(H_eps) bound)`` for a Gaussian-mollified ``L_a``-Lipschitz critic.

    ``||H_eps|| <= sqrt(2/pi) L_a / eps`` (sharp) and
    ``Lip(H_eps) <= C L_a / eps^2`` with ``C = 4/sqrt(2 pi e) ~ 0.968``
    (``sharp=True``, attained) or ``C = sqrt(2)`` (``sharp=False``, the
    Cauchy-Schwarz constant); see :mod:`gdc_theory.symbolic`.

    Example:
        >>> h, lip = mollified_bounds(1.0, 0.1)
        >>> round(h, 6), round(lip, 4)
        (7.978846, 96.7883)
    """
    if not (math.isfinite(float(L_a)) and float(L_a) >= 0):
        raise ValueError(f"L_a must be a finite non-negative Lipschitz constant. Received {L_a!r}")
    if not (math.isfinite(float(eps)) and float(eps) > 0):
        raise ValueError(f"eps must be a positive bandwidth. Received {eps!r}")
    c1 = float(symbolic.mollified_hessian_norm_constant())
    c2 = float(symbolic.mollified_hessian_lipschitz_constant(sharp=sharp))
    return _up(_up(c1) * L_a / eps), _up(_up(c2) * L_a / eps**2)


def _one_hidden_relu(
    layers: Sequence[Layer], action_slice: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    _check_layers(layers)
    if (
        len(layers) != 2
        or layers[0].activation != "relu"
        or layers[1].activation != "identity"
        or layers[1].W.shape[0] != 1
    ):
        raise ValueError("expected a one-hidden-layer ReLU critic: [Linear, ReLU, Linear(-> 1)]")
    W, b = np.asarray(layers[0].W, float), np.asarray(layers[0].b, float)
    cols = _columns(action_slice, W.shape[1])
    other = np.setdiff1d(np.arange(W.shape[1]), cols)
    return W[:, cols], W[:, other], b, np.asarray(layers[1].W, float)[0]


def _pre(layers: Sequence[Layer], obs: Any, actions: Any, eps: float, action_slice: Any):
    if not (math.isfinite(float(eps)) and float(eps) > 0):
        raise ValueError(f"eps must be a positive bandwidth. Received {eps!r}")
    wa, ws, b, v = _one_hidden_relu(layers, action_slice)
    a = np.atleast_2d(np.asarray(actions, float))
    s = (
        np.zeros((a.shape[0], ws.shape[1]))
        if obs is None
        else np.atleast_2d(np.asarray(obs, float))
    )
    z = a @ wa.T + s @ ws.T + b
    sj = eps * np.linalg.norm(wa, axis=1)
    return wa, v, z, sj


def relu_smoothed_hessian(
    layers: Sequence[Layer], obs: Any, actions: Any, eps: float, action_slice: Any = None
) -> np.ndarray:
    """Exact ``H_eps(a)`` of a one-hidden-layer ReLU critic ``v . relu(W x + b)``.

    With ``z_j`` the pre-activation and ``s_j = eps ||w_j||`` (``w_j`` the
    action part of row ``j``): ``H_eps = sum_j v_j w_j w_j^T phi(z_j / s_j) / s_j``
    (``E[relu''(z + s g)] = phi(z/s)/s``). Returns shape ``(batch, m, m)``.

    Example:
        >>> L = [Layer(np.array([[1.0], [-1.0]]), np.zeros(2), "relu"), Layer(np.ones((1, 2)), np.zeros(1), "identity")]
        >>> float(relu_smoothed_hessian(L, None, [[0.0]], eps=0.5)[0, 0, 0])  # |a| at 0: sqrt(2/pi)/eps
        1.5957691216057308
    """
    wa, v, z, sj = _pre(layers, obs, actions, eps, action_slice)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(sj > 0, z / np.where(sj > 0, sj, 1.0), 0.0)
        coef = np.where(
            sj > 0,
            v * np.exp(-0.5 * u**2) / math.sqrt(2 * math.pi) / np.where(sj > 0, sj, 1.0),
            0.0,
        )
    return np.einsum("bj,ji,jk->bik", coef, wa, wa)


def relu_smoothed_hessian_derivative(
    layers: Sequence[Layer], obs: Any, actions: Any, eps: float, action_slice: Any = None
) -> np.ndarray:
    """Exact third-derivative tensor ``D H_eps(a)`` of a one-hidden-layer ReLU critic.

    ``d/da_l H_eps[i, k] = -sum_j v_j w_ji w_jk w_jl (z_j/s_j) phi(z_j/s_j) / s_j^2``.
    ``max_{|u|=1} ||D_u H_eps(a)||_2`` lower-bounds ``Lip(H_eps)``. Shape ``(batch, m, m, m)``.

    Example:
        >>> eps = 0.2
        >>> L = [Layer(np.ones((2, 1)), np.array([eps, -eps]), "relu"), Layer(np.array([[-2.0, 2.0]]), np.zeros(1), "identity")]
        >>> d3 = relu_smoothed_hessian_derivative(L, None, [[0.0]], eps)[0, 0, 0, 0]
        >>> bool(np.isclose(d3 * eps**2, 4 / np.sqrt(2 * np.pi * np.e)))  # the sharp constant, attained
        True
    """
    wa, v, z, sj = _pre(layers, obs, actions, eps, action_slice)
    with np.errstate(divide="ignore", invalid="ignore"):
        safe = np.where(sj > 0, sj, 1.0)
        u = np.where(sj > 0, z / safe, 0.0)
        coef = np.where(
            sj > 0, -v * u * np.exp(-0.5 * u**2) / math.sqrt(2 * math.pi) / safe**2, 0.0
        )
    return np.einsum("bj,ji,jk,jl->bikl", coef, wa, wa, wa)
