"""Lemma 3.1: the Gaussian-mollified risk is Lipschitz in Q (sup norm); without it, not.

Theorem 3.3's proof (eq. A.6 / E.1) uses Lemma 3.1 as ``|kappa(Q1) - kappa(Q2)| <= L_kappa
||Q1 - Q2||_inf``: Lipschitz continuity of the map ``Q -> kappa`` in the sup norm. This module
checks that reading, for the exactly mollified risk in one action dimension.

Contents:
    * :class:`ActionMollifier` - discrete Gaussian mollifier on a uniform 1-D action grid
      with exact derivative-of-Gaussian kernels (the discretised operator of the
      finite-MDP checks).
    * :func:`L_kappa_mollified` - the exact sup-norm Lipschitz constant of ``Q -> kappa`` for
      that discrete mollifier.
    * :func:`L_kappa_continuum_exact` - the exact constant of the *continuous* Gaussian
      mollifier, in closed form: ``(2/eps^2) [F(x_-) - F(x_+)]`` with
      ``F(x) = (eps - c x) phi(x)`` and ``x_+- = (eps +- sqrt(eps^2 + 4 c^2)) / (2 c)``.
    * :func:`L_kappa_continuum` - its simple upper bound ``sqrt(2/pi)/eps + c 4 phi(1)/eps^2``
      (valid in any action dimension).
    * :func:`discretisation_gap` - discrete against continuum constant: the discrete
      "certified" constant certifies the discretised operator only.
    * :func:`smoothed_sine_ratio` - closed form of ``||kappa_eps(delta sin(omega a))|| / delta``
      in the continuum (``E[sin(omega (a + eps u))] = sin(omega a) exp(-omega^2 eps^2 / 2)``).
    * :func:`sine_probe` - the same ratio with the discrete mollifier or with exact
      derivatives (no mollifier: the ratio grows like ``c omega^2``, so no constant exists).
    * :func:`finite_positive` - the argument check of this module and of the Theorem 3.3
      modules.

The risk is ``kappa = |Q_eps'| + c max(0, -Q_eps'')`` (eq. 2.1 with the l2 gradient norm, one
action dimension). ``kappa`` is piecewise linear in ``Q``; its Lipschitz constant is
``max_+- || phi_eps' +- c phi_eps'' ||_1`` (both signs agree by symmetry), and
``int |eps phi'(x) + c phi''(x)| dx = int |c x^2 - eps x - c| phi(x) dx`` has the antiderivative
``(eps - c x) phi(x)`` on each sign interval, which gives the closed form above.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "ActionMollifier",
    "L_kappa_continuum",
    "L_kappa_continuum_exact",
    "L_kappa_mollified",
    "discretisation_gap",
    "finite_positive",
    "sine_probe",
    "smoothed_sine_ratio",
]

#: ``int |phi'| = sqrt(2/pi)`` for the standard normal density ``phi``.
GAUSS_D1_L1 = math.sqrt(2.0 / math.pi)


#: ``int |phi''| = int |x^2 - 1| phi(x) dx = 4 phi(1)``.
GAUSS_D2_L1 = 4.0 * math.exp(-0.5) / math.sqrt(2.0 * math.pi)


FloatArray = NDArray[np.float64]


def finite_positive(name: str, value: Any, strict: bool = True) -> float:
    """``value`` as a float, checked to be a finite real number ``> 0`` (``>= 0`` unless
    ``strict``); ``TypeError``/``ValueError`` naming ``name`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise TypeError(f"{name} must be a real number, received {value!r}")
    v = float(value)
    if not math.isfinite(v) or (v <= 0 if strict else v < 0):
        bound = "> 0" if strict else ">= 0"
        raise ValueError(f"{name} must be a finite number {bound}, received {value!r}")
    return v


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
        self.eps = finite_positive("eps", eps)
        self.truncate = finite_positive("truncate", truncate)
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
    c = finite_positive("c", c, strict=False)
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
    eps = finite_positive("eps", eps)
    c = finite_positive("c", c, strict=False)
    return GAUSS_D1_L1 / eps + c * GAUSS_D2_L1 / eps**2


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
    c = finite_positive("c", c, strict=False)
    delta = finite_positive("delta", delta)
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


def _phi(x: float) -> float:
    return math.exp(-0.5 * x * x) / math.sqrt(2.0 * math.pi)


def L_kappa_continuum_exact(eps: float, c: float, use_gradient: bool = True) -> float:
    """Exact sup-norm Lipschitz constant of ``Q -> kappa_eps`` for the continuous Gaussian (1-D).

    ``int |phi_eps' + c phi_eps''| = (1/eps^2) int |c x^2 - eps x - c| phi(x) dx``
    ``= (2/eps^2) [F(x_-) - F(x_+)]``, ``F(x) = (eps - c x) phi(x)``, ``x_+- =
    (eps +- sqrt(eps^2 + 4 c^2)) / (2 c)``; ``sqrt(2/pi)/eps`` when ``c = 0``;
    ``c 4 phi(1) / eps^2`` without the gradient term. It lies between
    ``c 4 phi(1)/eps^2`` and :func:`L_kappa_continuum`.

    Example:
        >>> round(L_kappa_continuum_exact(1.0, 0.0), 12) == round(math.sqrt(2 / math.pi), 12)
        True
        >>> L_kappa_continuum_exact(0.1, 1.0) <= L_kappa_continuum(0.1, 1.0)
        True
    """
    eps = finite_positive("eps", eps)
    c = finite_positive("c", c, strict=False)
    if not use_gradient:
        return c * GAUSS_D2_L1 / eps**2
    if c == 0.0:
        return GAUSS_D1_L1 / eps
    root = math.sqrt(eps * eps + 4.0 * c * c)
    x_lo, x_hi = (eps - root) / (2.0 * c), (eps + root) / (2.0 * c)

    def F(x: float) -> float:
        return (eps - c * x) * _phi(x)

    return 2.0 * (F(x_lo) - F(x_hi)) / eps**2


def discretisation_gap(
    eps: float, c: float, grid: ArrayLike, truncate: float = 4.0
) -> dict[str, float]:
    """The discrete constant of :func:`L_kappa_mollified` beside the continuum one.

    Returns ``{"discrete", "continuum", "relative_gap"}`` with
    ``relative_gap = (continuum - discrete) / continuum`` (positive: the discrete operator's
    constant is below the continuum one, so a modulus certified for the grid is not a bound
    for the continuous operator).
    """
    disc = L_kappa_mollified(eps, c, grid, truncate)
    cont = L_kappa_continuum_exact(eps, c)
    return {"discrete": disc, "continuum": cont, "relative_gap": (cont - disc) / cont}


def smoothed_sine_ratio(omega: float, eps: float, c: float) -> float:
    """``sup_a |kappa_eps(delta sin(omega .))(a)| / delta`` for the continuous Gaussian (closed form).

    ``(delta sin(omega .))_eps = delta exp(-omega^2 eps^2 / 2) sin(omega a)``, so
    ``kappa_eps / delta = exp(-omega^2 eps^2/2) (omega |cos| + c omega^2 max(0, sin))``, whose
    supremum over ``a`` is ``omega sqrt(1 + c^2 omega^2) exp(-omega^2 eps^2 / 2)``. Since
    ``kappa_eps(0) = 0`` it is a lower bound of :func:`L_kappa_continuum_exact` for every
    ``omega``, and without the mollifier (``eps = 0``) it grows without bound.

    Example:
        >>> round(smoothed_sine_ratio(10.0, 0.0, 1.0), 6)  # no mollifier: ~ c omega^2
        100.498756
    """
    if not (math.isfinite(omega) and omega >= 0):
        raise ValueError(f"omega must be a finite number >= 0, received {omega!r}")
    eps = finite_positive("eps", eps, strict=False)
    c = finite_positive("c", c, strict=False)
    return omega * math.sqrt(1.0 + (c * omega) ** 2) * math.exp(-0.5 * (omega * eps) ** 2)
