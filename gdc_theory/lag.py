"""Theorem 3.3's lag term: an additive ``C_tau tau`` gives no contraction; inexact iteration does.

The proof of Theorem 3.3 (App. E.3) ends with
``||T Q1 - T Q2||_inf <= (gamma + k/4 L_kappa ||R||_inf) ||Q1 - Q2||_inf + C_tau tau`` and
concludes: "With ``rho := gamma + k/4 L_kappa ||R||_inf + C_tau tau``, if ``rho < 1`` then T is
a contraction. By Banach's fixed-point theorem, the fixed point is unique and iterates
converge." The inference is false: a bound ``|T x - T y| <= r |x - y| + b`` with ``r + b < 1``
does not make ``T`` a contraction, and such a map can lack a fixed point
(:func:`lag_witness`). What holds for ``Q_{k+1} = T Q_k + e_k`` with ``T`` an ``r``-contraction
and ``||e_k|| <= b`` is the inexact-iteration bound (:func:`inexact_iteration_bound`).

Contents:
    * :class:`LaggedMap`, :func:`lagged_map_without_fixed_point` - ``T(x) = r x - (b/2) sign(x)``.
    * :func:`lag_witness` -> :class:`LagWitness` - the map checked against the hypothesis
      (``r + b < 1``, the bound on sampled pairs and at the worst pair ``x = 0, y = 0-``) and
      against the conclusion (the sign of ``T(x) - x`` on both half-lines, from the map itself).
    * :func:`inexact_iteration`, :func:`inexact_iteration_bound` - the statement that holds.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from gdc_theory.mollified_risk import FloatArray, finite_positive

__all__ = [
    "LagWitness",
    "LaggedMap",
    "inexact_iteration",
    "inexact_iteration_bound",
    "inexact_iteration_check",
    "lag_witness",
    "lagged_map_without_fixed_point",
]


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
    finite_positive("b", b)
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


@dataclass(frozen=True)
class LagWitness:
    """What :func:`lag_witness` found: hypothesis and conclusion of E.3's last step, checked."""

    rho: float
    b: float
    hypothesis_rho_plus_b: float
    hypothesis_met: bool
    bound_max_excess: float
    residual_at_zero: float
    residual_below_zero: float
    residual_slope: float
    has_fixed_point: bool
    two_cycle: tuple[float, float]
    is_contraction_ratio: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly copy."""
        return dict(self.__dict__)


def lag_witness(
    rho: float = 0.5, b: float = 0.1, *, seed: int = 0, n_pairs: int = 4000
) -> LagWitness:
    """Check ``T(x) = rho x - (b/2) sign(x)`` against E.3's hypothesis and conclusion.

    Hypothesis: ``|T x - T y| <= rho |x - y| + b`` for all ``x, y`` (checked on ``n_pairs``
    seeded pairs and on the worst pair, straddling 0) and ``rho + b < 1`` (E.3's ``rho``
    includes ``C_tau tau = b``). Conclusion: a unique fixed point. ``T`` is affine with slope
    ``rho`` on each half-line, so ``T(x) - x`` is affine there with slope ``rho - 1 < 0``; its
    value at ``0`` (right piece) and its limit at ``0-`` (left piece) decide the sign on each
    whole half-line: negative at ``0`` means negative on ``[0, inf)``, positive at ``0-`` means
    positive on ``(-inf, 0)``, hence no zero anywhere. All three numbers are computed from the
    map. ``is_contraction_ratio`` is ``|T(0) - T(-h)| / h`` for a tiny ``h``: far above 1.

    Example:
        >>> w = lag_witness(0.5, 0.1)
        >>> w.hypothesis_met, w.has_fixed_point
        (True, False)
    """
    T = lagged_map_without_fixed_point(rho, b)
    rng = np.random.default_rng(seed)
    xs = rng.uniform(-1.0, 1.0, size=(2, n_pairs))
    h = 1e-12
    excess_pairs = np.abs(T(xs[0]) - T(xs[1])) - rho * np.abs(xs[0] - xs[1]) - b
    excess_edge = abs(float(T(0.0) - T(-h))) - rho * h - b
    excess = max(float(excess_pairs.max()), excess_edge)
    r0 = float(T.residual(0.0))
    r_left = float(T.residual(-h))
    slope = float(T.residual(1.0) - T.residual(0.0))
    slope_left = float(T.residual(-1.0) - T.residual(-2.0))
    decreasing = slope < 0 and slope_left < 0
    has_fp = not (decreasing and r0 < 0 and r_left > 0)
    return LagWitness(
        rho=float(rho),
        b=float(b),
        hypothesis_rho_plus_b=float(rho + b),
        hypothesis_met=bool(rho + b < 1.0 and excess <= 1e-12),
        bound_max_excess=excess,
        residual_at_zero=r0,
        residual_below_zero=r_left,
        residual_slope=slope,
        has_fixed_point=has_fp,
        two_cycle=T.two_cycle(),
        is_contraction_ratio=abs(float(T(0.0) - T(-h))) / h,
    )


def inexact_iteration_check(
    *, rho: float = 0.9, b: float = 0.05, n_iter: int = 60, seed: int = 0
) -> dict[str, float]:
    """The inexact-iteration bound on a random frozen-switch GDC operator (a ``rho``-contraction).

    Iterates ``Q_{j+1} = T Q_j + e_j`` with uniform errors in ``[-b, b]`` from a random start
    and returns the largest ``||Q_j - Q*|| - bound_j`` (``<= 0`` when the bound holds) and the
    largest gap of the equality case ``T(x) = rho x``, ``e_j = b`` (``0`` when attained).
    """
    from gdc_theory.contraction import GDCOperator, random_mdp

    rng = np.random.default_rng(seed)
    small = np.linspace(-1, 1, 9)
    P, R = random_mdp(3, small, rng)
    T = GDCOperator(P, R, rho, small, fixed_sigma=np.full((3, 9), 0.5))
    q_star = np.zeros((3, 9))
    for _ in range(5000):
        q_next = T(q_star)
        if np.abs(q_next - q_star).max() < 1e-15:
            break
        q_star = q_next
    q0 = rng.normal(size=(3, 9))
    errs = [rng.uniform(-b, b, size=(3, 9)) for _ in range(n_iter)]
    e0 = float(np.abs(q0 - q_star).max())
    excess = max(
        float(np.abs(q - q_star).max()) - inexact_iteration_bound(rho, b, j, e0)
        for j, q in enumerate(inexact_iteration(T, q0, errs))
    )
    line = inexact_iteration(lambda x: rho * x, np.array([e0]), [np.array([b])] * n_iter)
    gap = max(abs(float(x[0]) - inexact_iteration_bound(rho, b, j, e0)) for j, x in enumerate(line))
    return {"rho": rho, "b": b, "max_excess_over_bound": excess, "equality_case_gap": gap}
