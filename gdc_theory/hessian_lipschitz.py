"""Lemma 3.2 (Hessian): the Lipschitz constant of the action Hessian of an MLP critic.

Contents:

- :func:`smooth_mlp_bounds`, :func:`gradient_lipschitz_bound`,
  :func:`hessian_lipschitz_bound`: layerwise bounds on ``||H||`` and ``Lip(H)`` for smooth
  activations from ``sup|act'|``, ``sup|act''|``, ``sup|act'''|`` (:mod:`gdc_theory.symbolic`).
- :func:`sampled_hessian_norm`, :func:`sampled_hessian_lipschitz`: sampled lower bounds.
- :func:`lemma32_homogeneity_check` -> :class:`HomogeneityWitness`: the counterexample to
  the printed ``O((prod ||W||)^2)`` for smooth critics.
- :func:`mollified_hessian_lipschitz`: the sampled Hessian-Lipschitz constant of a
  Gaussian-mollified critic (for a ReLU critic: the setting of Lemma 3.2 itself), from a
  first-order Stein estimate with one fixed sample set.
- :func:`mollified_bounds`, :func:`relu_smoothed_hessian`,
  :func:`relu_smoothed_hessian_derivative`: the corrected statement for Gaussian-mollified
  critics, and closed forms for one-hidden-layer ReLU critics.

Lemma 3.2 is wrong as printed: it bounds the Hessian's Lipschitz constant by
``O((prod_l ||W_l||)^2)``. Scaling the last layer by ``t`` scales the critic, and so every
derivative and every Lipschitz constant of a derivative, by ``t``, while the printed bound
scales by ``t^2``: whatever constant hides in the ``O``, the bound fails for small ``t``.
The layerwise bounds here are of degree one in the last layer.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from gdc_theory import symbolic
from gdc_theory.mlp import (
    Layer,
    act_consts,
    as_critic,
    check_layers,
    columns,
    param_dtype,
    restricted,
    spectral_norms,
    up,
)

__all__ = [
    "HomogeneityWitness",
    "SmoothBounds",
    "gradient_lipschitz_bound",
    "hessian_lipschitz_bound",
    "lemma32_homogeneity_check",
    "mollified_bounds",
    "mollified_hessian_lipschitz",
    "printed_hessian_form_witness",
    "relu_smoothed_hessian",
    "relu_smoothed_hessian_derivative",
    "sampled_hessian_lipschitz",
    "sampled_hessian_norm",
    "smooth_mlp_bounds",
]


def _hessians(critic: Any, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    q = as_critic(critic)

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
    dtype = param_dtype(critic)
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
    dtype = param_dtype(critic)
    s, a = torch.as_tensor(obs, dtype=dtype), torch.as_tensor(actions, dtype=dtype)
    gen = torch.Generator().manual_seed(seed)
    d = torch.randn(a.shape, generator=gen, dtype=dtype)
    d = radius * d / d.norm(dim=1, keepdim=True).clamp_min(1e-30)
    h0 = _hessians(critic, s, a).detach()
    h1 = _hessians(critic, s, a + d).detach()
    return float((torch.linalg.matrix_norm(h1 - h0, ord=2) / d.norm(dim=1)).max())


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
    layers = restricted(layers, action_slice)
    b1, b2, b3 = 1.0, 0.0, 0.0
    per: list[tuple[float, float, float]] = []
    for L in layers:
        a1, a2, a3 = (act_consts(L.activation, k) for k in (1, 2, 3))
        w = up(float(np.linalg.norm(L.W, 2)))
        r = up(float(np.linalg.norm(L.W, axis=1).max()))
        n1 = _mul(a1, w, b1)
        n2 = _mul(a2, r, w, b1, b1) + _mul(a1, w, b2)
        n3 = _mul(a3, r, r, w, b1, b1, b1) + 3.0 * _mul(a2, r, w, b1, b2) + _mul(a1, w, b3)
        b1, b2, b3 = up(n1), up(n2), up(n3)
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
    check_layers(layers)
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
    return up(up(c1) * L_a / eps), up(up(c2) * L_a / eps**2)


def _one_hidden_relu(
    layers: Sequence[Layer], action_slice: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    check_layers(layers)
    if (
        len(layers) != 2
        or layers[0].activation != "relu"
        or layers[1].activation != "identity"
        or layers[1].W.shape[0] != 1
    ):
        raise ValueError("expected a one-hidden-layer ReLU critic: [Linear, ReLU, Linear(-> 1)]")
    W, b = np.asarray(layers[0].W, float), np.asarray(layers[0].b, float)
    cols = columns(action_slice, W.shape[1])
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


def mollified_hessian_lipschitz(
    critic: Any,
    obs: Any,
    actions: Any,
    eps: float,
    *,
    n_samples: int = 256,
    radius: float = 0.05,
    seed: int = 0,
) -> float:
    """Sampled ``Lip(H_eps)`` of a Gaussian-mollified critic (works for ReLU critics).

    ``H_eps(a)`` is the first-order Stein estimate
    ``sym(mean_i (g(a + eps u_i) - g(a - eps u_i)) (u_i / eps)^T / 2)`` from ``n_samples``
    antithetic directions (``g`` the autodiff action-gradient), with the *same* directions at
    ``a`` and ``a + d`` (``d`` random, norm ``radius``). Returns
    ``max_i ||H_eps(a_i + d_i) - H_eps(a_i)||_2 / ||d_i||``. It is an estimate (Monte-Carlo),
    not a bound, of the exactly mollified critic's difference quotient; it is linear in the
    critic, so scaling the critic scales it exactly.
    """
    if not (radius > 0 and eps > 0):
        raise ValueError(f"radius and eps must be positive. Received {radius!r}, {eps!r}")
    q = as_critic(critic)
    dtype = param_dtype(critic)
    s, a = torch.as_tensor(obs, dtype=dtype), torch.as_tensor(actions, dtype=dtype)
    gen = torch.Generator().manual_seed(seed)
    B, m = a.shape
    u = torch.randn(B, n_samples, m, generator=gen, dtype=torch.float64).to(dtype)
    d = torch.randn(a.shape, generator=gen, dtype=torch.float64).to(dtype)
    d = radius * d / d.norm(dim=1, keepdim=True).clamp_min(1e-30)
    s_rows = s.repeat_interleave(2 * n_samples, dim=0)

    def hess(at: torch.Tensor) -> torch.Tensor:
        pts = torch.cat([at[:, None] + eps * u, at[:, None] - eps * u], dim=1).reshape(-1, m)
        pts = pts.detach().requires_grad_(True)
        (g,) = torch.autograd.grad(q(s_rows, pts).sum(), pts)
        g = g.reshape(B, 2 * n_samples, m)
        x = 0.5 * (g[:, :n_samples] - g[:, n_samples:])
        h = torch.einsum("bni,bnj->bij", x, u / eps) / n_samples
        return 0.5 * (h + h.transpose(-1, -2))

    h0, h1 = hess(a).detach(), hess(a + d).detach()
    return float((torch.linalg.matrix_norm(h1 - h0, ord=2) / d.norm(dim=1)).max())


def printed_hessian_form_witness(
    lipschitz_at: Callable[[Sequence[Layer]], float],
    layers: Sequence[Layer],
    constants: Sequence[float],
    action_slice: Any = None,
) -> list[dict[str, float]]:
    """For each ``C``: a last-layer scale ``t`` at which ``C (prod ||W(t)||)^2`` is below ``Lip(H)``.

    ``lipschitz_at(layers)`` returns the (sampled) Hessian-Lipschitz constant of the critic
    ``layers``. With ``S`` its value and ``P`` the product of spectral norms at scale 1, the
    printed form ``C t^2 P^2`` falls below ``t S`` for ``t < S / (C P^2)``; each entry takes
    half that scale (capped at 1), *recomputes* the sampled constant at it and reports
    ``violated = sampled_at_t > C P(t)^2`` from the recomputed numbers.
    """
    p1 = float(np.prod(spectral_norms(layers, action_slice))) ** 2
    s1 = float(lipschitz_at(list(layers)))
    out = []
    for C in constants:
        t = min(1.0, 0.5 * s1 / (float(C) * p1)) if s1 > 0 else 1.0
        scaled = _scale_last(layers, t)
        st = float(lipschitz_at(scaled))
        pt = float(np.prod(spectral_norms(scaled, action_slice))) ** 2
        out.append(
            {
                "C": float(C),
                "t": t,
                "sampled_at_t": st,
                "printed_bound_at_t": float(C) * pt,
                "violated": bool(st > float(C) * pt),
            }
        )
    return out
