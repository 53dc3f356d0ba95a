"""Lemma 3.2 (gradient): the action-Lipschitz constant ``L_a`` of an MLP critic.

The source writes ``L_{grad Q^eps} <= O(prod_l ||W_l||_2)``. The quantity the product bounds
is ``L_a = sup_{s,a} ||grad_a Q(s, a)||``, the action-Lipschitz constant of ``Q``; this
package writes it ``L_a`` everywhere, to keep it apart from Proposition 4.1's
``L_{grad Q}`` (the Lipschitz constant of ``grad Q``, a Hessian norm, written ``H_norm`` in
:mod:`gdc_theory.safety_margin`).

Contents:

- :func:`spectral_norm_product`: ``prod_l ||W_l||_2`` (times the activations' slope bounds),
  an upper bound of ``L_a``.
- :func:`sampled_gradient_lipschitz`: a sampled *lower* bound of ``L_a`` (max
  ``||grad_a Q||`` over samples, improved by a few ascent steps).
- :func:`lipsdp_certificate` -> :class:`LipSDPResult`: LipSDP-Neuron (Fazlyab et al., 2019)
  solved with cvxpy, then re-assembled and checked in numpy (for a scalar-output critic the
  LMI is solved in an exactly equivalent form with the last hidden layer eliminated by a
  Schur complement); :func:`lipsdp_matrix` builds the full LMI and :func:`verify_lipsdp`
  checks a certificate; :func:`lipsdp_compositional` is a cheaper chained bound for large or
  deep critics.

A cvxpy answer is not a certificate (ERRATA.md, item 9): the LMI is rebuilt in numpy with
the returned multipliers, its largest eigenvalue must be ``<= -tol`` with
``tol = 16 n eps_64 ||M||_2`` (a bound on the rounding error of a backward-stable symmetric
eigensolver on an ``n x n`` matrix), and when it is not, ``rho`` is raised (doubling, then
bisection) with the multipliers fixed until it is.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch
from torch import nn  # noqa: F401  (the doctests use it)

from gdc_theory import symbolic
from gdc_theory.mlp import (
    EPS64,
    REDUCED_DENSE_LIMIT,
    Layer,
    as_critic,
    param_dtype,
    restricted,
    spectral_norms,
    up,
)

__all__ = [
    "LipSDPResult",
    "lipsdp_certificate",
    "lipsdp_compositional",
    "lipsdp_matrix",
    "sampled_gradient_lipschitz",
    "spectral_norm_product",
    "verify_lipsdp",
]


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
    return up(prod)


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
    q = as_critic(critic)
    dtype = param_dtype(critic)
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
    layers = restricted(layers, action_slice)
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


def _lmi_check(M: np.ndarray) -> tuple[bool, float, float]:
    """``(lambda_max(M) <= -tol, lambda_max(M), tol)``, ``tol = 16 n eps_64 ||M||_2``: the one
    acceptance rule of every LMI check here (room for the eigensolver's rounding)."""
    eig = np.linalg.eigvalsh(M)
    tol = 16.0 * M.shape[0] * EPS64 * max(float(np.abs(eig).max()), 1e-300)
    top = float(eig.max())
    return bool(top <= -tol), top, tol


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
    return _lmi_check(lipsdp_matrix(layers, rho, multipliers, action_slice))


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
    (``n_{L-2}^2 n_{L-1}``: widths up to ~64 for two hidden layers;
    ``benchmarks/bench_theory.py --formulation`` times both at larger widths). The numpy
    check is always on the full LMI. If the check fails at the solver's
    multipliers (hidden block not negative definite), the solve is repeated
    warm-started with the margin times 10; if it passes only after raising
    ``rho`` by more than 1%, with the SCS tolerance divided by 10; at most
    ``retries`` times, and the smallest verified ``rho`` is kept. The default
    margin ``1e-4`` (relative to the normalised problem) costs about 0.1% of
    the bound and avoids most retries (a smaller margin, such as ``1e-5``, can
    leave the hidden block slightly indefinite at SCS's default accuracy).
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
    layers = restricted(layers, action_slice)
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
        use_reduced = scalar and dense <= REDUCED_DENSE_LIMIT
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
    ok0, eig, tol = _lmi_check(M0)
    steps = 1
    if ok0:
        return result(rho0, True, eig, tol, steps, "verified at the solver's rho")
    hidden_ok = _lmi_check(M0[n0:, n0:])[0] if M0.shape[0] > n0 else True
    if not hidden_ok:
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
        ok_c, e, t_ = _lmi_check(M0 - step * E)
        steps += 1
        if ok_c:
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
        ok_m, e, t_ = _lmi_check(M0 - (mid - rho0) * E)
        steps += 1
        if ok_m:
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
        return up(float(np.sqrt(np.sum((W[0] * amax) ** 2))))
    return up(float(np.linalg.norm(W, 2) * amax.max()))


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
    layers = restricted(layers, action_slice)
    if len(layers) <= 2:
        res = lipsdp_certificate(layers, solver=solver, **kwargs)
        return res.bound, [res.bound], [res]
    first = lipsdp_certificate(
        [layers[0], Layer(layers[1].W, layers[1].b, "identity")], solver=solver, **kwargs
    )
    bounds = [first.bound]
    for k in range(1, len(layers) - 1):
        bounds.append(_diag_block_bound(layers[k + 1].W, layers[k]))
    total = math.inf if not first.certified else up(float(np.prod(bounds)))
    return total, bounds, [first]
