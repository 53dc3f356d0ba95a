"""Exact constants behind the GDC bounds, derived with sympy.

Contents:

- :func:`activation_derivative_sup` / :func:`activation_derivative_info`:
  exact suprema (and infima) of ``act^(n)`` over the real line for tanh,
  sigmoid, softplus, SiLU, ReLU and identity, orders 1-3, with the points
  where they are attained.
- :func:`activation_slope_bounds`: the slope interval ``[inf act', sup act']``
  used by LipSDP (floats, rounded outward).
- :func:`sigmoid_max_slope`: ``max_x d/dx sigmoid(k x) = k/4``, derived.
- Gaussian moments: :func:`gaussian_abs_moment` (``E|u_1| = sqrt(2/pi)``),
  :func:`gaussian_norm_mean` (``E||u||`` for ``u ~ N(0, I_d)``),
  :func:`correlated_product_abs_moment` (``E|XY - c|`` for standard normals of
  correlation ``c``), :func:`mollified_hessian_norm_constant` and
  :func:`mollified_hessian_lipschitz_constant`.
- :func:`eig2x2`: closed-form eigenvalues of ``[[a, b], [b, c]]``.
- :func:`safety_margin_units`: a dimension check of Proposition 4.1 (eq. 4.1)
  as printed and of corrected forms.

Mollified-critic constants. For ``Q_eps = Q * N(0, eps^2 I)`` with ``Q``
``L_a``-Lipschitz in the action, Stein's identity gives
``grad Q_eps(a) = E[grad Q(a + eps u)]`` and
``H_eps(a) = E[grad Q(a + eps u) u^T] / eps``. Hence for unit ``v``
``||H_eps v|| <= L_a E|u.v| / eps = sqrt(2/pi) L_a / eps``; the constant is
sharp (``Q(a) = L_a |a_1|`` attains it at ``a = 0``). Differentiating once more,
``D_w H_eps(a) v = E[grad Q(a + eps u) ((u.v)(u.w) - v.w)] / eps^2``, so
``Lip(H_eps) <= L_a sup_{|v|=|w|=1} E|(u.v)(u.w) - v.w| / eps^2``. With
``c = v.w`` this is ``E|XY - c|`` for standard normals ``X, Y`` of correlation
``c``; Cauchy-Schwarz bounds it by ``sqrt(1 + c^2) <= sqrt(2)`` (the constant of
ERRATA.md, item 7), but the supremum over ``c`` is attained at ``c = +-1`` and
equals ``E|z^2 - 1| = 4 / sqrt(2 pi e) ~ 0.9679``. That sharper constant is
attained by ``Q(a) = L_a (a_1 - 2 clip(a_1, -eps, eps))`` at ``a = 0``, so
``sqrt(2)`` is valid but loose by a factor ~1.46.

Proposition 4.1's units. With ``[Q] = V``, ``[d] = L``, ``[t] = T``, the
printed denominator ``gamma ||B'|| + H_norm eps_p + C V_max tau_a`` adds
``L/T`` to ``V/(L T)``: no choice of units for ``C`` repairs that, and a
numerator in ``V`` over it is not ``L^2``. The corrected form
``d >= sqrt(2 (dQ_min + eta) / |lambda_min|) + V_max tau_a + eps_p`` is
consistent when ``eps_p`` is a *position* error of the predicted boundary
(``[eps_p] = L``); with Assumption 4.1's reading (a *velocity* error,
``[eps_p] = L/T``) its last term must be ``eps_p tau_a``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import mpmath
import numpy as np
import sympy as sp

__all__ = [
    "ACTIVATIONS",
    "UNIT_SYMBOLS",
    "ActivationSup",
    "UnitsCheck",
    "activation_derivative_info",
    "activation_derivative_sup",
    "activation_slope_bounds",
    "correlated_product_abs_moment",
    "eig2x2",
    "gaussian_abs_moment",
    "gaussian_norm_mean",
    "mollified_hessian_lipschitz_constant",
    "mollified_hessian_norm_constant",
    "safety_margin_units",
    "sigmoid_max_slope",
]

ACTIVATIONS: tuple[str, ...] = ("tanh", "sigmoid", "softplus", "silu", "relu", "identity")
_ORDERS = (1, 2, 3)
_X = sp.Symbol("x", real=True)
# Outside [-_TAIL, _TAIL] every derivative of order >= 1 of tanh, sigmoid,
# softplus and SiLU is within 1e-15 of its limit, so no extremum hides there.
_TAIL = 60.0
_DIGITS = 40


@dataclass(frozen=True)
class ActivationSup:
    """Extremes of ``act^(order)`` over the real line.

    Attributes:
        name, order: the activation and the derivative order.
        sup_abs: ``sup_x |act^(order)(x)|`` (``sympy.oo`` when unbounded).
        sup, inf: ``sup_x act^(order)(x)`` and ``inf_x act^(order)(x)``.
        argmax_abs: points where ``|act^(order)|`` reaches ``sup_abs``
            (empty when it is only a limit at infinity).
        critical_points: every critical point of ``act^(order)`` found, with
            the value there: ``(x, value, kind)`` where kind is ``"max"`` or
            ``"min"`` (of ``act^(order)``, not of its absolute value).
        exact: True when ``sup_abs`` is a closed form, False when it is a
            40-digit root found by ``mpmath.findroot``.
        note: how the value was obtained.
    """

    name: str
    order: int
    sup_abs: sp.Expr
    sup: sp.Expr
    inf: sp.Expr
    argmax_abs: tuple[sp.Expr, ...]
    critical_points: tuple[tuple[sp.Expr, sp.Expr, str], ...]
    exact: bool
    note: str


def _check_name_order(name: str, order: int) -> str:
    if not isinstance(name, str) or name.lower() not in ACTIVATIONS:
        raise ValueError(f"activation must be one of {ACTIVATIONS}. Received {name!r}")
    if isinstance(order, bool) or not isinstance(order, int) or order not in _ORDERS:
        raise ValueError(f"order must be one of {_ORDERS}. Received {order!r}")
    return name.lower()


def _polynomial_route(name: str, order: int) -> ActivationSup:
    """tanh and sigmoid derivatives are polynomials P(t) of t = act(x) on an open interval.

    Since ``t'(x) > 0``, critical points of ``act^(order)`` are the roots of
    ``P'(t)`` inside the interval, and the tails give the limits ``P`` at its ends.
    """
    t = sp.Symbol("t", real=True)
    if name == "tanh":
        dt, lo, hi, back = 1 - t**2, -1, 1, sp.atanh
    else:
        dt, lo, hi, back = t * (1 - t), 0, 1, (lambda s: sp.log(s / (1 - s)))
    poly = t  # act itself as a function of t
    for _ in range(order):
        poly = sp.expand(sp.diff(poly, t) * dt)
    roots = [
        r for r in sp.solve(sp.diff(poly, t), t) if r.is_real and float(lo) < float(r) < float(hi)
    ]
    points = [sp.simplify(back(r)) for r in roots]
    crit = []
    for r, p in zip(roots, points, strict=True):
        val = sp.radsimp(sp.simplify(poly.subs(t, r)))
        second = float(sp.diff(poly, t, 2).subs(t, r))
        crit.append((p, val, "max" if second < 0 else "min"))
    values = [c[1] for c in crit]
    limits = [poly.subs(t, lo), poly.subs(t, hi)]
    candidates = values + limits
    sup = max(candidates, key=float)
    inf = min(candidates, key=float)
    sup_abs = sp.radsimp(sp.simplify(max((sp.Abs(v) for v in candidates), key=float)))
    argmax = tuple(c[0] for c in crit if abs(float(sp.Abs(c[1])) - float(sup_abs)) < 1e-30)
    note = (
        f"{name}^({order}) = P({name}(x)) with P = {sp.factor(poly)}; exact roots of P' "
        f"in ({lo}, {hi}) and the tail limits {limits}."
    )
    return ActivationSup(
        name, order, sup_abs, sp.simplify(sup), sp.simplify(inf), argmax, tuple(crit), True, note
    )


def _numeric_route(name: str, order: int, expr: sp.Expr) -> ActivationSup:
    """Critical points of ``g = expr^(order)`` by sign changes of ``g'`` and ``mpmath.findroot``.

    A point where ``g'`` vanishes exactly (checked symbolically) is kept exact.
    """
    g = sp.diff(expr, _X, order)
    dg = sp.diff(g, _X)
    dg_float = sp.lambdify(_X, dg, "numpy")
    dg_mp = sp.lambdify(_X, dg, "mpmath")
    grid = np.linspace(-_TAIL, _TAIL, 24001)
    with np.errstate(over="ignore", invalid="ignore"):
        vals = np.asarray(dg_float(grid), dtype=float)
    roots: list[sp.Expr] = []
    with mpmath.workdps(_DIGITS + 10):
        for i in np.flatnonzero(np.sign(vals[:-1]) * np.sign(vals[1:]) <= 0):
            if vals[i + 1] == 0:
                continue  # counted as the left end of the next interval
            r = mpmath.findroot(
                dg_mp, (mpmath.mpf(grid[i]), mpmath.mpf(grid[i + 1])), solver="anderson"
            )
            roots.append(sp.Float(r, _DIGITS))
    points: list[sp.Expr] = []
    for r in roots:
        near = sp.nsimplify(r, tolerance=1e-30, rational=True)
        points.append(near if near.is_Rational and sp.simplify(dg.subs(_X, near)) == 0 else r)
    crit = []
    for p in points:
        val = g.subs(_X, p)
        val = sp.simplify(val) if p.is_Rational else sp.Float(sp.N(val, _DIGITS), _DIGITS)
        second = float(sp.N(sp.diff(dg, _X).subs(_X, p)))
        crit.append((p, val, "max" if second < 0 else "min"))
    limits = [sp.limit(g, _X, -sp.oo), sp.limit(g, _X, sp.oo)]
    candidates = [c[1] for c in crit] + limits
    sup = max(candidates, key=float)
    inf = min(candidates, key=float)
    sup_abs = max((sp.Abs(v) for v in candidates), key=float)
    argmax = tuple(c[0] for c in crit if abs(float(sp.Abs(c[1])) - float(sup_abs)) < 1e-30)
    exact = all(p.is_Rational for p in argmax) and bool(argmax)
    note = (
        f"critical points of {name}^({order}) from sign changes of its derivative on "
        f"[-{_TAIL:g}, {_TAIL:g}] refined by mpmath.findroot ({_DIGITS} digits); "
        f"tail limits {limits}."
    )
    return ActivationSup(
        name, order, sp.simplify(sup_abs), sup, inf, argmax, tuple(crit), exact, note
    )


@cache
def activation_derivative_info(name: str, order: int) -> ActivationSup:
    """Extremes of the ``order``-th derivative of an activation over the real line.

    tanh and sigmoid are handled exactly (their derivatives are polynomials in
    the activation itself); softplus' derivatives are sigmoid's shifted by one
    order; SiLU's critical points are roots of transcendental equations found
    with ``mpmath.findroot`` (e.g. ``SiLU'`` peaks where ``x tanh(x/2) = 2``); a
    critical point that is exactly rational (``x = 0`` for ``SiLU''``) is
    confirmed symbolically. ReLU's first derivative is bounded by 1, its second
    is a Dirac mass at 0, so orders >= 2 are unbounded (``sympy.oo``).

    Example:
        >>> activation_derivative_info("sigmoid", 2).sup_abs
        sqrt(3)/18
        >>> activation_derivative_info("silu", 2).argmax_abs
        (0,)
    """
    name = _check_name_order(name, order)
    if name == "relu":
        if order == 1:
            return ActivationSup(
                name,
                1,
                sp.Integer(1),
                sp.Integer(1),
                sp.Integer(0),
                (),
                (),
                True,
                "ReLU' is the step 1[x > 0]: values in {0, 1}.",
            )
        return ActivationSup(
            name,
            order,
            sp.oo,
            sp.oo,
            -sp.oo if order == 3 else sp.Integer(0),
            (),
            (),
            True,
            f"ReLU^({order}) is a distribution (derivative of a Dirac mass at 0 for "
            "order 3, the Dirac mass for order 2): not a bounded function. Use a "
            "mollifier (gdc_theory.lipschitz.mollified_bounds) or a smooth activation.",
        )
    if name == "identity":
        val = sp.Integer(1) if order == 1 else sp.Integer(0)
        return ActivationSup(
            name, order, val, val, val, (), (), True, "identity: constant derivative"
        )
    if name in ("tanh", "sigmoid"):
        return _polynomial_route(name, order)
    if name == "softplus":
        if order == 1:
            return ActivationSup(
                name,
                1,
                sp.Integer(1),
                sp.Integer(1),
                sp.Integer(0),
                (),
                (),
                True,
                "softplus' = sigmoid, increasing from 0 to 1: the supremum 1 is a limit "
                "at +infinity, not attained.",
            )
        inner = _polynomial_route("sigmoid", order - 1)
        return ActivationSup(
            name,
            order,
            inner.sup_abs,
            inner.sup,
            inner.inf,
            inner.argmax_abs,
            inner.critical_points,
            True,
            f"softplus^({order}) = sigmoid^({order - 1}); " + inner.note,
        )
    silu = _X / (1 + sp.exp(-_X))
    return _numeric_route(name, order, silu)


def activation_derivative_sup(name: str, order: int) -> sp.Expr:
    """``sup_x |act^(order)(x)|`` as a sympy number (``sympy.oo`` if unbounded).

    Example:
        >>> activation_derivative_sup("tanh", 2)
        4*sqrt(3)/9
        >>> activation_derivative_sup("relu", 2)
        oo
    """
    return activation_derivative_info(name, order).sup_abs


@cache
def activation_slope_bounds(name: str) -> tuple[float, float]:
    """``(inf act', sup act')`` as floats rounded outward (for slope-restricted LipSDP).

    Example:
        >>> activation_slope_bounds("sigmoid")
        (0.0, 0.25)
    """
    info = activation_derivative_info(name, 1)
    lo, hi = float(info.inf), float(info.sup)
    if sp.Rational(lo) != info.inf:
        lo = math.nextafter(lo, -math.inf)
    if sp.Rational(hi) != info.sup:
        hi = math.nextafter(hi, math.inf)
    return (lo, hi)


def sigmoid_max_slope(k: Any = None) -> sp.Expr:
    """``max_x d/dx sigmoid(k x)``, derived: ``k/4`` for ``k > 0`` (at ``x = 0``).

    ``k`` may be a number or a sympy expression; ``None`` uses a positive symbol.

    Example:
        >>> sigmoid_max_slope(5)
        5/4
    """
    ks = sp.Symbol("k", positive=True)
    if k is not None:
        kv = sp.sympify(k)
        if kv.is_number and not bool(kv > 0):
            raise ValueError(f"k must be positive. Received {k!r}")
    s = 1 / (1 + sp.exp(-ks * _X))
    slope = sp.diff(s, _X)
    crit = sp.solve(sp.diff(slope, _X), _X)
    # The slope is even in x and decays to 0 at +-infinity: the critical point is the max.
    best = sp.simplify(max((slope.subs(_X, c) for c in crit), key=lambda e: e.subs(ks, 1)))
    return best if k is None else sp.simplify(best.subs(ks, sp.sympify(k)))


def gaussian_abs_moment() -> sp.Expr:
    """``E|u_1|`` for ``u_1 ~ N(0, 1)``, by integration: ``sqrt(2/pi)``.

    Example:
        >>> gaussian_abs_moment()
        sqrt(2)/sqrt(pi)
    """
    z = sp.Symbol("z", real=True)
    return sp.simplify(
        2 * sp.integrate(z * sp.exp(-(z**2) / 2) / sp.sqrt(2 * sp.pi), (z, 0, sp.oo))
    )


def gaussian_norm_mean(d: Any) -> sp.Expr:
    """``E||u||`` for ``u ~ N(0, I_d)``: ``sqrt(2) Gamma((d+1)/2) / Gamma(d/2)``.

    Derived from the chi density ``r^(d-1) exp(-r^2/2) / (2^(d/2-1) Gamma(d/2))``.

    Example:
        >>> gaussian_norm_mean(1)
        sqrt(2)/sqrt(pi)
        >>> gaussian_norm_mean(2)
        sqrt(2)*sqrt(pi)/2
    """
    dv = sp.sympify(d)
    if dv.is_number and not (dv.is_integer and dv > 0):
        raise ValueError(f"d must be a positive integer. Received {d!r}")
    r = sp.Symbol("r", positive=True)
    ds = sp.Symbol("d", positive=True)
    density = r ** (ds - 1) * sp.exp(-(r**2) / 2) / (2 ** (ds / 2 - 1) * sp.gamma(ds / 2))
    mean = sp.integrate(r * density, (r, 0, sp.oo), conds="none")
    return sp.simplify(sp.gammasimp(mean.subs(ds, dv)))


def correlated_product_abs_moment(c: float) -> float:
    """``E|XY - c|`` for standard normals ``X, Y`` with correlation ``c`` (numeric quadrature).

    Given ``X = x``, ``XY - c ~ N(c (x^2 - 1), (1 - c^2) x^2)``, whose absolute
    mean is closed form; the outer integral is by ``mpmath.quad``. Its supremum
    over ``c`` in ``[-1, 1]`` is at ``c = +-1`` (``4 / sqrt(2 pi e)``).

    Example:
        >>> round(correlated_product_abs_moment(0.0), 6)  # E|X||Y| = 2/pi
        0.63662
    """
    if not -1.0 <= float(c) <= 1.0:
        raise ValueError(f"c must be a correlation in [-1, 1]. Received {c!r}")
    c = mpmath.mpf(float(c))
    s = mpmath.sqrt(1 - c * c)

    def inner(x: Any) -> Any:
        m = c * (x * x - 1)
        sd = s * abs(x)
        pdf = mpmath.npdf(x)
        if sd == 0:
            return abs(m) * pdf
        folded = sd * mpmath.sqrt(2 / mpmath.pi) * mpmath.exp(-(m * m) / (2 * sd * sd)) + m * (
            1 - 2 * mpmath.ncdf(-m / sd)
        )
        return folded * pdf

    return float(mpmath.quad(inner, [-mpmath.inf, -1, 0, 1, mpmath.inf]))


def mollified_hessian_norm_constant() -> sp.Expr:
    """Constant ``C`` in ``||H_eps|| <= C L_a / eps``: ``sup_{|v|=1} E|u.v| = sqrt(2/pi)`` (sharp).

    Example:
        >>> mollified_hessian_norm_constant()
        sqrt(2)/sqrt(pi)
    """
    return gaussian_abs_moment()


def mollified_hessian_lipschitz_constant(sharp: bool = True) -> sp.Expr:
    """Constant ``C`` in ``Lip(H_eps) <= C L_a / eps^2`` (operator norm).

    ``sharp=True`` returns ``E|z^2 - 1| = 4/sqrt(2 pi e)`` (integrated exactly),
    the supremum of ``E|(u.v)(u.w) - v.w|`` over unit ``v, w`` (reached at
    ``v = +-w``) and attained by ``Q(a) = L_a (a_1 - 2 clip(a_1, -eps, eps))``.
    ``sharp=False`` returns the Cauchy-Schwarz constant
    ``sup_c sqrt(1 + c^2) = sqrt(2)`` (the Cauchy-Schwarz constant): valid, ~1.46x loose.

    Example:
        >>> mollified_hessian_lipschitz_constant()
        2*sqrt(2)*exp(-1/2)/sqrt(pi)
        >>> mollified_hessian_lipschitz_constant(sharp=False)
        sqrt(2)
    """
    if not sharp:
        c = sp.Symbol("c", real=True)
        return sp.sqrt(sp.maximum(1 + c**2, c, sp.Interval(-1, 1)))
    z = sp.Symbol("z", real=True)
    phi = sp.exp(-(z**2) / 2) / sp.sqrt(2 * sp.pi)
    half = sp.integrate((1 - z**2) * phi, (z, 0, 1)) + sp.integrate((z**2 - 1) * phi, (z, 1, sp.oo))
    return sp.simplify(2 * half)


def eig2x2(a: Any, b: Any, c: Any) -> tuple[Any, Any]:
    """Eigenvalues ``(lambda_min, lambda_max)`` of the symmetric matrix ``[[a, b], [b, c]]``.

    ``(a + c)/2 -+ sqrt(((a - c)/2)^2 + b^2)``. With sympy inputs the result is
    symbolic; with real numbers it is a pair of floats (``lambda_min`` computed
    as ``det / lambda_max`` when that avoids cancellation).

    Example:
        >>> eig2x2(2.0, 1.0, 2.0)
        (1.0, 3.0)
    """
    if any(isinstance(x, sp.Basic) for x in (a, b, c)):
        m, r = (a + c) / 2, sp.sqrt(((a - c) / 2) ** 2 + b**2)
        return (m - r, m + r)
    try:
        a, b, c = float(a), float(b), float(c)
    except (TypeError, ValueError) as exc:
        raise TypeError(
            f"eig2x2 needs real numbers or sympy expressions. Received {(a, b, c)!r}"
        ) from exc
    m, r = 0.5 * (a + c), math.hypot(0.5 * (a - c), b)
    hi, lo = m + r, m - r
    det = a * c - b * b
    if m > 0 and hi != 0:
        lo = min(det / hi, hi)
    elif m < 0 and lo != 0:
        hi = max(det / lo, lo)
    return (lo, hi)


# --------------------------------------------------------------------------- units


@dataclass(frozen=True)
class UnitsCheck:
    """Result of a dimension check of one form of the safety-margin bound.

    Attributes:
        form: the statement checked (text).
        terms: each summand's name -> its dimension (a monomial in V, L, T).
        groups: each sum's name -> the dimensions of its summands.
        consistent: True when every sum adds like dimensions and both sides agree.
        problems: what does not agree, in words.
    """

    form: str
    terms: dict[str, sp.Expr]
    groups: dict[str, list[sp.Expr]] = field(default_factory=dict)
    consistent: bool = True
    problems: list[str] = field(default_factory=list)


_V, _L, _T = sp.symbols("V L T", positive=True)
#: The base dimensions of :func:`safety_margin_units`: value, length, time.
UNIT_SYMBOLS: dict[str, sp.Symbol] = {"V": _V, "L": _L, "T": _T}


def _same(a: sp.Expr, b: sp.Expr) -> bool:
    return sp.simplify(a / b) == 1


def _check_sum(name: str, terms: dict[str, sp.Expr], problems: list[str]) -> sp.Expr | None:
    dims = list(terms.values())
    ref = dims[0]
    ok = True
    for key, dim in terms.items():
        if not _same(dim, ref):
            problems.append(f"{name}: {key} has units {dim}, but {next(iter(terms))} has {ref}")
            ok = False
    return ref if ok else None


def safety_margin_units(eps_p_units: str = "both") -> dict[str, UnitsCheck]:
    """Dimension check of Proposition 4.1 as printed (eq. 4.1) and corrected forms.

    Units: ``[Q] = V`` (value), ``[d] = L`` (length), ``[t] = T`` (time);
    ``gamma`` is dimensionless, ``||B'||`` and ``V_max`` are speeds (``L/T``),
    ``tau_a`` is a time, ``H_norm`` (the source's ``L_{grad Q}``, Lipschitz constant of ``grad Q``) and
    ``lambda_min`` are curvatures (``V/L^2``), ``eta`` is a value. Assumption
    4.1 makes ``eps_p`` a velocity error (``L/T``); the corrected form in
    ERRATA.md, item 8, reads it as a position error (``L``). ``C_tau`` is left
    dimensionless in the printed form; its units cannot help, since the first
    two summands of the denominator already disagree.

    Returns a dict with keys ``"printed"``, ``"corrected"`` (``eps_p`` a length)
    and ``"corrected_velocity_error"`` (``eps_p`` a velocity: the term becomes
    ``eps_p tau_a``, and ``+ eps_p`` alone is reported as inconsistent under
    ``"corrected_as_written_velocity_error"``). ``eps_p_units`` selects
    ``"length"``, ``"velocity"`` or ``"both"`` (default).

    Example:
        >>> r = safety_margin_units()
        >>> r["printed"].consistent, r["corrected"].consistent
        (False, True)
    """
    if eps_p_units not in ("length", "velocity", "both"):
        raise ValueError(
            f"eps_p_units must be 'length', 'velocity' or 'both'. Received {eps_p_units!r}"
        )
    speed, curv = _L / _T, _V / _L**2
    out: dict[str, UnitsCheck] = {}

    # Printed: d^2 >= 2 (dQ_min - eta) / (gamma ||B'|| + H_norm eps_p + C V_max tau_a).
    problems: list[str] = []
    num = {"dQ_min": _V, "eta_approx": _V}
    den = {
        "gamma*||B'||": speed,
        "H_norm*eps_p": curv * speed,
        "C_tau*V_max*tau_a": sp.Integer(1) * speed * _T,
    }
    n_dim = _check_sum("numerator", num, problems)
    d_dim = _check_sum("denominator", den, problems)
    lhs = _L**2
    if n_dim is not None and d_dim is not None and not _same(n_dim / d_dim, lhs):
        problems.append(
            f"right side has units {sp.simplify(n_dim / d_dim)}, left side d^2 has {lhs}"
        )
    elif d_dim is None:
        problems.append(
            "the denominator adds unlike units, so the right side has no units at all; "
            "for d^2 = L^2 it would have to be V/L^2 (a curvature)"
        )
    out["printed"] = UnitsCheck(
        "d^2 >= 2 (dQ_min - eta) / (gamma ||B'|| + H_norm eps_p + C_tau V_max tau_a)",
        {**num, **den, "d^2": lhs},
        {"numerator": list(num.values()), "denominator": list(den.values())},
        not problems,
        problems,
    )

    def corrected(eps_dim: sp.Expr, eps_term: str, form: str) -> UnitsCheck:
        probs: list[str] = []
        inner_num = {"dQ_min": _V, "eta": _V}
        nd = _check_sum("numerator", inner_num, probs)
        root = sp.sqrt(nd / curv) if nd is not None else None
        rhs = {
            "sqrt(2 (dQ_min + eta) / |lambda_min|)": root if root is not None else sp.nan,
            "V_max*tau_a": speed * _T,
            eps_term: eps_dim,
        }
        rd = _check_sum("right side", rhs, probs)
        if rd is not None and not _same(rd, _L):
            probs.append(f"right side has units {rd}, left side d has {_L}")
        return UnitsCheck(
            form,
            {**inner_num, **rhs, "d": _L},
            {"right side": list(rhs.values())},
            not probs,
            probs,
        )

    base = "d >= sqrt(2 (dQ_min + eta) / |lambda_min|) + V_max tau_a + "
    if eps_p_units in ("length", "both"):
        out["corrected"] = corrected(_L, "eps_p", base + "eps_p   ([eps_p] = L)")
    if eps_p_units in ("velocity", "both"):
        out["corrected_as_written_velocity_error"] = corrected(
            speed, "eps_p", base + "eps_p   ([eps_p] = L/T, Assumption 4.1)"
        )
        out["corrected_velocity_error"] = corrected(
            speed * _T, "eps_p*tau_a", base + "eps_p tau_a   ([eps_p] = L/T, Assumption 4.1)"
        )
    return out
