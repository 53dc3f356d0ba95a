"""Theorem 3.3 on finite MDPs: is the GDC operator a contraction?

Contents:
    * :class:`ActionMollifier` - discrete Gaussian mollifier on a uniform 1-D action grid
      with exact derivative-of-Gaussian kernels.
    * :func:`L_kappa_mollified` - the exact (hence certified) sup-norm Lipschitz constant of
      ``Q -> kappa`` for that mollifier, and :func:`L_kappa_continuum` (the ``eps -> 0``
      asymptote ``sqrt(2/pi)/eps + c 4 phi(1)/eps^2`` of the continuous Gaussian).
    * :class:`GDCOperator` - the tabular operator ``T_G(Q) = R_G(Q) + gamma P max_a' Q``.
    * :func:`pair_ratio`, :func:`empirical_modulus`, :func:`search_modulus` - the modulus
      ``||T Q1 - T Q2||_inf / ||Q1 - Q2||_inf`` on pairs, and a seeded search that maximises it.
    * :func:`certified_modulus` - ``gamma + k/4 L_kappa ||R+||_inf``, and
      :func:`tightness_pair` - a pair built from the kernels that attains it.
    * :func:`sine_probe` - ``||kappa(Q + delta sin(omega a)) - kappa(Q)|| / delta`` with and
      without the mollifier (Lemma 3.1 / ERRATA.md, item 6).
    * :func:`lagged_map_without_fixed_point`, :func:`inexact_iteration`,
      :func:`inexact_iteration_bound` - the additive-lag part of Theorem 3.3.
    * :func:`theorem33_counterexample` - all findings at the source's settings
      (:class:`Theorem33Findings`).
    * :func:`contraction_margin` - App. K's logged margin, optimistic (perturbation) and
      certified (:class:`ContractionMargin`).

What the source gets wrong (ERRATA.md, item 6):

* ``kappa`` is built from derivatives of ``Q``. Without mollification there is no sup-norm
  Lipschitz constant of ``Q -> kappa``: ``Q + delta sin(omega a)`` moves ``Q`` by ``delta``
  and the curvature term by ``c delta omega^2``.
* With a Gaussian mollifier of bandwidth ``eps`` the constant exists and grows like
  ``1/eps + c/eps^2``; at ``eps = 1e-3`` it is of order ``1e6``, so condition (3.2)
  ``gamma + k/4 L_kappa ||R|| + C_tau tau < 1`` cannot hold, and :func:`search_modulus`
  finds pairs whose ratio exceeds 1: the operator is not a contraction.
* With a *fixed* switch ``sigma`` the operator is a Bellman operator with reward
  ``R - sigma max(R, 0)``: a ``gamma``-contraction (and the ratio ``gamma`` is attained).
* Only the positive part of ``R`` is re-weighted (``R_G - R = -sigma max(R, 0)``), so the
  right constant is ``||R+||_inf``, not ``||R||_inf``.
* An additive term ``C_tau tau`` in a bound ``||T Q1 - T Q2|| <= rho ||Q1 - Q2|| + b`` does
  not make ``T`` a contraction; such a map can lack a fixed point. What holds is the
  inexact-iteration bound ``||Q_k - Q*|| <= rho^k ||Q_0 - Q*|| + b (1 - rho^k) / (1 - rho)``.

Variants of the switch (``evaluate_at``): ``"current"`` is eq. 2.4 (``sigma`` at ``(s, a)``);
``"next"`` is Algorithm 1 (``sigma`` at ``(s', a')``, with ``a'`` the greedy action of ``Q``
at ``s'`` or a fixed action per state). The certified modulus holds for ``"current"`` and
for ``"next"`` with fixed ``a'``; with a greedy ``a'`` the argmax adds a discontinuity and no
constant exists at all.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "ActionMollifier",
    "ContractionMargin",
    "GDCOperator",
    "L_kappa_continuum",
    "L_kappa_mollified",
    "LaggedMap",
    "ModulusWitness",
    "Theorem33Findings",
    "certified_modulus",
    "contraction_margin",
    "empirical_modulus",
    "eps_needed_for_contraction",
    "inexact_iteration",
    "inexact_iteration_bound",
    "lagged_map_without_fixed_point",
    "pair_ratio",
    "random_mdp",
    "risk_kappa",
    "search_modulus",
    "sine_probe",
    "theorem33_counterexample",
    "tightness_pair",
]

FloatArray = NDArray[np.float64]

#: ``int |phi'| = sqrt(2/pi)`` for the standard normal density ``phi``.
GAUSS_D1_L1 = math.sqrt(2.0 / math.pi)
#: ``int |phi''| = int |x^2 - 1| phi(x) dx = 4 phi(1)``.
GAUSS_D2_L1 = 4.0 * math.exp(-0.5) / math.sqrt(2.0 * math.pi)


def _finite_positive(name: str, value: Any, strict: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise TypeError(f"{name} must be a real number, received {value!r}")
    v = float(value)
    if not math.isfinite(v) or (v <= 0 if strict else v < 0):
        bound = "> 0" if strict else ">= 0"
        raise ValueError(f"{name} must be a finite number {bound}, received {value!r}")
    return v


# --------------------------------------------------------------------------- mollifier
class ActionMollifier:
    """Discrete Gaussian mollifier along a uniform 1-D action grid.

    For grid values ``Q_j = Q(a_j)`` (spacing ``h``) the mollified function is the Riemann
    sum ``Q_eps(a) = sum_j h phi_eps(a - a_j) Q_j`` of the convolution, with the Gaussian
    truncated at ``truncate * eps``. **Boundary handling**: ``Q`` is extended beyond the
    grid by its edge values (constant extension), i.e. the sum runs over the padded grid.
    Its first and second derivatives at the grid points are the same sums with
    ``phi_eps'`` and ``phi_eps''`` (derivative-of-Gaussian kernels, no finite differences),
    with moment corrections that make all three kernels exact on quadratics: the Riemann
    sum of a truncated ``phi''`` does not sum to zero, and without the correction a
    constant shift of ``Q`` would change its curvature (a discretisation artefact, not
    the effect under study).

    All three maps are linear in ``Q``; :attr:`w1`, :attr:`w2` are their kernels.

    Example:
        >>> import numpy as np
        >>> m = ActionMollifier(np.linspace(-1, 1, 201), eps=0.1)
        >>> d1, d2 = m.derivatives(np.linspace(-1, 1, 201) ** 2)
        >>> round(float(d1[100]), 9), round(float(d2[100]), 9)
        (0.0, 2.0)
    """

    def __init__(self, grid: ArrayLike, eps: float, truncate: float = 4.0) -> None:
        a = np.asarray(grid, dtype=np.float64)
        if a.ndim != 1 or a.size < 3 or not np.all(np.isfinite(a)):
            raise ValueError(
                f"grid must be a finite 1-D array of >= 3 points, received shape {a.shape}"
            )
        steps = np.diff(a)
        h = float(steps.mean())
        if h <= 0 or not np.allclose(steps, h, rtol=1e-6, atol=0.0):
            raise ValueError("grid must be increasing and uniformly spaced")
        self.grid = a
        self.h = h
        self.eps = _finite_positive("eps", eps)
        self.truncate = _finite_positive("truncate", truncate)
        self.m = max(1, math.ceil(self.truncate * self.eps / h))
        t = h * np.arange(-self.m, self.m + 1, dtype=np.float64)
        phi = np.exp(-0.5 * (t / self.eps) ** 2) / (math.sqrt(2.0 * math.pi) * self.eps)
        w0 = h * phi
        w1 = h * (-t / self.eps**2) * phi
        w2 = h * ((t**2 / self.eps**4) - 1.0 / self.eps**2) * phi
        # Moment corrections: truncated Riemann sums of phi'' do not sum to zero, so without
        # them a constant shift of Q would move the curvature term. After them the three
        # kernels are exact on quadratics: sum w0 = 1; sum w1 = 0, -sum w1 t = 1;
        # sum w2 = 0, sum w2 t = 0, sum w2 t^2 = 2.
        w0 = w0 / w0.sum()
        w1 = w1 / float(-(w1 * t).sum())
        w2 = w2 - w2.sum() * w0
        w2 = w2 * (2.0 / float((w2 * t**2).sum()))
        self.w0, self.w1, self.w2 = w0, w1, w2

    @property
    def n(self) -> int:
        """Number of grid points."""
        return int(self.grid.size)

    def _apply(self, Q: FloatArray, w: FloatArray) -> FloatArray:
        if Q.shape[-1] != self.n:
            raise ValueError(f"last axis of Q must have {self.n} grid points, received {Q.shape}")
        pad = [(0, 0)] * (Q.ndim - 1) + [(self.m, self.m)]
        P = np.pad(Q, pad, mode="edge")
        win = np.lib.stride_tricks.sliding_window_view(P, 2 * self.m + 1, axis=-1)
        return win @ w[::-1]

    def smooth(self, Q: ArrayLike) -> FloatArray:
        """``Q_eps`` at the grid points (last axis = actions)."""
        return self._apply(np.asarray(Q, dtype=np.float64), self.w0)

    def derivatives(self, Q: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``(Q_eps', Q_eps'')`` at the grid points (last axis = actions)."""
        q = np.asarray(Q, dtype=np.float64)
        return self._apply(q, self.w1), self._apply(q, self.w2)

    def kappa(self, Q: ArrayLike, c: float) -> FloatArray:
        """``kappa = |Q_eps'| + c max(0, -Q_eps'')`` (eq. 2.1 in one action dimension)."""
        d1, d2 = self.derivatives(Q)
        return np.abs(d1) + c * np.maximum(0.0, -d2)

    def matrices(self) -> tuple[FloatArray, FloatArray]:
        """The ``n x n`` matrices ``D1, D2`` of the two derivative maps (small grids only)."""
        if self.n > 4000:
            raise ValueError(f"matrices() is meant for small grids, received n={self.n}")
        eye = np.eye(self.n)
        # Column j of D is D applied to e_j; _apply works along the last axis.
        d1, d2 = self.derivatives(eye)
        return d1.T, d2.T


def L_kappa_mollified(eps: float, c: float, grid: ArrayLike, truncate: float = 4.0) -> float:
    """Exact sup-norm Lipschitz constant of ``Q -> kappa`` for :class:`ActionMollifier`.

    ``kappa_i = |(D1 Q)_i| + c max(0, -(D2 Q)_i)`` is piecewise linear in ``Q``; on each
    piece its gradient is ``+-D1_i - c D2_i`` or ``+-D1_i``, and every sign pattern occurs
    (``D1_i`` is odd, ``D2_i`` even, so they are independent). The ``inf -> inf``
    Lipschitz constant is therefore ``max_i max_+- ||D1_i +- c D2_i||_1``, which is at most
    ``||D1||_inf + c ||D2||_inf``. Edge rows merge kernel taps (constant extension), so
    an interior row attains the maximum whenever the grid is wider than the kernel. The
    value grows like ``sqrt(2/pi)/eps + c 4 phi(1)/eps^2`` (see :func:`L_kappa_continuum`).

    Example:
        >>> import numpy as np
        >>> L = L_kappa_mollified(0.1, 1.0, np.linspace(-1, 1, 401))
        >>> 0.9 < L / L_kappa_continuum(0.1, 1.0) <= 1.0
        True
    """
    c = _finite_positive("c", c, strict=False)
    mol = ActionMollifier(grid, eps, truncate)
    if mol.n > 2 * mol.m + 1:
        return float(np.abs(mol.w1 + c * mol.w2).sum())
    D1, D2 = mol.matrices()
    return float(max(np.abs(D1 + c * D2).sum(axis=1).max(), np.abs(D1 - c * D2).sum(axis=1).max()))


def L_kappa_continuum(eps: float, c: float) -> float:
    """Upper bound ``sqrt(2/pi)/eps + c 4 phi(1)/eps^2`` for the continuous Gaussian mollifier.

    From ``|f_eps'| <= ||f||_inf int |phi_eps'|`` and ``|f_eps''| <= ||f||_inf int |phi_eps''|``;
    the same constants bound the gradient norm and ``|lambda_min|`` of the Hessian in any
    action dimension (directional derivatives of an isotropic Gaussian).
    """
    eps = _finite_positive("eps", eps)
    c = _finite_positive("c", c, strict=False)
    return GAUSS_D1_L1 / eps + c * GAUSS_D2_L1 / eps**2


def eps_needed_for_contraction(
    gamma: float, k: float, c: float, R_pos_inf: float, C_tau_tau: float = 0.0
) -> float:
    """Smallest bandwidth with ``gamma + k/4 L_kappa_continuum(eps, c) ||R+|| + C_tau tau < 1``.

    Solves ``A/eps + c B/eps^2 = M`` for ``eps`` with ``M = 4 (1 - gamma - C_tau tau) / (k ||R+||)``;
    ``inf`` when ``gamma + C_tau tau >= 1`` (no bandwidth helps).
    """
    slack = 1.0 - gamma - C_tau_tau
    if slack <= 0:
        return math.inf
    if R_pos_inf == 0:
        return 0.0
    M = 4.0 * slack / (k * R_pos_inf)
    A, B = GAUSS_D1_L1, c * GAUSS_D2_L1
    return (A + math.sqrt(A * A + 4.0 * M * B)) / (2.0 * M)


# --------------------------------------------------------------------------- operator
def _sigmoid(x: FloatArray) -> FloatArray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


class GDCOperator:
    """The GDC Bellman operator on a finite MDP with a 1-D action grid.

    ``T_G(Q)(s, a) = R(s, a) - w(s, a) max(R(s, a), 0) + gamma sum_s' P[s, a, s'] max_a' Q(s', a')``
    with ``w = sigma(s, a)`` (``evaluate_at="current"``, eq. 2.4) or
    ``w = sum_s' P[s, a, s'] sigma(s', a'(s'))`` (``"next"``, Algorithm 1; ``a'`` greedy for
    ``next_action="greedy"``, or a fixed index per state), ``sigma = sigmoid(k (kappa - kappa0))``
    and ``kappa`` from :class:`ActionMollifier`. With ``fixed_sigma`` (``(S, n)``) the switch
    does not depend on ``Q``. Note ``(1 - sigma) R + sigma min(0, R) = R - sigma max(R, 0)``.

    Args:
        P: transition tensor ``(S, n, S)``, rows summing to 1.
        R: rewards ``(S, n)``.
        gamma: discount in ``[0, 1)``.
        grid: uniform action grid (``n`` points).
        k, c, kappa0, eps: switch slope, curvature weight, threshold, mollifier bandwidth.
    """

    def __init__(
        self,
        P: ArrayLike,
        R: ArrayLike,
        gamma: float,
        grid: ArrayLike,
        *,
        k: float = 1.0,
        c: float = 1.0,
        kappa0: float = 0.0,
        eps: float = 0.1,
        evaluate_at: Literal["current", "next"] = "current",
        next_action: Literal["greedy"] | ArrayLike = "greedy",
        fixed_sigma: ArrayLike | None = None,
        truncate: float = 4.0,
    ) -> None:
        self.P = np.asarray(P, dtype=np.float64)
        self.R = np.asarray(R, dtype=np.float64)
        self.mollifier = ActionMollifier(grid, eps, truncate)
        S, n = self.R.shape if self.R.ndim == 2 else (None, None)
        if S is None or n != self.mollifier.n:
            raise ValueError(f"R must have shape (S, {self.mollifier.n}), received {self.R.shape}")
        if self.P.shape != (S, n, S):
            raise ValueError(f"P must have shape {(S, n, S)}, received {self.P.shape}")
        if np.any(self.P < 0) or not np.allclose(self.P.sum(-1), 1.0, atol=1e-8):
            raise ValueError("P must be non-negative with rows summing to 1")
        if not (isinstance(gamma, int | float) and 0.0 <= gamma < 1.0):
            raise ValueError(f"gamma must lie in [0, 1), received {gamma!r}")
        if evaluate_at not in ("current", "next"):
            raise ValueError(f"evaluate_at must be 'current' or 'next', received {evaluate_at!r}")
        self.gamma = float(gamma)
        self.k = _finite_positive("k", k)
        self.c = _finite_positive("c", c, strict=False)
        self.kappa0 = float(kappa0)
        self.evaluate_at = evaluate_at
        if isinstance(next_action, str):
            if next_action != "greedy":
                raise ValueError(
                    f"next_action must be 'greedy' or indices, received {next_action!r}"
                )
            self.next_action: NDArray[np.int64] | None = None
        else:
            idx = np.asarray(next_action, dtype=np.int64)
            if idx.shape != (S,) or np.any(idx < 0) or np.any(idx >= n):
                raise ValueError(
                    f"next_action must be {S} indices in [0, {n}), received {next_action!r}"
                )
            self.next_action = idx
        if fixed_sigma is None:
            self.fixed_sigma: FloatArray | None = None
        else:
            fs = np.asarray(fixed_sigma, dtype=np.float64)
            if fs.shape != (S, n) or np.any(fs < 0) or np.any(fs > 1):
                raise ValueError(f"fixed_sigma must have shape {(S, n)} with values in [0, 1]")
            self.fixed_sigma = fs
        self.R_pos = np.maximum(self.R, 0.0)

    @property
    def shape(self) -> tuple[int, int]:
        """``(S, n)``: the shape of a Q table."""
        return self.R.shape  # type: ignore[return-value]

    def kappa(self, Q: ArrayLike) -> FloatArray:
        """Risk ``kappa(s, a)`` from the mollified ``Q(s, .)``."""
        return self.mollifier.kappa(Q, self.c)

    def sigma(self, Q: ArrayLike) -> FloatArray:
        """Switch ``sigma(s, a)`` (the fixed one when given)."""
        if self.fixed_sigma is not None:
            return self.fixed_sigma
        return _sigmoid(self.k * (self.kappa(Q) - self.kappa0))

    def weight(self, Q: ArrayLike) -> FloatArray:
        """Weight ``w(s, a)`` on ``max(R, 0)`` of the chosen variant."""
        q = np.asarray(Q, dtype=np.float64)
        sig = self.sigma(q)
        if self.evaluate_at == "current":
            return sig
        idx = q.argmax(axis=1) if self.next_action is None else self.next_action
        sig_next = sig[np.arange(sig.shape[0]), idx]
        return self.P @ sig_next

    def __call__(self, Q: ArrayLike) -> FloatArray:
        q = np.asarray(Q, dtype=np.float64)
        if q.shape != self.shape:
            raise ValueError(f"Q must have shape {self.shape}, received {q.shape}")
        return self.R - self.weight(q) * self.R_pos + self.gamma * (self.P @ q.max(axis=1))

    def with_fixed_sigma(self, sigma: ArrayLike) -> GDCOperator:
        """The same MDP with the switch frozen at ``sigma``."""
        return GDCOperator(
            self.P,
            self.R,
            self.gamma,
            self.mollifier.grid,
            k=self.k,
            c=self.c,
            kappa0=self.kappa0,
            eps=self.mollifier.eps,
            evaluate_at="current",
            fixed_sigma=sigma,
            truncate=self.mollifier.truncate,
        )

    def L_kappa(self) -> float:
        """Exact sup-norm Lipschitz constant of ``Q -> kappa`` (:func:`L_kappa_mollified`)."""
        m = self.mollifier
        return L_kappa_mollified(m.eps, self.c, m.grid, m.truncate)

    def certified_modulus(self) -> float:
        """``gamma + k/4 L_kappa ||R+||_inf`` (``gamma`` with a fixed switch)."""
        if self.fixed_sigma is not None:
            return self.gamma
        if self.evaluate_at == "next" and self.next_action is None:
            return math.inf
        return certified_modulus(self.gamma, self.k, self.L_kappa(), float(self.R_pos.max()))


def certified_modulus(gamma: float, k: float, L_kappa: float, R_pos_inf: float) -> float:
    """Certified modulus ``gamma + k/4 L_kappa ||R+||_inf`` of the GDC operator.

    Since ``R_G - R = -sigma max(R, 0)``, only ``||R+||_inf`` enters (the source writes
    ``||R||_inf``, which is larger or equal); ``k/4`` is the sigmoid's largest slope.
    The value is an upper bound of :func:`pair_ratio` for ``evaluate_at="current"``.

    Example:
        >>> certified_modulus(0.99, 1.0, 0.0, 1.0)
        0.99
    """
    for name, v in (("gamma", gamma), ("k", k), ("L_kappa", L_kappa), ("R_pos_inf", R_pos_inf)):
        if isinstance(v, bool) or not isinstance(v, int | float) or math.isnan(v) or v < 0:
            raise ValueError(f"{name} must be a number >= 0, received {v!r}")
    return float(gamma + k / 4.0 * L_kappa * R_pos_inf)


def sine_probe(
    grid: ArrayLike,
    c: float,
    omegas: Sequence[float],
    *,
    delta: float = 1e-6,
    eps: float | None = None,
    truncate: float = 4.0,
) -> FloatArray:
    """``max_a |kappa(delta sin(omega a)) - kappa(0)| / delta`` for each ``omega``.

    With ``eps=None`` the derivatives are the exact ones of ``delta sin(omega a)`` (no
    mollifier): the ratio is ``max_a (omega |cos omega a| + c omega^2 max(0, sin omega a))``,
    at least ``c omega^2`` once the grid holds a point with ``sin = 1``, so it is unbounded
    in ``omega``: no sup-norm Lipschitz constant. With ``eps`` the discrete mollifier is used
    and the ratio stays below :func:`L_kappa_mollified` for every ``omega``.

    Example:
        >>> import numpy as np
        >>> r = sine_probe(np.linspace(-1, 1, 2001), 1.0, [10.0, 100.0])
        >>> bool(r[1] / r[0] > 50)
        True
    """
    a = np.asarray(grid, dtype=np.float64)
    c = _finite_positive("c", c, strict=False)
    delta = _finite_positive("delta", delta)
    mol = None if eps is None else ActionMollifier(a, eps, truncate)
    out = []
    for omega in omegas:
        q = delta * np.sin(float(omega) * a)
        if mol is None:
            d1 = delta * omega * np.cos(omega * a)
            d2 = -delta * omega**2 * np.sin(omega * a)
            kap = np.abs(d1) + c * np.maximum(0.0, -d2)
        else:
            kap = mol.kappa(q, c)
        out.append(float(np.abs(kap).max() / delta))
    return np.asarray(out)


def tightness_pair(
    operator: GDCOperator, state: int, index: int, delta: float = 1e-9
) -> tuple[FloatArray, FloatArray, float]:
    """A pair ``Q1, Q2`` whose ratio at ``(state, index)`` approaches :func:`certified_modulus`.

    Construction (``evaluate_at="current"``): ``Q1(state, .) = -beta (a - a_i) - alpha (a - a_i)^2``
    puts ``kappa`` on the piece with gradient ``-(D1_i + c D2_i)``; the difference
    ``Q2 - Q1 = -delta sign(D1_i + c D2_i)`` at ``state`` (so ``kappa`` rises by
    ``delta L_kappa``) and ``-delta`` at every other state (so ``max_a' Q`` falls by ``delta``).
    Returns ``(Q1, Q2, kappa0)``: the threshold that puts ``sigma`` at its steepest point,
    ``kappa0 = kappa(Q1)(state, index)``; use it as the operator's ``kappa0``. Needs an
    interior index and ``P[state, index, state] = 0``. The ratio then tends to
    ``gamma + k/4 L_kappa max(R(state, index), 0)`` as ``delta -> 0``.
    """
    S, n = operator.shape
    mol = operator.mollifier
    if not (0 <= state < S) or not (mol.m <= index < n - mol.m):
        raise ValueError(
            f"need 0 <= state < {S} and an interior index in [{mol.m}, {n - mol.m}), received {state}, {index}"
        )
    if operator.P[state, index, state] != 0.0:
        raise ValueError("tightness_pair needs P[state, index, state] == 0")
    x = mol.grid - mol.grid[index]
    Q1 = np.zeros((S, n))
    Q1[state] = -1.0 * x - 1.0 * x**2
    D = np.zeros(n)
    w = mol.w1 + operator.c * mol.w2  # row i of D1 + c D2 is w[::-1] placed around i
    D[index - mol.m : index + mol.m + 1] = w[::-1]
    Q2 = Q1 - delta
    Q2[state] = Q1[state] - delta * np.sign(D)
    kappa0 = float(mol.kappa(Q1[state], operator.c)[index])
    return Q1, Q2, kappa0


# --------------------------------------------------------------------------- modulus
def pair_ratio(operator: Callable[[FloatArray], FloatArray], Q1: ArrayLike, Q2: ArrayLike) -> float:
    """``||T Q1 - T Q2||_inf / ||Q1 - Q2||_inf`` (``nan`` when ``Q1 == Q2``)."""
    q1 = np.asarray(Q1, dtype=np.float64)
    q2 = np.asarray(Q2, dtype=np.float64)
    den = float(np.abs(q1 - q2).max())
    if den == 0.0:
        return math.nan
    return float(np.abs(operator(q1) - operator(q2)).max() / den)


def empirical_modulus(
    operator: Callable[[FloatArray], FloatArray], Q_pairs: Sequence[tuple[ArrayLike, ArrayLike]]
) -> float:
    """Largest :func:`pair_ratio` over ``Q_pairs`` (pairs with ``Q1 == Q2`` are skipped).

    Example:
        >>> import numpy as np
        >>> empirical_modulus(lambda q: 0.5 * q, [(np.zeros(3), np.ones(3))])
        0.5
    """
    ratios = [pair_ratio(operator, a, b) for a, b in Q_pairs]
    ratios = [r for r in ratios if not math.isnan(r)]
    if not ratios:
        raise ValueError("Q_pairs holds no pair with Q1 != Q2")
    return float(max(ratios))


@dataclass
class ModulusWitness:
    """The best pair a :func:`search_modulus` run found."""

    ratio: float
    Q1: FloatArray
    Q2: FloatArray
    evaluations: int
    description: dict[str, Any] = field(default_factory=dict)
    #: floating-point uncertainty of ``ratio`` (cancellation in ``T Q1 - T Q2`` for tiny ``delta``)
    rounding: float = 0.0

    def summary(self) -> dict[str, Any]:
        """JSON-friendly numbers (no arrays)."""
        return {
            "ratio": self.ratio,
            "sup_norm_Q1_minus_Q2": float(np.abs(self.Q1 - self.Q2).max()),
            "evaluations": self.evaluations,
            "rounding": self.rounding,
            **self.description,
        }


def _direction(
    grid: FloatArray, S: int, kind: str, omega: float, phase: FloatArray, signs: FloatArray
) -> FloatArray:
    if kind == "constant":
        return np.repeat(signs[:, None], grid.size, axis=1)
    return signs[:, None] * np.sin(omega * grid[None, :] + phase[:, None])


def search_modulus(
    operator: GDCOperator,
    *,
    seed: int = 0,
    n_restarts: int = 24,
    n_local: int = 24,
    q_scale: float = 1.0,
    delta_range: tuple[float, float] = (1e-9, 1.0),
) -> ModulusWitness:
    """Seeded search for the pair ``Q1, Q2`` that maximises :func:`pair_ratio`.

    Each restart draws a base ``Q1`` (zero, constant, uniform noise or a smooth random
    table of scale ``q_scale``) and a difference ``Q2 - Q1 = delta d`` with ``d`` a constant
    shift or ``sin(omega a + phase)`` per state with random signs (ERRATA.md item 6: high ``omega``
    moves ``kappa`` by ``O(delta omega^2)`` while ``||Q1 - Q2|| = delta``); ``omega`` is
    log-uniform up to the grid's Nyquist frequency and ``delta`` log-uniform in
    ``delta_range``. The best restart is then refined by a local random search on
    ``(log delta, log omega, phase)``.

    Example:
        >>> import numpy as np
        >>> grid = np.linspace(-1, 1, 21)
        >>> P = np.full((2, 21, 2), 0.5)
        >>> op = GDCOperator(P, np.ones((2, 21)), 0.9, grid, fixed_sigma=np.zeros((2, 21)))
        >>> round(search_modulus(op, n_restarts=4, n_local=2).ratio, 6)
        0.9
    """
    rng = np.random.default_rng(seed)
    S, n = operator.shape
    grid = operator.mollifier.grid
    omega_max = math.pi / operator.mollifier.h
    lo, hi = math.log(delta_range[0]), math.log(delta_range[1])
    best: tuple[float, FloatArray, FloatArray, dict[str, Any]] | None = None
    evaluations = 0

    def evaluate(q1: FloatArray, params: dict[str, Any]) -> tuple[float, FloatArray]:
        nonlocal evaluations
        d = _direction(grid, S, params["kind"], params["omega"], params["phase"], params["signs"])
        q2 = q1 + math.exp(params["log_delta"]) * d
        evaluations += 1
        r = pair_ratio(operator, q1, q2)
        return (-math.inf if math.isnan(r) else r), q2

    for restart in range(n_restarts):
        base = ("zero", "constant", "noise", "smooth")[restart % 4]
        if base == "zero":
            q1 = np.zeros((S, n))
        elif base == "constant":
            q1 = np.full((S, n), rng.uniform(-q_scale, q_scale))
        elif base == "noise":
            q1 = rng.uniform(-q_scale, q_scale, size=(S, n))
        else:
            w = rng.uniform(0.5, 6.0, size=(S, 1))
            q1 = q_scale * np.sin(w * grid[None, :] + rng.uniform(0, 2 * math.pi, size=(S, 1)))
        params = {
            "kind": "constant" if rng.random() < 0.2 else "sine",
            "omega": math.exp(rng.uniform(0.0, math.log(omega_max))),
            "phase": rng.uniform(0, 2 * math.pi, size=S),
            "signs": rng.choice([-1.0, 1.0], size=S) * (rng.random(S) < 0.8 if S > 1 else 1.0),
            "log_delta": rng.uniform(lo, hi),
        }
        if not np.any(params["signs"]):
            params["signs"][rng.integers(S)] = 1.0
        r, q2 = evaluate(q1, params)
        if best is None or r > best[0]:
            best = (r, q1, q2, {"base": base, **params})
    assert best is not None  # n_restarts >= 1 is checked by the loop range
    r_best, q1, q2, params = best
    for _ in range(n_local):
        trial = dict(params)
        trial["log_delta"] = float(np.clip(params["log_delta"] + rng.normal(0, 1.0), lo, hi))
        trial["omega"] = float(
            np.clip(params["omega"] * math.exp(rng.normal(0, 0.3)), 1e-3, omega_max)
        )
        trial["phase"] = params["phase"] + rng.normal(0, 0.3, size=S)
        r, q2_trial = evaluate(q1, trial)
        if r > r_best:
            r_best, q2, params = r, q2_trial, trial
    desc = {
        "base": params["base"],
        "direction": params["kind"],
        "omega": float(params["omega"]),
        "delta": float(math.exp(params["log_delta"])),
    }
    scale = float(np.abs(operator(q1)).max() + np.abs(q1).max() + 1.0)
    rounding = 16.0 * np.finfo(np.float64).eps * scale / float(np.abs(q1 - q2).max())
    return ModulusWitness(float(r_best), q1, q2, evaluations, desc, rounding)


# --------------------------------------------------------------------------- lag
@dataclass(frozen=True)
class LaggedMap:
    """``T(x) = rho x - (b/2) sign(x)`` on ``R`` (``sign(0) = +1``).

    It satisfies ``|T x - T y| <= rho |x - y| + b`` for all ``x, y`` and has **no fixed
    point**: ``T(x) - x = -(1 - rho) x - b/2 < 0`` for ``x >= 0`` and ``> 0`` for ``x < 0``.
    Its iterates settle on the 2-cycle ``+-b / (2 (1 + rho))``.
    """

    rho: float
    b: float

    def __call__(self, x: ArrayLike) -> FloatArray:
        x = np.asarray(x, dtype=np.float64)
        return self.rho * x - 0.5 * self.b * np.where(x >= 0, 1.0, -1.0)

    def residual(self, x: ArrayLike) -> FloatArray:
        """``T(x) - x``; never zero."""
        return self(x) - np.asarray(x, dtype=np.float64)

    def two_cycle(self) -> tuple[float, float]:
        """The attracting 2-cycle ``(x, T(x))`` with ``x = b / (2 (1 + rho))``."""
        x = 0.5 * self.b / (1.0 + self.rho)
        return x, float(self(x))


def lagged_map_without_fixed_point(rho: float, b: float) -> LaggedMap:
    """A map with ``|T x - T y| <= rho |x - y| + b`` and no fixed point (see :class:`LaggedMap`).

    Example:
        >>> T = lagged_map_without_fixed_point(0.5, 0.1)
        >>> x, y = T.two_cycle()
        >>> bool(np.isclose(float(T(y)), x))
        True
    """
    if not (0.0 <= rho < 1.0):
        raise ValueError(f"rho must lie in [0, 1), received {rho!r}")
    _finite_positive("b", b)
    return LaggedMap(float(rho), float(b))


def inexact_iteration(
    T: Callable[[FloatArray], FloatArray], Q0: ArrayLike, errors: Sequence[ArrayLike]
) -> list[FloatArray]:
    """Iterates ``Q_{k+1} = T(Q_k) + e_k``; returns ``[Q_0, ..., Q_K]``."""
    qs = [np.asarray(Q0, dtype=np.float64)]
    for e in errors:
        qs.append(T(qs[-1]) + np.asarray(e, dtype=np.float64))
    return qs


def inexact_iteration_bound(
    rho: float, b: float, k: int, e0: float, *, sharp: bool = True
) -> float:
    """``rho^k e0 + b (1 - rho^k) / (1 - rho)`` (or ``+ b / (1 - rho)`` with ``sharp=False``).

    Bounds ``||Q_k - Q*||_inf`` for ``Q_{j+1} = T Q_j + e_j`` with ``T`` a ``rho``-contraction,
    ``Q*`` its fixed point, ``||e_j|| <= b`` and ``e0 = ||Q_0 - Q*||``. Equality holds for
    ``T(x) = rho x`` with ``e_j = b`` and ``Q_0 = e0 >= 0``.

    Example:
        >>> inexact_iteration_bound(0.5, 1.0, 2, 4.0)
        2.5
    """
    if not (0.0 <= rho < 1.0):
        raise ValueError(f"rho must lie in [0, 1), received {rho!r}")
    if k < 0:
        raise ValueError(f"k must be >= 0, received {k!r}")
    tail = b * (1.0 - rho**k) / (1.0 - rho) if sharp else b / (1.0 - rho)
    return float(rho**k * e0 + tail)


# --------------------------------------------------------------------------- findings
@dataclass
class Theorem33Findings:
    """What :func:`theorem33_counterexample` found (see its docstring)."""

    settings: dict[str, Any]
    L_kappa: float
    L_kappa_continuum: float
    printed_rho: float
    eps_needed: float
    witness: ModulusWitness
    fixed_sigma_max_ratio: float
    fixed_sigma_rounding: float
    fixed_sigma_ratio_constant_shift: float
    lag_two_cycle: tuple[float, float]
    lag_bound_max_excess: float
    inexact_max_excess: float
    inexact_tightness_gap: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        return {
            "settings": self.settings,
            "L_kappa": self.L_kappa,
            "L_kappa_continuum": self.L_kappa_continuum,
            "printed_rho_at_tau0": self.printed_rho,
            "eps_needed_for_rho_below_1": self.eps_needed,
            "witness": self.witness.summary(),
            "fixed_sigma_max_ratio": self.fixed_sigma_max_ratio,
            "fixed_sigma_rounding": self.fixed_sigma_rounding,
            "fixed_sigma_ratio_constant_shift": self.fixed_sigma_ratio_constant_shift,
            "lag_two_cycle": list(self.lag_two_cycle),
            "lag_bound_max_excess": self.lag_bound_max_excess,
            "inexact_max_excess": self.inexact_max_excess,
            "inexact_tightness_gap": self.inexact_tightness_gap,
        }


def random_mdp(
    n_states: int, grid: ArrayLike, rng: np.random.Generator, reward_scale: float = 1.0
) -> tuple[FloatArray, FloatArray]:
    """``(P, R)``: Dirichlet transitions and uniform rewards in ``[-reward_scale, reward_scale]``."""
    n = int(np.asarray(grid).size)
    P = rng.dirichlet(np.ones(n_states), size=(n_states, n))
    R = rng.uniform(-reward_scale, reward_scale, size=(n_states, n))
    return P, R


def theorem33_counterexample(
    *,
    gamma: float = 0.99,
    k: float = 1.0,
    c: float = 1.0,
    eps: float = 1e-3,
    eps_scale: float = 1.0 / math.sqrt(3.0),
    n_states: int = 3,
    points_per_eps: float = 2.0,
    reward_scale: float = 1.0,
    C_tau_tau: float = 0.0,
    seed: int = 0,
    n_restarts: int = 24,
    n_local: int = 24,
) -> Theorem33Findings:
    """Check Theorem 3.3 at the source's settings on a random finite MDP.

    Settings: ``gamma = 0.99``, ``k = 1`` (Table 9; ``k = 5, c = 0.5`` for Table 10),
    ``eps = 1e-3`` times the feature std of a uniform action on ``[-1, 1]``
    (``1/sqrt(3)``), rewards uniform in ``[-1, 1]``, action grid ``[-1, 1]`` with
    ``points_per_eps`` points per bandwidth. Findings:

    (a) the exact ``L_kappa`` and the printed ``rho = gamma + k/4 L_kappa ||R||_inf + C_tau tau``
        (even at ``tau = 0`` it is far above 1), and the bandwidth that condition (3.2) needs;
    (b) a pair found by :func:`search_modulus` with ratio ``> 1``: not a contraction;
    (c) with ``sigma`` frozen at ``sigma(Q1)`` the search never exceeds ``gamma`` and a
        constant shift attains it;
    (d) the additive lag: a map obeying ``|Tx - Ty| <= rho|x-y| + b`` without fixed point,
        and the inexact-iteration bound checked (with its equality case) on random instances.
    """
    rng = np.random.default_rng(seed)
    eps_abs = eps * eps_scale
    h = eps_abs / points_per_eps
    n = round(2.0 / h) + 1
    grid = np.linspace(-1.0, 1.0, n)
    P, R = random_mdp(n_states, grid, rng, reward_scale)
    op = GDCOperator(P, R, gamma, grid, k=k, c=c, eps=eps_abs)
    L = op.L_kappa()
    R_inf = float(np.abs(R).max())
    printed_rho = gamma + k / 4.0 * L * R_inf + C_tau_tau
    witness = search_modulus(op, seed=seed, n_restarts=n_restarts, n_local=n_local)

    frozen = op.with_fixed_sigma(op.sigma(witness.Q1))
    fixed = search_modulus(
        frozen, seed=seed + 1, n_restarts=max(4, n_restarts // 2), n_local=n_local // 2
    )
    shift_ratio = pair_ratio(frozen, witness.Q1, witness.Q1 + 1e-3)

    rho_lag, b_lag = gamma, 0.1
    T = lagged_map_without_fixed_point(rho_lag, b_lag)
    xs = rng.uniform(-1, 1, size=(2, 2000))
    lag_excess = float(
        np.max(np.abs(T(xs[0]) - T(xs[1])) - rho_lag * np.abs(xs[0] - xs[1]) - b_lag)
    )

    # Inexact iteration on a fixed-sigma Bellman operator (a gamma-contraction).
    rho, b, K = 0.9, 0.05, 60
    small = np.linspace(-1, 1, 9)
    P2, R2 = random_mdp(3, small, rng)
    Tc = GDCOperator(P2, R2, rho, small, fixed_sigma=np.full((3, 9), 0.5))
    q_star = np.zeros((3, 9))
    for _ in range(2000):
        q_star = Tc(q_star)
    q0 = rng.normal(size=(3, 9))
    errs = [rng.uniform(-b, b, size=(3, 9)) for _ in range(K)]
    qs = inexact_iteration(Tc, q0, errs)
    e0 = float(np.abs(q0 - q_star).max())
    excess = max(
        float(np.abs(q - q_star).max()) - inexact_iteration_bound(rho, b, j, e0)
        for j, q in enumerate(qs)
    )
    line = inexact_iteration(lambda x: rho * x, np.array([e0]), [np.array([b])] * K)
    gap = max(abs(float(x[0]) - inexact_iteration_bound(rho, b, j, e0)) for j, x in enumerate(line))

    return Theorem33Findings(
        settings={
            "gamma": gamma,
            "k": k,
            "c": c,
            "eps": eps,
            "eps_abs": eps_abs,
            "grid_points": n,
            "n_states": n_states,
            "R_inf": R_inf,
            "R_pos_inf": float(op.R_pos.max()),
            "seed": seed,
        },
        L_kappa=L,
        L_kappa_continuum=L_kappa_continuum(eps_abs, c),
        printed_rho=printed_rho,
        eps_needed=eps_needed_for_contraction(gamma, k, c, float(op.R_pos.max()), C_tau_tau),
        witness=witness,
        fixed_sigma_max_ratio=fixed.ratio,
        fixed_sigma_rounding=fixed.rounding,
        fixed_sigma_ratio_constant_shift=shift_ratio,
        lag_two_cycle=T.two_cycle(),
        lag_bound_max_excess=lag_excess,
        inexact_max_excess=excess,
        inexact_tightness_gap=gap,
    )


# --------------------------------------------------------------------------- App. K margin
@dataclass
class ContractionMargin:
    """App. K's margin ``1 - [gamma + k/4 L_kappa ||R|| + C_tau tau]``, computed two ways.

    Attributes:
        perturbation_L: ``max |kappa' - kappa| / max |Q' - Q|`` over small random critic
            perturbations on the batch (App. K's estimate). An *estimate*: parameter
            perturbations change ``Q`` smoothly, so it sits far below the sup-norm constant
            (an optimistic margin), and it is not a bound of any kind.
        certified_L: a certified sup-norm Lipschitz constant of ``Q -> kappa_eps`` for the
            exactly mollified risk (:func:`L_kappa_continuum` at the smallest absolute
            bandwidth); ``inf`` without a mollifier (no constant exists, ERRATA.md item 6) and for
            ``grad_norm="squared"`` (quadratic in ``Q``, no global constant).
        perturbation_margin, certified_margin: the two margins; ``certified <= perturbation``
            whenever ``certified_L >= perturbation_L``.
        n_nonfinite: perturbations whose risk was not finite (skipped, counted).
    """

    perturbation_L: float
    certified_L: float
    perturbation_margin: float
    certified_margin: float
    eps_abs: float
    n_perturbations: int
    n_nonfinite: int
    notes: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly copy."""
        return dict(self.__dict__)


def _exact_kappa(
    critic: Any, obs: Any, actions: Any, c: float, delta: float, use_gradient: bool
) -> Any:
    """``||grad_a Q|| + c max(0, -(lambda_min - delta))`` by autodiff (no mollifier)."""
    import torch
    from torch.func import grad, hessian, vmap

    def q_one(a: Any, o: Any) -> Any:
        return critic(o.unsqueeze(0), a.unsqueeze(0)).reshape(())

    g = vmap(grad(q_one))(actions, obs)
    H = vmap(hessian(q_one))(actions, obs)
    lam = torch.linalg.eigvalsh(0.5 * (H + H.transpose(-1, -2)))[..., 0]
    kappa = c * torch.clamp(-(lam - delta), min=0.0)
    if use_gradient:
        kappa = kappa + torch.linalg.vector_norm(g, dim=-1)
    return kappa


def risk_kappa(
    critic: Any, obs: Any, actions: Any, config: Any, feature_std: Any = None, seed: int = 0
) -> Any:
    """``kappa`` of ``critic`` on a batch.

    Uses :func:`gdc_wrappers.geometric_risk` with a generator seeded by ``seed`` (so that
    two critics compared with the same seed see the same Monte-Carlo samples); falls back
    to exact autodiff derivatives for ``mollifier="none"`` when that module is missing.
    """
    import torch

    try:
        from gdc_wrappers.risk import geometric_risk
    except ImportError:
        if config.mollifier != "none":
            raise
        return _exact_kappa(critic, obs, actions, config.c, config.delta, config.use_gradient)
    gen = torch.Generator().manual_seed(seed)
    return geometric_risk(
        critic, obs, actions, config, feature_std=feature_std, generator=gen
    ).kappa


def contraction_margin(
    critic: Any,
    config: Any,
    obs: Any,
    actions: Any,
    gamma: float,
    R_inf: float,
    tau: float = 0.0,
    C_tau: float = 1.0,
    *,
    feature_std: Any = None,
    n_perturbations: int = 8,
    perturb_scale: float = 1e-3,
    seed: int = 0,
) -> ContractionMargin:
    """App. K's contraction margin with a perturbation estimate and a certified ``L_kappa``.

    ``critic`` is a ``torch.nn.Module`` called as ``critic(obs, actions)``; each
    perturbation adds Gaussian noise of relative size ``perturb_scale`` (times each
    parameter tensor's RMS) to a copy. The certified constant needs no critic at all:
    it is a property of the mollifier (``sqrt(2/pi)/eps + c 4 phi(1)/eps^2``), which is why it
    is so large at ``eps = 1e-3``. It bounds the *exactly* mollified risk; the Monte-Carlo
    estimators in :mod:`gdc_wrappers.mollifier` are approximations of it.

    Example:
        >>> import torch
        >>> from gdc_wrappers.config import GDCConfig
        >>> net = torch.nn.Sequential(torch.nn.Linear(3, 8), torch.nn.Tanh(), torch.nn.Linear(8, 1))
        >>> class Q(torch.nn.Module):
        ...     def __init__(self):
        ...         super().__init__()
        ...         self.net = net
        ...     def forward(self, o, a):
        ...         return self.net(torch.cat([o, a], -1)).squeeze(-1)
        >>> m = contraction_margin(Q(), GDCConfig(), torch.zeros(4, 1), torch.zeros(4, 2), 0.99, 1.0)
        >>> m.certified_margin <= m.perturbation_margin
        True
    """
    import copy

    import torch

    if not isinstance(critic, torch.nn.Module):
        raise TypeError(
            f"critic must be a torch.nn.Module called as critic(obs, actions), received {type(critic).__name__}"
        )
    if n_perturbations < 1:
        raise ValueError(f"n_perturbations must be >= 1, received {n_perturbations!r}")
    _finite_positive("perturb_scale", perturb_scale)
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        q0 = critic(obs, actions).reshape(-1)
    k0 = risk_kappa(critic, obs, actions, config, feature_std, seed).detach().reshape(-1)
    ratios: list[float] = []
    n_bad = 0
    for _ in range(n_perturbations):
        other = copy.deepcopy(critic)
        with torch.no_grad():
            for p in other.parameters():
                rms = p.detach().pow(2).mean().sqrt().clamp_min(1e-12)
                p.add_(perturb_scale * rms * torch.randn(p.shape, generator=gen, dtype=p.dtype))
            q1 = other(obs, actions).reshape(-1)
        k1 = risk_kappa(other, obs, actions, config, feature_std, seed).detach().reshape(-1)
        dq = float((q1 - q0).abs().max())
        dk = float((k1 - k0).abs().max())
        if not (math.isfinite(dq) and math.isfinite(dk)) or dq == 0.0:
            n_bad += 1
            continue
        ratios.append(dk / dq)
    L_pert = max(ratios) if ratios else math.inf  # no usable estimate: the cautious side

    if config.eps_scale == "feature_std" and feature_std is not None:
        eps_abs = float(config.eps * float(np.min(np.asarray(feature_std, dtype=np.float64))))
    else:
        eps_abs = float(config.eps)
    notes = "certified: exactly mollified kappa, L = sqrt(2/pi)/eps + c 4 phi(1)/eps^2"
    if config.mollifier == "none":
        L_cert, notes = (
            math.inf,
            "no mollifier: no sup-norm Lipschitz constant of Q -> kappa exists",
        )
    elif config.grad_norm == "squared":
        L_cert, notes = math.inf, "squared gradient norm is quadratic in Q: no global constant"
    else:
        L_cert = (
            GAUSS_D1_L1 / eps_abs if config.use_gradient else 0.0
        ) + config.c * GAUSS_D2_L1 / eps_abs**2
    base = gamma + C_tau * tau
    slope = config.k / 4.0 * R_inf
    return ContractionMargin(
        perturbation_L=float(L_pert),
        certified_L=float(L_cert),
        perturbation_margin=float(1.0 - (base + slope * L_pert)),
        certified_margin=float(1.0 - (base + slope * L_cert)),
        eps_abs=eps_abs,
        n_perturbations=n_perturbations,
        n_nonfinite=n_bad,
        notes=notes,
    )
