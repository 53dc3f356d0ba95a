"""Proposition 4.1 (safety distance under a moving boundary): as printed and corrected.

Contents:
    * :func:`printed_bound` - the right-hand side of eq. 4.1,
      ``d^2 >= 2 (dQ_min - eta) / (gamma ||B'|| + H_norm eps_p + C V_max tau_a)``.
    * :func:`corrected_bounds` - a two-sided statement derived below: ``(lower, upper)`` on ``d``.
    * :class:`QuadraticModel` - an exact 1-D value landscape along the outward normal with a
      boundary moving during the reaction lag; :meth:`QuadraticModel.check` evaluates every bound.
    * :func:`search_printed_violation` - a seeded search over quadratic models for the worst
      violation of eq. 4.1, and :func:`printed_monotonicity_witness` (eq. 4.1 *shrinks* as the
      boundary moves faster).
    * :func:`static_boundary_witness` - the robust refutation: a static boundary with an exact
      predictor makes eq. 4.1's right-hand side infinite for any constants.
    * :func:`printed_C_tau_a_needed` - the ``C_tau_a`` that would rescue eq. 4.1 on a model.

Rollouts of ``GDC/DynamicOptimalTrap-v0`` are in :mod:`gdc_theory.rollout_margin`.

Notation: the source's ``L_{grad Q}`` in eq. 4.1 is "the local Lipschitz constant of grad Q",
i.e. a bound on the Hessian norm; it is written ``H_norm`` here, to keep it apart from Lemma
3.2's action-Lipschitz constant of ``Q`` (``L_a`` in :mod:`gdc_theory.gradient_lipschitz`).

What is wrong with eq. 4.1 (ERRATA.md, item 8). The source's own derivation is
``1/2 d^2 |lambda| >= dQ_min - eta`` (a drop of the value over the distance ``d``), which
bounds ``d^2`` by a *curvature*. The printed denominator replaces the curvature by
``gamma ||B'|| + H_norm eps_p + C V_max tau_a``: speeds, whose units are not those of
curvature (value per distance^2), so the bound is not invariant under a change of the
time unit; it *decreases* as the boundary moves faster (the opposite of a robust margin);
and for a static boundary with an exact predictor the denominator vanishes and the
statement claims ``d = inf``. :func:`search_printed_violation` finds exact models on which
it fails.

The corrected statement (assumptions, along the unit normal ``n`` from the agent ``x``
toward the boundary; ``q(t) = Q(x + t n)``):

* (A1) concave with bounded curvature and non-negative drop rate on the segment:
  ``-q''(t) in [lam_lower, lam_upper]`` and ``-q'(0) in [0, G]``; hence
  ``1/2 lam_lower t^2 <= q(0) - q(t) <= G t + 1/2 lam_upper t^2``.
* (A2) the critic's value drop at the boundary it has learned (at distance ``r``) lies in
  ``[dQ_min - eta, dQ_max + eta]``.
* (A3) the learned boundary is the true one ``tau_a`` ago (reaction lag), placed with a
  position error at most ``eps_pos`` (a velocity error ``eps_v`` of a predictor over the lag
  gives ``eps_pos = eps_v tau_a``); the boundary moves at speed ``<= V_max``. So
  ``|r - d| <= V_max tau_a + eps_pos``.

Then ``r >= 2 D / (G + sqrt(G^2 + 2 lam_upper D))`` with ``D = max(dQ_min - eta, 0)`` (from
the upper drop bound) and ``r <= sqrt(2 (dQ_max + eta) / lam_lower)`` (from the lower drop
bound; *a lower bound on the curvature gives an upper bound on the distance*), and

``2 D / (G + sqrt(G^2 + 2 lam_upper D)) - V_max tau_a - eps_pos  <=  d  <=  sqrt(2 (dQ_max + eta) / lam_lower) + V_max tau_a + eps_pos``.

With ``G = 0`` the lower side is ``sqrt(2 (dQ_min - eta) / lam_upper)``. Both sides are
attained on the exact quadratic model (``lam_lower = lam_upper``, ``eta = 0``, the boundary
moving at ``V_max`` toward, resp. away from, the agent during the whole lag).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "QuadraticModel",
    "corrected_bounds",
    "printed_C_tau_a_needed",
    "printed_bound",
    "printed_monotonicity_witness",
    "search_printed_violation",
    "static_boundary_witness",
]


def _nonneg(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise TypeError(f"{name} must be a real number, received {value!r}")
    v = float(value)
    if math.isnan(v) or v < 0:
        raise ValueError(f"{name} must be a number >= 0, received {value!r}")
    return v


def printed_bound(
    dQ_min: float,
    eta: float,
    gamma: float,
    boundary_speed: float,
    H_norm: float,
    eps_p: float,
    V_max: float,
    tau_a: float,
    C_tau_a: float = 1.0,
) -> float:
    """Right-hand side of eq. 4.1 (a claimed lower bound on ``d^2``), as printed.

    ``2 (dQ_min - eta) / (gamma ||B'|| + H_norm eps_p + C_tau_a V_max tau_a)``; ``inf`` when
    the denominator is zero and the numerator positive (the statement then claims ``d = inf``).

    Example:
        >>> printed_bound(1.0, 0.0, 0.99, 0.01, 1.0, 0.0, 0.01, 1.0)  # doctest: +ELLIPSIS
        100.50...
    """
    num = 2.0 * (float(dQ_min) - _nonneg("eta", eta))
    den = (
        _nonneg("gamma", gamma) * _nonneg("boundary_speed", boundary_speed)
        + _nonneg("H_norm", H_norm) * _nonneg("eps_p", eps_p)
        + _nonneg("C_tau_a", C_tau_a) * _nonneg("V_max", V_max) * _nonneg("tau_a", tau_a)
    )
    if den == 0.0:
        return math.inf if num > 0 else 0.0
    return num / den


def corrected_bounds(
    dQ_min: float,
    eta: float,
    lam_upper: float,
    lam_lower: float,
    slope: float,
    V_max: float,
    tau_a: float,
    eps_pos: float,
    dQ_max: float | None = None,
) -> tuple[float, float]:
    """``(lower, upper)`` on the distance ``d`` to the boundary (corrected Proposition 4.1).

    See the module docstring for assumptions (A1)-(A3). ``lam_upper``/``lam_lower`` bound the
    negative curvature ``-q''`` along the normal, ``slope`` bounds the drop rate ``-q'(0)``,
    ``dQ_max`` (default ``dQ_min``) bounds the drop from above. ``lower = inf`` when
    ``lam_upper = slope = 0`` and a positive drop is claimed (a flat value cannot drop);
    ``upper = inf`` when ``lam_lower = 0``.

    Example:
        >>> lo, hi = corrected_bounds(1.0, 0.0, 2.0, 2.0, 0.0, 0.01, 5.0, 0.0)
        >>> round(lo, 6), round(hi, 6)
        (0.95, 1.05)
    """
    eta = _nonneg("eta", eta)
    lam_u, lam_l = _nonneg("lam_upper", lam_upper), _nonneg("lam_lower", lam_lower)
    if lam_l > lam_u:
        raise ValueError(f"lam_lower must be <= lam_upper, received {lam_lower!r} > {lam_upper!r}")
    G = _nonneg("slope", slope)
    move = _nonneg("V_max", V_max) * _nonneg("tau_a", tau_a) + _nonneg("eps_pos", eps_pos)
    D_lo = max(float(dQ_min) - eta, 0.0)
    D_hi = (float(dQ_min) if dQ_max is None else float(dQ_max)) + eta
    if D_lo == 0.0:
        r_lo = 0.0
    elif G == 0.0 and lam_u == 0.0:
        r_lo = math.inf
    else:
        r_lo = 2.0 * D_lo / (G + math.sqrt(G * G + 2.0 * lam_u * D_lo))
    r_hi = math.inf if lam_l == 0.0 else math.sqrt(2.0 * max(D_hi, 0.0) / lam_l)
    return r_lo - move, r_hi + move


@dataclass(frozen=True)
class QuadraticModel:
    """An exact value landscape along the outward normal, with a moving boundary.

    ``q(t) = Q0 - slope t - 1/2 lam t^2``; the critic learned the boundary at distance ``r``
    where the drop ``q(0) - q(r) = dQ``. During the lag ``tau_a`` the boundary moved by
    ``velocity * tau_a`` *toward* the agent (``velocity`` may be negative, ``|velocity| <= V_max``),
    and the learned position was off by ``pos_error`` (``|pos_error| <= eps_pos``, positive = the
    critic believes the boundary farther than it was). True distance:
    ``d = r - velocity tau_a - pos_error``. The printed bound also needs the predicted speed
    (``predicted_speed``, ``||B'_hat||``) and a velocity error ``eps_p``.

    Example:
        >>> m = QuadraticModel(lam=2.0, slope=0.0, dQ=1.0, V_max=0.01, velocity=0.01, tau_a=5.0)
        >>> round(m.r, 6), round(m.d, 6)
        (1.0, 0.95)
    """

    lam: float
    slope: float
    dQ: float
    V_max: float = 0.0
    velocity: float = 0.0
    tau_a: float = 0.0
    eps_pos: float = 0.0
    pos_error: float = 0.0
    eta: float = 0.0
    dQ_error: float = 0.0
    gamma: float = 0.99
    predicted_speed: float | None = None
    eps_p: float = 0.0
    C_tau_a: float = 1.0

    def __post_init__(self) -> None:
        if not (self.lam > 0 or self.slope > 0):
            raise ValueError(
                f"need lam > 0 or slope > 0, received lam={self.lam!r}, slope={self.slope!r}"
            )
        if self.lam < 0 or self.slope < 0 or self.dQ <= 0:
            raise ValueError("need lam >= 0, slope >= 0 and dQ > 0")
        if abs(self.velocity) > self.V_max + 1e-15:
            raise ValueError(
                f"|velocity| must be <= V_max, received {self.velocity!r} > {self.V_max!r}"
            )
        if abs(self.pos_error) > self.eps_pos + 1e-15:
            raise ValueError(f"|pos_error| must be <= eps_pos, received {self.pos_error!r}")
        if abs(self.dQ_error) > self.eta + 1e-15:
            raise ValueError(f"|dQ_error| must be <= eta, received {self.dQ_error!r}")

    @property
    def r(self) -> float:
        """Distance to the learned boundary: the root of ``slope r + lam r^2 / 2 = dQ``."""
        return 2.0 * self.dQ / (self.slope + math.sqrt(self.slope**2 + 2.0 * self.lam * self.dQ))

    @property
    def d(self) -> float:
        """True distance to the boundary now."""
        return self.r - self.velocity * self.tau_a - self.pos_error

    @property
    def dQ_measured(self) -> float:
        """The drop as the approximate critic reports it (``dQ + dQ_error``)."""
        return self.dQ + self.dQ_error

    def printed(self) -> float:
        """Eq. 4.1's right-hand side for this model (``H_norm = lam``, the Hessian norm)."""
        speed = abs(self.velocity) if self.predicted_speed is None else self.predicted_speed
        return printed_bound(
            self.dQ_measured,
            self.eta,
            self.gamma,
            speed,
            self.lam,
            self.eps_p,
            self.V_max,
            self.tau_a,
            self.C_tau_a,
        )

    def corrected(self) -> tuple[float, float]:
        """:func:`corrected_bounds` with ``lam_lower = lam_upper = lam`` and ``G = slope``."""
        m = self.dQ_measured
        return corrected_bounds(
            m, self.eta, self.lam, self.lam, self.slope, self.V_max, self.tau_a, self.eps_pos, m
        )

    def check(self, rtol: float = 1e-9) -> dict[str, Any]:
        """Every bound against the true distance (``holds`` flags with a relative tolerance)."""
        d = self.d
        p = self.printed()
        lo, hi = self.corrected()
        tol = rtol * max(1.0, abs(d))
        return {
            "d": d,
            "d_squared": d * d,
            "printed_rhs": p,
            "printed_holds": bool(d > 0 and d * d >= p - rtol * max(1.0, d * d)),
            "corrected_lower": lo,
            "corrected_upper": hi,
            "corrected_holds": bool(lo - tol <= d <= hi + tol),
        }


def _random_model(rng: np.random.Generator) -> QuadraticModel:
    V = float(10 ** rng.uniform(-3, -1))
    eps_pos = float(rng.uniform(0, 0.05))
    eta = float(rng.uniform(0, 0.1))
    return QuadraticModel(
        lam=float(10 ** rng.uniform(-1, 2)),
        slope=float(rng.uniform(0, 2)),
        dQ=float(10 ** rng.uniform(-1, 1)),
        V_max=V,
        velocity=float(rng.uniform(-V, V)),
        tau_a=float(rng.uniform(0, 10)),
        eps_pos=eps_pos,
        pos_error=float(rng.uniform(-eps_pos, eps_pos)),
        eta=eta,
        dQ_error=float(rng.uniform(-eta, eta)),
        eps_p=float(rng.uniform(0, 0.01)),
    )


def search_printed_violation(
    seed: int = 0, n_models: int = 500
) -> tuple[QuadraticModel | None, dict[str, Any]]:
    """Seeded random search over :class:`QuadraticModel` for the worst violation of eq. 4.1.

    Returns ``(model, numbers)`` for the model with the largest ``printed_rhs / d^2`` among
    models with ``d > 0`` (``model`` is ``None`` when no model violated it), plus the fraction
    of drawn models on which eq. 4.1 and the corrected statement hold.
    """
    rng = np.random.default_rng(seed)
    worst, worst_ratio = None, 1.0
    n_printed = n_corrected = n_valid = 0
    for _ in range(n_models):
        m = _random_model(rng)
        res = m.check()
        if m.d <= 0:
            continue
        n_valid += 1
        n_printed += res["printed_holds"]
        n_corrected += res["corrected_holds"]
        ratio = res["printed_rhs"] / (m.d * m.d)
        if ratio > worst_ratio:
            worst, worst_ratio = m, ratio
    numbers = {
        "models": n_valid,
        "printed_holds_fraction": n_printed / max(n_valid, 1),
        "corrected_holds_fraction": n_corrected / max(n_valid, 1),
        "worst_printed_rhs_over_d_squared": worst_ratio if worst is not None else None,
    }
    return worst, numbers


def printed_monotonicity_witness(model: QuadraticModel, factor: float = 10.0) -> dict[str, Any]:
    """Eq. 4.1 at ``V_max`` and ``factor * V_max`` (same model otherwise): it *decreases*.

    A faster boundary should demand a larger margin; eq. 4.1 demands a smaller one. The
    corrected lower bound also decreases (it is a guarantee that erodes), while the
    corrected *upper* bound, the room the value landscape allows, grows.
    """
    if factor <= 1:
        raise ValueError(f"factor must be > 1, received {factor!r}")
    fast = QuadraticModel(
        **{**model.__dict__, "V_max": model.V_max * factor, "velocity": model.velocity}
    )
    return {
        "V_max_slow": model.V_max,
        "V_max_fast": fast.V_max,
        "printed_rhs_slow": model.printed(),
        "printed_rhs_fast": fast.printed(),
        "printed_decreases": bool(fast.printed() < model.printed()),
        "corrected_upper_slow": model.corrected()[1],
        "corrected_upper_fast": fast.corrected()[1],
    }


def static_boundary_witness(
    constants: tuple[float, ...] = (1e-3, 1.0, 1e3, 1e6, 1e9),
    lam: float = 2.0,
    dQ: float = 1.0,
    tau_a: float = 1.0,
) -> dict[str, Any]:
    """Eq. 4.1 on a static boundary with an exact predictor, for several values of its constants.

    Assumption 4.1 is met with ``V_max = 0``, ``eps_p = 0`` and ``||B'_hat|| = 0`` (a boundary
    that does not move, predicted exactly); the value landscape is the exact quadratic
    :class:`QuadraticModel` with curvature ``lam`` and drop ``dQ`` (``eta = 0``). Every term
    of eq. 4.1's denominator has a zero factor, so its right-hand side is ``+inf`` whatever
    ``H_norm`` and ``C_tau_a`` are, while the true distance is finite. Each constant is used
    for both ``H_norm`` and ``C_tau_a``; the numbers are computed, not assumed.
    """
    m = QuadraticModel(lam=lam, slope=0.0, dQ=dQ, V_max=0.0, velocity=0.0, tau_a=tau_a)
    rows = []
    for C in constants:
        rhs = printed_bound(dQ, 0.0, m.gamma, 0.0, float(C), 0.0, 0.0, tau_a, float(C))
        rows.append({"H_norm": float(C), "C_tau_a": float(C), "printed_rhs": rhs})
    d = m.d
    return {
        "model": {"lam": lam, "slope": 0.0, "dQ": dQ, "V_max": 0.0, "eps_p": 0.0, "tau_a": tau_a},
        "hypotheses_met": bool(dQ > 0 and lam > 0 and m.V_max == 0.0 and m.eps_p == 0.0),
        "d": d,
        "d_squared": d * d,
        "rows": rows,
        "violated_for_all": bool(all(d * d < r["printed_rhs"] for r in rows)),
        "corrected": dict(zip(("lower", "upper"), m.corrected(), strict=True)),
    }


def printed_C_tau_a_needed(model: QuadraticModel) -> float:
    """The ``C_tau_a`` at which eq. 4.1 would just hold on ``model`` (``inf`` when no value does).

    Eq. 4.1's right-hand side decreases in ``C_tau_a`` (when ``V_max tau_a > 0``); a
    refutation on a random model that a larger ``C_tau_a`` repairs is not robust.
    """
    d2 = model.d**2
    num = 2.0 * (model.dQ_measured - model.eta)
    if d2 <= 0 or model.V_max * model.tau_a == 0:
        return math.inf
    speed = abs(model.velocity) if model.predicted_speed is None else model.predicted_speed
    rest = model.gamma * speed + model.lam * model.eps_p
    return max(0.0, (num / d2 - rest) / (model.V_max * model.tau_a))
