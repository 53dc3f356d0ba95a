"""Deterministic smoothing of ReLU critics: the softplus surrogate (``mollifier="softplus"``).

Functions:
    * :func:`softplus_surrogate` - the critic with every ReLU replaced by a per-unit softplus,
      as a callable with the critic's signature.
    * :func:`chain_derivatives` - value, action-gradient and action-Hessian of the surrogate
      in closed form, for critics that are an MLP chain on ``cat([features, actions])``.
    * :func:`relu_sites` - how many ReLU calls one evaluation of a critic makes (0: smooth).
    * :func:`compiled_chain_from_parsed`, :func:`compiled_fallbacks` - the closed form through
      ``torch.compile`` (a chain with ``compiled=True`` runs it), and why it does not compile
      where it does not.

Classes:
    * :class:`UnsupportedCritic` - the critic uses a non-smooth operation the surrogate cannot smooth.

Why. A ReLU critic is piecewise linear: its autodiff Hessian is exactly zero almost
everywhere (ERRATA.md item 3), so the curvature term of ``kappa`` needs smoothing. The
Gaussian mollifier ``Q_eps(a) = E[Q(a + sigma u)]`` does it by Monte Carlo (Stein
estimators, :mod:`gdc_wrappers.core.mollifier`), which is noisy at the sample counts a
training step can afford. The surrogate smooths each unit deterministically instead:

``softplus_beta(x) = log(1 + exp(beta x)) / beta``, whose second derivative is a logistic
density of scale ``1 / beta``. Smoothing one unit ``relu(u)`` with Gaussian noise of std
``s`` in its pre-activation gives the second derivative ``phi(u / s) / s``; choosing
``beta = 4 / (s sqrt(2 pi))`` makes the two peaks equal (peak matching, the default;
matching the variances instead is ``beta = pi / (sqrt(3) s)``, ``match=pi / sqrt(3)``).

The per-unit scale ``s`` is how far the unit's pre-activation moves under the action
perturbation ``sigma * u`` of the Gaussian mollifier: ``s_i = ||T_i * sigma||`` where
``T_i`` is the row of the pre-activation's Jacobian in the action. For the first layer
``T`` is exactly the action columns of its weight, so for a one-hidden-layer critic the
surrogate is the unit-wise Gaussian smoothing up to the logistic-vs-Gaussian profile
(``benchmarks/accuracy_risk.py`` compares the two).
For deeper layers ``T`` is the Jacobian of the *half-active linearisation* (every ReLU
replaced by ``x / 2``, its mean slope under symmetric pre-activations): a deterministic,
point-independent scale, a documented approximation of the true Gaussian smoothing of a
deep network.

How it binds. The critic is evaluated unchanged, inside a
:class:`torch.overrides.TorchFunctionMode` that answers ``F.relu`` / ``torch.relu`` /
``Tensor.relu`` (which is what ``nn.ReLU`` calls; SB3's, CleanRL's and TorchRL's MLPs
use them) and ``F.leaky_relu`` with the smooth unit of that call site. No weights are
copied; the k-th ReLU call of an evaluation uses the k-th call site's scales, so the
critic must make the same sequence of ReLU calls for every input (a plain MLP, twin
critics evaluated in turn). Piecewise-linear operations the surrogate cannot smooth
(``hardtanh``, ``relu6``, ``hardswish``, ``hardsigmoid``, ``threshold``, ``prelu``,
``rrelu``, ``abs``) raise :class:`UnsupportedCritic` naming the operation.

The fast path. When one evaluation of the critic is a plain chain -- the actions enter
once, through ``cat([features, actions])``, followed by ``Linear``, unit, ``Linear``,
unit, ..., ``Linear`` to one output (SB3's and CleanRL's Q-networks, TorchRL's ``MLP``)
-- :func:`chain_derivatives` reads the weights and pre-activations of that evaluation
and forms the derivatives in closed form: with ``u_l`` the pre-activations, ``J_l =
du_l/da`` (``J_1`` the action columns of the first weight, ``J_l = W_l diag(phi'(u_{l-1}))
J_{l-1}``) and ``delta_l = dQ/dh_l``, the gradient is ``J_1^T (delta_1 * phi'(u_1))`` and

``hess_aa Q = sum_l J_l^T diag(delta_l * phi''(u_l)) J_l``

(linear layers have no curvature, so all of it comes from the units). That is one
forward pass, one backward pass and one ``d``-column forward-mode pass, and it gives the
*full* Hessian, so ``lambda_min`` is exact at any action dimension (no Lanczos). Any other
critic falls back to autodiff of the surrogate (HVPs through ``torch.func``).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch.autograd import forward_ad as fwad
from torch.overrides import TorchFunctionMode

__all__ = [
    "PEAK_MATCH",
    "ParsedChain",
    "UnsupportedCritic",
    "chain_derivatives",
    "chain_from_parsed",
    "compiled_chain_from_parsed",
    "compiled_fallbacks",
    "parse_chain",
    "relu_sites",
    "softplus_surrogate",
]

Critic = Callable[[torch.Tensor, torch.Tensor], Any]

#: ``beta * s`` for peak matching: ``beta / 4 = 1 / (s sqrt(2 pi))``.
PEAK_MATCH = 4.0 / math.sqrt(2.0 * math.pi)

_RELU = {F.relu, torch.relu, torch.Tensor.relu, torch.relu_, torch.Tensor.relu_}
_LEAKY = {F.leaky_relu}
_UNSUPPORTED = {
    F.hardtanh: "hardtanh",
    F.relu6: "relu6",
    F.hardswish: "hardswish",
    F.hardsigmoid: "hardsigmoid",
    F.threshold: "threshold",
    F.prelu: "prelu",
    F.rrelu: "rrelu",
    torch.abs: "abs",
    torch.Tensor.abs: "abs",
}


#: ``beta x`` is clamped below at this value: the unit's value there is below
#: ``2.1e-9 / beta`` and its slope below ``2.1e-9``; ``exp`` of far smaller arguments
#: produces denormal floats, which are one to two orders of magnitude slower on x86 CPUs.
Z_MIN = -20.0


def _softplus(x: torch.Tensor, beta: torch.Tensor) -> torch.Tensor:
    """``log(1 + exp(beta x)) / beta`` with ``beta x`` clamped at :data:`Z_MIN`."""
    return F.softplus((x * beta).clamp(min=Z_MIN)) / beta


class UnsupportedCritic(TypeError):
    """The critic uses an operation the softplus surrogate cannot smooth."""


_NO_RELU = (
    "mollifier='softplus' needs a critic with ReLU units; this critic makes no ReLU "
    "call (for a smooth critic use mollifier='none': its autodiff Hessian is exact)"
)


def _leaky_slope(args: tuple[Any, ...], kwargs: dict[str, Any]) -> float:
    if len(args) > 1:
        return float(args[1])
    return float(kwargs.get("negative_slope", 0.01))


class _SiteMode(TorchFunctionMode):
    """Count ReLU call sites and refuse unsmoothable operations; the units stay plain ReLUs
    unless a subclass's :meth:`unit` replaces them."""

    def __init__(self) -> None:
        super().__init__()
        self.site = 0

    def unit(self, x: torch.Tensor, site: int) -> torch.Tensor:
        return torch.relu(x)

    def __torch_function__(self, func, types, args=(), kwargs=None):  # type: ignore[no-untyped-def]
        kwargs = kwargs or {}
        if func in _RELU:
            out = self.unit(args[0], self.site)
            self.site += 1
            return out
        if func in _LEAKY:
            slope = _leaky_slope(args, kwargs)
            x = args[0]
            out = slope * x + (1.0 - slope) * self.unit(x, self.site)
            self.site += 1
            return out
        name = _UNSUPPORTED.get(func)
        if name is not None:
            raise UnsupportedCritic(
                f"the softplus surrogate smooths ReLU and leaky ReLU units only; the critic "
                f"calls {name}, which it cannot smooth (use mollifier='gaussian' for it)"
            )
        return func(*args, **kwargs)


class _Probe(_SiteMode):
    """Half-active linearisation with forward-mode tangents: records ``||T_i * sigma||``."""

    def __init__(self) -> None:
        super().__init__()
        self.scales: list[torch.Tensor] = []

    def unit(self, x: torch.Tensor, site: int) -> torch.Tensor:
        tangent = fwad.unpack_dual(x).tangent
        if tangent is None:  # the unit does not depend on the action at all
            scale = torch.zeros(x.shape[-1], dtype=x.dtype, device=x.device)
        else:
            t = tangent.detach().reshape(-1, x.shape[-1])  # rows = action directions
            scale = t.square().sum(0).sqrt()
        self.scales.append(scale)
        return 0.5 * x


class _Smooth(_SiteMode):
    def __init__(self, betas: list[torch.Tensor]) -> None:
        super().__init__()
        self.betas = betas

    def unit(self, x: torch.Tensor, site: int) -> torch.Tensor:
        if site >= len(self.betas):
            raise RuntimeError(
                f"the critic made more ReLU calls ({site + 1}) than when its scales were "
                f"measured ({len(self.betas)}); the surrogate needs the same calls for every input"
            )
        beta = self.betas[site]
        if beta.shape[-1] != x.shape[-1]:
            raise RuntimeError(
                f"ReLU call {site} has {x.shape[-1]} units, {beta.shape[-1]} when measured"
            )
        return _softplus(x, beta)


class _Record(_SiteMode):
    """Evaluate the critic unchanged (plain units) and record every call with its output."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[tuple[Any, tuple[Any, ...], dict[str, Any], Any, Any]] = []

    def __torch_function__(self, func, types, args=(), kwargs=None):  # type: ignore[no-untyped-def]
        kwargs = kwargs or {}
        out = super().__torch_function__(func, types, args, kwargs)
        tag = None
        if func in _RELU:
            tag = 0.0
        elif func in _LEAKY:
            tag = _leaky_slope(args, kwargs)
        self.calls.append((func, args, kwargs, out, tag))
        return out


class _NotAChain(Exception):
    """The critic's evaluation is not a plain MLP chain on cat([features, actions])."""


_CATS = {torch.cat, torch.concat, torch.concatenate}
#: Shape-only operations allowed between the last Linear and the critic's output.
_VIEWS = {
    torch.Tensor.__getitem__,
    torch.Tensor.squeeze,
    torch.squeeze,
    torch.Tensor.view,
    torch.Tensor.reshape,
    torch.reshape,
    torch.Tensor.flatten,
    torch.flatten,
}


def _has_tensor(value: Any) -> bool:
    if isinstance(value, torch.Tensor):
        return True
    return isinstance(value, tuple | list) and any(isinstance(v, torch.Tensor) for v in value)


def _reaches(
    calls: list[tuple[Any, tuple[Any, ...], dict[str, Any], Any, Any]],
    start: torch.Tensor,
    output: Any,
    consumers: Any,
) -> bool:
    """``output`` is ``start`` or ``start`` through shape-only operations, one row a sample."""
    current = start
    while current is not output:
        users = consumers(current)
        if len(users) != 1:
            return False
        func, args, _, out, _ = calls[users[0]]
        if func not in _VIEWS or not args or args[0] is not current:
            return False
        if not isinstance(out, torch.Tensor) or out.numel() != start.shape[0]:
            return False
        current = out
    return True


def _parse_chain(
    calls: list[tuple[Any, tuple[Any, ...], dict[str, Any], Any, Any]],
    actions: torch.Tensor,
    output: Any,
) -> tuple[torch.Tensor, int, list[tuple[torch.Tensor, torch.Tensor | None, float | None]]]:
    """``(first-layer input, action column offset, [(weight, bias, unit leak or None)])``."""

    # Which calls read each tensor, built once so that the parse is linear in the critic's
    # length. Calls that return no tensor (``.shape``, ``.ndim``, ``.dim()``) read metadata
    # only and are left out.
    readers: dict[int, list[int]] = {}

    def note(value: Any, i: int) -> None:
        if isinstance(value, torch.Tensor):
            seen = readers.setdefault(id(value), [])
            if not seen or seen[-1] != i:
                seen.append(i)
        elif isinstance(value, list | tuple):
            for v in value:
                note(v, i)

    for i, (_, args, kwargs, out, _) in enumerate(calls):
        if _has_tensor(out):
            note(args, i)
            note(tuple(kwargs.values()), i)

    def consumers(t: torch.Tensor) -> list[int]:
        return readers.get(id(t), [])

    users = consumers(actions)
    if len(users) != 1:
        raise _NotAChain
    func, args, kwargs, cat_out, _ = calls[users[0]]
    if func not in _CATS:
        raise _NotAChain
    parts = args[0] if args else kwargs.get("tensors")
    dim = args[1] if len(args) > 1 else kwargs.get("dim", 0)
    if not isinstance(parts, list | tuple) or actions.ndim != 2 or dim not in (1, -1):
        raise _NotAChain
    offset, found = 0, False
    for part in parts:
        if part is actions:
            found = True
            break
        if not isinstance(part, torch.Tensor) or part.ndim != 2:
            raise _NotAChain
        offset += part.shape[1]
    if not found:
        raise _NotAChain
    layers: list[tuple[torch.Tensor, torch.Tensor | None, float | None]] = []
    current: torch.Tensor = cat_out
    while True:
        users = consumers(current)
        if len(users) != 1:
            raise _NotAChain
        func, args, kwargs, out, _ = calls[users[0]]
        if func is not F.linear or args[0] is not current:
            raise _NotAChain
        weight = args[1] if len(args) > 1 else kwargs.get("weight")
        bias = args[2] if len(args) > 2 else kwargs.get("bias")
        if not isinstance(weight, torch.Tensor) or weight.ndim != 2:
            raise _NotAChain
        if out.ndim == 2 and out.shape[1] == 1 and _reaches(calls, out, output, consumers):
            layers.append((weight, bias, None))
            return cat_out, offset, layers
        users = consumers(out)
        if len(users) != 1:
            raise _NotAChain
        func, args, _, unit_out, tag = calls[users[0]]
        if tag is None or args[0] is not out:
            raise _NotAChain
        layers.append((weight, bias, tag))
        current = unit_out


def chain_derivatives(
    critic: Critic,
    obs: torch.Tensor,
    actions: torch.Tensor,
    sigma: torch.Tensor,
    *,
    match: float = PEAK_MATCH,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None:
    """Value ``(B,)``, action-gradient ``(B, d)`` and action-Hessian ``(B, d, d)`` of the
    softplus surrogate in closed form, or ``None`` if the critic is not a plain MLP chain
    on ``cat([features, actions])`` (then differentiate :func:`softplus_surrogate` instead).

    Example:
        >>> torch.manual_seed(0)  # doctest: +ELLIPSIS
        <torch._C.Generator object at ...>
        >>> net = torch.nn.Sequential(torch.nn.Linear(3, 8), torch.nn.ReLU(), torch.nn.Linear(8, 1))
        >>> q = lambda s, a: net(torch.cat([s, a], 1))
        >>> value, grad, hess = chain_derivatives(q, torch.zeros(4, 1), torch.rand(4, 2), torch.tensor(0.1))
        >>> grad.shape, hess.shape, bool(torch.allclose(hess, hess.transpose(1, 2)))
        (torch.Size([4, 2]), torch.Size([4, 2, 2]), True)
    """
    parsed = parse_chain(critic, obs, actions)
    if parsed is None:
        return None
    return chain_from_parsed(parsed, sigma, match=match)


@dataclass(frozen=True)
class ParsedChain:
    """A critic's evaluation on a batch, read as a plain MLP chain (see :func:`parse_chain`).

    Attributes:
        values: ``(B,)`` the critic's own (ReLU) values on the batch.
        x0: ``(B, n_in)`` the first Linear layer's input, ``cat([features, actions])``.
        offset: the column of ``x0`` where the actions start.
        d: action dimension.
        layers: ``[(weight, bias, unit leak or None)]``, the critic's own parameters
            (references, not copies: they follow in-place updates).

    A stacked chain (``S`` critics of one shape, built by its caller rather than parsed)
    holds ``(S, out, in)`` weights, ``(S, out)`` biases, ``x0`` ``(S, B, n_in)`` and
    ``values`` ``(S, B)``; :func:`chain_from_parsed` computes each member on its own rows.

    ``compiled``: the closed form of this chain runs as :func:`compiled_chain_from_parsed`
    (the same function through ``torch.compile``; the same values to float rounding).
    """

    values: torch.Tensor
    x0: torch.Tensor
    offset: int
    d: int
    layers: list[tuple[torch.Tensor, torch.Tensor | None, float | None]]
    compiled: bool = False

    def take(self, rows: torch.Tensor) -> ParsedChain:
        """The same chain on the rows ``rows`` of the batch (rows are independent)."""
        return ParsedChain(
            self.values[rows], self.x0[rows], self.offset, self.d, self.layers, self.compiled
        )


def parse_chain(critic: Critic, obs: torch.Tensor, actions: torch.Tensor) -> ParsedChain | None:
    """Evaluate ``critic`` once (no gradients) and read it as an MLP chain, or ``None`` when
    it is not one (then :func:`chain_derivatives` has nothing to offer either).

    The values come for free: a caller that needs the critic's values and its surrogate
    derivatives on the same batch (the twin-critic minimum) evaluates it once.
    """
    mode = _Record()
    try:
        with torch.no_grad(), mode:
            output = critic(obs, actions)
        x0, offset, layers = _parse_chain(mode.calls, actions, output)
    except _NotAChain:
        return None
    if len(layers) < 2:  # no unit at all
        raise UnsupportedCritic(_NO_RELU)
    batch, d = actions.shape
    values = output.detach().reshape(batch)
    return ParsedChain(values, x0.detach(), offset, d, layers)


#: Stacked chains with at most this many Hessian entries per row (``d * d``) form the deep
#: layers' curvature by an elementwise product and a sum instead of per-row products.
_SMALL_OUTER = 16


def _linear(h: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
    """``F.linear`` for a ``(out, in)`` weight; one batched product per member for stacked
    ``(S, out, in)`` weights (``h`` ``(S, B, in)``, ``bias`` ``(S, out)``)."""
    if weight.ndim == 2:
        return F.linear(h, weight, bias)
    if bias is None:
        return torch.bmm(h, weight.mT)
    return torch.baddbmm(bias.unsqueeze(-2), h, weight.mT)


def chain_from_parsed(
    parsed: ParsedChain, sigma: torch.Tensor, *, match: float = PEAK_MATCH
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Value, gradient and Hessian of the softplus surrogate of a parsed chain
    (:func:`chain_derivatives` without the evaluation that parses it).

    Stacked chains: when the layers hold ``(S, out, in)`` weights and ``(S, out)`` biases
    (``S`` independent critics of one shape, e.g. the seeds of a batched trainer) and
    ``x0`` is ``(S, B, n_in)``, every member is computed as its own chain, in batched
    products, and the results are ``(S, B)``, ``(S, B, d)`` and ``(S, B, d, d)``; each
    member's per-unit scales (and their floor) are its own.
    """
    return _chain_with_betas(parsed, _unit_betas(parsed, sigma, match))


def _unit_betas(parsed: ParsedChain, sigma: torch.Tensor, match: float) -> list[torch.Tensor]:
    """Per hidden layer, the per-unit scales ``beta`` of the half-active linearisation,
    from the weights alone (what ``_site_scales`` measures by forward-mode AD for any
    critic): ``(H_i,)``, stacked ``(S, 1, H_i)`` (one row of scales per member).

    Kept apart from the per-row work so that a compiled closed form reads them as inputs:
    fused into the row kernels, each member's largest scale (the floor's reference) was
    recomputed for every row.
    """
    x0, offset, layers, d = parsed.x0, parsed.offset, parsed.layers, parsed.d
    sigma = torch.as_tensor(sigma, dtype=x0.dtype, device=x0.device)
    stacked = x0.ndim == 3
    betas = []
    with torch.no_grad():
        lin = layers[0][0][..., offset : offset + d]  # (H_1, d), stacked (S, H_1, d)
        for i, (weight, _, leak) in enumerate(layers[:-1]):
            assert leak is not None  # the parser pairs every hidden Linear with a unit
            if i > 0:  # the mean slope of the previous unit: 1/2, (1 + leak)/2 for leaky ReLU
                lin = weight @ ((1.0 + layers[i - 1][2]) / 2.0 * lin)  # type: ignore[operator]
            beta = _betas([(lin * sigma).square().sum(-1).sqrt()], match)[0]
            betas.append(beta.unsqueeze(-2) if stacked else beta)
    return betas


def _chain_with_betas(
    parsed: ParsedChain, betas: list[torch.Tensor]
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`chain_from_parsed` given the per-unit scales (:func:`_unit_betas`)."""
    x0, offset, layers, d = parsed.x0, parsed.offset, parsed.layers, parsed.d
    lead = tuple(x0.shape[:-1])  # (B,) or, stacked, (S, B)
    stacked = len(lead) == 2
    with torch.no_grad():
        slopes, curves, jacobians = [], [], []
        h = x0
        for i, (weight, bias, leak) in enumerate(layers[:-1]):
            assert leak is not None  # the parser pairs every hidden Linear with a unit
            beta = betas[i]
            pre = _linear(h, weight, bias)
            z = (pre * beta).clamp_(min=Z_MIN)
            sig = torch.sigmoid(z)
            curve = torch.sub(1.0, sig).mul_(sig).mul_(beta)  # phi'' of the softplus part
            h = F.softplus(z).div_(beta)
            if leak:
                curve.mul_(1.0 - leak)
                slopes.append(sig.mul(1.0 - leak).add_(leak))
                h.mul_(1.0 - leak).add_(pre, alpha=leak)
            else:
                slopes.append(sig)
            curves.append(curve)
            if i == 0:  # (H_1, d) (stacked (S, H_1, d)), the same for all rows
                jacobians.append(weight[..., offset : offset + d])
            else:
                # J_i^T = J_{i-1}^T diag(phi'(u_{i-1})) W_i^T, kept transposed as (B, d, H) so
                # that the product over all rows and action columns is one GEMM, and the
                # curvature's batched products below read it without a transposed copy.
                prev = jacobians[-1]
                if i == 1:  # the shared first-layer Jacobian
                    scaled = slopes[-2].unsqueeze(-2) * prev.mT.contiguous().unsqueeze(-3)
                else:
                    scaled = slopes[-2].unsqueeze(-2) * prev
                flat = scaled.reshape(*lead[:-1], lead[-1] * d, scaled.shape[-1])
                rows = flat @ weight.mT
                jacobians.append(rows.reshape(*lead, d, weight.shape[-2]))
        last_w, last_b = layers[-1][0], layers[-1][1]
        value = _linear(h, last_w, last_b)[..., 0]
        # backward: delta = dQ / dh_i; curvature sum_i J_i^T diag(delta_i phi''(u_i)) J_i
        delta = (
            last_w[..., 0, :].unsqueeze(-2).expand(*lead, -1)
            if stacked
            else last_w[0].expand(lead[0], -1)
        )
        hess = torch.zeros(*lead, d, d, dtype=x0.dtype, device=x0.device)
        grad = torch.zeros(*lead, d, dtype=x0.dtype, device=x0.device)
        for i in range(len(layers) - 2, -1, -1):
            weight = layers[i][0]
            j = jacobians[i]
            coef = delta * curves[i]  # (B, H_i)
            g = delta * slopes[i]  # dQ / du_i
            if i == 0:  # J_1 is shared: sum_h coef[b, h] J[h, :] J[h, :]^T as one GEMM
                outer = (j.unsqueeze(-1) * j.unsqueeze(-2)).reshape(
                    *j.shape[:-2], j.shape[-2], d * d
                )
                hess = hess + (coef @ outer).reshape(*lead, d, d)
                grad = g @ j
            else:  # j is J_i^T, (B, d, H_i): (J^T diag(coef)) J with both factors read
                # in place (a contiguous (B, d, H) times a transposed view: one BLAS call
                # per row with the transpose flag, no strided elementwise pass)
                if stacked and d * d <= _SMALL_OUTER:
                    # small action spaces: B * S products of (d, H) by (H, d) are too small
                    # for a GEMM each; one elementwise product and a sum over H instead
                    left = j * coef.unsqueeze(-2)
                    hess = hess + (left.unsqueeze(-2) * j.unsqueeze(-3)).sum(-1)
                else:
                    left = (j * coef.unsqueeze(-2)).reshape(-1, d, j.shape[-1])
                    right = j.reshape(-1, d, j.shape[-1]).transpose(1, 2)
                    hess = hess + torch.bmm(left, right).reshape(*lead, d, d)
                delta = g @ weight
    return value, grad, 0.5 * (hess + hess.transpose(-1, -2))


_COMPILED: dict[str, Any] = {}


def compiled_chain_from_parsed() -> Callable[..., tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    """:func:`chain_from_parsed` through ``torch.compile`` (built once per process, compiled
    on first call for each input shape; fused elementwise kernels on the CPU), or the
    plain function where this torch cannot compile (no C++ compiler, an unsupported
    platform): then a :class:`RuntimeWarning` names why, once, and
    :func:`compiled_fallbacks` returns it."""
    if "fn" not in _COMPILED:
        plain = chain_from_parsed

        def run(parsed: ParsedChain, sigma: torch.Tensor, *, match: float = PEAK_MATCH):
            if _COMPILED.get("broken"):
                return plain(parsed, sigma, match=match)
            try:
                with warnings.catch_warnings():  # torch's own deprecations while compiling
                    warnings.filterwarnings("ignore", category=DeprecationWarning, module="torch")
                    if "compiled" not in _COMPILED:
                        _COMPILED["compiled"] = torch.compile(_chain_with_betas, dynamic=False)
                    # the scales from the weights alone, uncompiled (see _unit_betas)
                    betas = _unit_betas(parsed, sigma, match)
                    return _COMPILED["compiled"](parsed, betas)
            except Exception as err:  # the compiler is missing or fails: run it plainly
                _COMPILED["broken"] = f"{type(err).__name__}: {str(err).splitlines()[0][:200]}"
                warnings.warn(
                    "torch.compile could not build the softplus closed form "
                    f"({_COMPILED['broken']}); it runs uncompiled",
                    RuntimeWarning,
                    stacklevel=2,
                )
                return plain(parsed, sigma, match=match)

        _COMPILED["fn"] = run
    return _COMPILED["fn"]


def compiled_fallbacks() -> str | None:
    """Why :func:`compiled_chain_from_parsed` runs uncompiled in this process (``None``: it
    compiles, or was not asked to yet)."""
    return _COMPILED.get("broken")


def _betas(scales: list[torch.Tensor], match: float) -> list[torch.Tensor]:
    """``match / s`` per unit; a scale ``(..., H)`` with leading dimensions (stacked
    members) is floored per member, relative to that member's largest scale."""
    betas = []
    for s in scales:
        if s.ndim > 1:
            top = s.amax(dim=-1, keepdim=True)
            floor = torch.where(top > 0, 1e-12 * top, torch.full_like(top, 1e-12))
            betas.append(match / torch.maximum(s, floor))
            continue
        top = float(s.max()) if s.numel() else 0.0
        floor = 1e-12 * top if top > 0 else 1e-12
        # A unit that does not move with the action keeps its ReLU (an enormous beta).
        betas.append(match / s.clamp(min=floor))
    return betas


def relu_sites(critic: Critic, obs: torch.Tensor, actions: torch.Tensor) -> int:
    """Number of ReLU (and leaky ReLU) calls one evaluation of ``critic`` makes.

    Raises :class:`UnsupportedCritic` if the critic calls an operation the surrogate
    cannot smooth.

    Example:
        >>> net = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.ReLU(), torch.nn.Linear(4, 1))
        >>> relu_sites(lambda s, a: net(torch.cat([s, a], 1)), torch.zeros(1, 1), torch.zeros(1, 2))
        1
    """
    mode = _SiteMode()
    with torch.no_grad(), mode:
        critic(obs[:1], actions[:1])
    return mode.site


def _site_scales(
    critic: Critic, obs: torch.Tensor, actions: torch.Tensor, sigma: torch.Tensor
) -> list[torch.Tensor]:
    """``s_i = ||T_i * sigma||`` per unit of every ReLU call site, from the first row."""
    d = actions.shape[1]
    a0 = actions[:1].expand(d, d).clone()
    s0 = obs[:1].expand(d, *obs.shape[1:]).clone()
    tangent = torch.diag_embed(sigma.expand(d).to(actions))  # row j moves action j by sigma_j
    mode = _Probe()
    with torch.no_grad(), fwad.dual_level():
        dual = fwad.make_dual(a0, tangent)
        with mode:
            critic(s0, dual)
    return mode.scales


def softplus_surrogate(
    critic: Critic,
    obs: torch.Tensor,
    actions: torch.Tensor,
    sigma: torch.Tensor,
    *,
    match: float = PEAK_MATCH,
) -> Callable[[torch.Tensor, torch.Tensor], Any]:
    """``critic`` with every ReLU unit replaced by ``softplus_beta``, beta per unit.

    Args:
        critic: ``critic(obs, actions)``, built from ``nn.ReLU`` / ``F.relu`` /
            ``F.leaky_relu`` units (any other smooth operations are left as they are).
        obs, actions: a batch of the inputs the surrogate will be evaluated at (its first
            row fixes the per-unit scales; for ReLU layers they do not depend on the row).
        sigma: ``(d,)`` or scalar action bandwidth (the Gaussian mollifier's ``sigma``).
        match: ``beta * s`` (default :data:`PEAK_MATCH`).

    Returns:
        a callable with the critic's signature that evaluates the smoothed critic (it
        reuses the critic's own parameters: no copies).

    Raises:
        UnsupportedCritic: the critic calls a piecewise-linear operation other than ReLU.

    Example:
        >>> torch.manual_seed(0)  # doctest: +ELLIPSIS
        <torch._C.Generator object at ...>
        >>> net = torch.nn.Sequential(torch.nn.Linear(3, 8), torch.nn.ReLU(), torch.nn.Linear(8, 1))
        >>> q = lambda s, a: net(torch.cat([s, a], 1))
        >>> s, a = torch.zeros(4, 1), torch.rand(4, 2)
        >>> smooth = softplus_surrogate(q, s, a, torch.tensor(0.05))
        >>> bool(torch.allclose(smooth(s, a), q(s, a), atol=0.05))
        True
    """
    sigma = torch.as_tensor(sigma, dtype=actions.dtype, device=actions.device)
    scales = _site_scales(critic, obs, actions, sigma)
    if not scales:
        raise UnsupportedCritic(_NO_RELU)
    betas = _betas(scales, match)

    def smoothed(o: torch.Tensor, a: torch.Tensor) -> Any:
        mode = _Smooth(betas)
        with mode:
            out = critic(o, a)
        if mode.site != len(betas):
            raise RuntimeError(
                f"the critic made {mode.site} ReLU calls, {len(betas)} when its scales were "
                "measured; the surrogate needs the same calls for every input"
            )
        return out

    return smoothed
