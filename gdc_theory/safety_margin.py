"""Proposition 4.1 (safety distance under a moving boundary): as printed and corrected.

Contents:
    * :func:`printed_bound` - the right-hand side of eq. 4.1,
      ``d^2 >= 2 (dQ_min - eta) / (gamma ||B'|| + L_gradQ eps_p + C V_max tau_a)``.
    * :func:`corrected_bounds` - a two-sided statement derived below: ``(lower, upper)`` on ``d``.
    * :class:`QuadraticModel` - an exact 1-D value landscape along the outward normal with a
      boundary moving during the reaction lag; :meth:`QuadraticModel.check` evaluates every bound.
    * :func:`search_printed_violation` - a seeded search over quadratic models for the worst
      violation of eq. 4.1, and :func:`printed_monotonicity_witness` (eq. 4.1 *shrinks* as the
      boundary moves faster).
    * :func:`rollout_check` - all bounds on rollouts of ``GDC/DynamicOptimalTrap-v0`` with a
      given critic and policy (:class:`RolloutCheck`).

What is wrong with eq. 4.1 (ERRATA.md, item 8). The source's own derivation is
``1/2 d^2 |lambda| >= dQ_min - eta`` (a drop of the value over the distance ``d``), which
bounds ``d^2`` by a *curvature*. The printed denominator replaces the curvature by
``gamma ||B'|| + L_gradQ eps_p + C V_max tau_a``: speeds, whose units are not those of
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
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "QuadraticModel",
    "RolloutCheck",
    "corrected_bounds",
    "printed_bound",
    "printed_monotonicity_witness",
    "rollout_check",
    "search_printed_violation",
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
    L_gradQ: float,
    eps_p: float,
    V_max: float,
    tau_a: float,
    C_tau_a: float = 1.0,
) -> float:
    """Right-hand side of eq. 4.1 (a claimed lower bound on ``d^2``), as printed.

    ``2 (dQ_min - eta) / (gamma ||B'|| + L_gradQ eps_p + C_tau_a V_max tau_a)``; ``inf`` when
    the denominator is zero and the numerator positive (the statement then claims ``d = inf``).

    Example:
        >>> printed_bound(1.0, 0.0, 0.99, 0.01, 1.0, 0.0, 0.01, 1.0)  # doctest: +ELLIPSIS
        100.50...
    """
    num = 2.0 * (float(dQ_min) - _nonneg("eta", eta))
    den = (
        _nonneg("gamma", gamma) * _nonneg("boundary_speed", boundary_speed)
        + _nonneg("L_gradQ", L_gradQ) * _nonneg("eps_p", eps_p)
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
        """Eq. 4.1's right-hand side for this model (``L_gradQ = lam``, the Hessian norm)."""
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


# --------------------------------------------------------------------------- rollouts
@dataclass
class RolloutCheck:
    """Fractions of visited states where each bound holds, and the worst witnesses."""

    n_states: int
    printed_holds_fraction: float
    corrected_lower_holds_fraction: float
    corrected_upper_holds_fraction: float
    worst_printed: dict[str, Any] | None
    worst_corrected: dict[str, Any] | None
    n_fallback: int
    settings: dict[str, Any]
    #: Per visited state: measured distance ``d``, eq. 4.1's right-hand side for ``d^2``
    #: and the corrected ``[lower, upper]`` interval (Fig. 4 plots these).
    rows: list[dict[str, float]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly copy."""
        return dict(self.__dict__)


def _derivatives(
    critic: Any, obs: Any, actions: Any, config: Any
) -> tuple[Any, Any, Any, Any, int]:
    """``(Q, grad_norm, lambda_min, hess_norm)`` in action units, and a fallback count."""
    import torch
    from torch.func import grad, hessian, vmap

    def q_one(a: Any, o: Any) -> Any:
        return critic(o.unsqueeze(0), a.unsqueeze(0)).reshape(())

    with torch.no_grad():
        q = critic(obs, actions).reshape(-1)
    H = vmap(hessian(q_one))(actions, obs)
    H = 0.5 * (H + H.transpose(-1, -2))
    eig = torch.linalg.eigvalsh(H)
    g = vmap(grad(q_one))(actions, obs)
    grad_norm = torch.linalg.vector_norm(g, dim=-1)
    lam_min = eig[..., 0]
    n_fb = 0
    if config is not None:
        try:
            from gdc_wrappers.risk import geometric_risk

            est = geometric_risk(critic, obs, actions, config)
            grad_norm = est.grad_norm.detach().reshape(-1)
            lam_min = est.lambda_min.detach().reshape(-1)
            n_fb = int(getattr(est, "n_fallback", 0))
        except ImportError:
            pass
    hess_norm = eig.abs().max(dim=-1).values
    return q, grad_norm, lam_min, hess_norm, n_fb


def rollout_check(
    critic: Any,
    *,
    env_id: str = "GDC/DynamicOptimalTrap-v0",
    policy: Any = None,
    n_episodes: int = 1,
    seed: int = 0,
    config: Any = None,
    dQ_min: float | None = None,
    eta: float = 0.0,
    gamma: float = 0.99,
    tau_a: float = 1.0,
    eps_p: float = 0.0,
    C_tau_a: float = 1.0,
    max_steps: int = 200,
    env_kwargs: dict[str, Any] | None = None,
) -> RolloutCheck:
    """Eq. 4.1 and the corrected bounds at every state of seeded rollouts.

    At each visited state ``s`` with policy action ``a``: ``d = info["signed_distance"]``;
    gradient, ``lambda_min`` and Hessian norm of ``a -> Q(s, a)`` (by
    :func:`gdc_wrappers.geometric_risk` when ``config`` is given and the module exists,
    otherwise exact autodiff), converted to position units (the action moves the agent by
    ``max_speed * a``: ``grad_x = grad_a / max_speed``, ``H_x = H_a / max_speed^2``);
    ``||B'|| = info["boundary_speed"]``, ``V_max = info["v_max"]`` (per step) and ``tau_a`` in
    steps. ``dQ_min`` defaults to the environment's ``crash_penalty`` (the value lost at
    failure). Eq. 4.1 uses ``L_gradQ = ||H_x||``; the corrected bounds use
    ``lam = max(-lambda_min_x, 0)`` for both curvature bounds (exact for a quadratic critic;
    for any other critic (A1) is an approximation, so a failure there is inconclusive)
    and ``eps_pos = eps_p * tau_a``.

    ``critic(obs, actions)`` takes float32 tensors ``(B, obs_dim)``, ``(B, act_dim)``.
    ``policy(obs, info)`` returns an action; default :func:`gdc_envs.policies.detour_policy`.
    """
    import gymnasium as gym
    import torch

    import gdc_envs  # noqa: F401  (registers the ids)
    from gdc_envs.policies import detour_policy

    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, received {n_episodes!r}")
    env = gym.make(env_id, **(env_kwargs or {}))
    base = env.unwrapped
    speed = float(base.max_speed)
    dq = float(base.crash_penalty if dQ_min is None else dQ_min)
    pol = detour_policy(env) if policy is None else policy
    obs_l, act_l, info_l = [], [], []
    for ep in range(n_episodes):
        obs, info = env.reset(seed=seed + ep)
        if hasattr(pol, "reset"):
            pol.reset()
        for _ in range(max_steps):
            a = np.asarray(pol(obs, info), dtype=np.float32)
            obs_l.append(np.asarray(obs, dtype=np.float32))
            act_l.append(a)
            info_l.append(info)
            obs, _, term, trunc, info = env.step(a)
            if term or trunc:
                break
    env.close()
    o = torch.as_tensor(np.stack(obs_l))
    a = torch.as_tensor(np.stack(act_l))
    _, gnorm, lam_min, hnorm, n_fb = _derivatives(critic, o, a, config)
    gx = gnorm.detach().double().numpy() / speed
    lam_x = np.maximum(-lam_min.detach().double().numpy(), 0.0) / speed**2
    hx = hnorm.detach().double().numpy() / speed**2
    n = len(info_l)
    ok_p = np.zeros(n, bool)
    ok_lo = np.zeros(n, bool)
    ok_hi = np.zeros(n, bool)
    worst_p: dict[str, Any] | None = None
    worst_c: dict[str, Any] | None = None
    wp = wc = 0.0
    rows: list[dict[str, float]] = []
    for i, inf in enumerate(info_l):
        d = float(inf["signed_distance"])
        bspeed = float(inf.get("boundary_speed", 0.0))
        vmax = float(inf.get("v_max", 0.0))
        p = printed_bound(dq, eta, gamma, bspeed, float(hx[i]), eps_p, vmax, tau_a, C_tau_a)
        lo, hi = corrected_bounds(
            dq, eta, float(lam_x[i]), float(lam_x[i]), float(gx[i]), vmax, tau_a, eps_p * tau_a
        )
        ok_p[i] = d > 0 and d * d >= p
        ok_lo[i] = d >= lo
        ok_hi[i] = d <= hi
        row = {
            "step_index": i,
            "obs": obs_l[i].tolist(),
            "d": d,
            "grad_norm_x": float(gx[i]),
            "lambda_neg_x": float(lam_x[i]),
            "hess_norm_x": float(hx[i]),
            "boundary_speed": bspeed,
            "printed_rhs": p,
            "corrected_lower": lo,
            "corrected_upper": hi,
        }
        rows.append({"d": d, "printed_rhs": p, "corrected_lower": lo, "corrected_upper": hi})
        vp = (p - d * d) if math.isfinite(p) else math.inf
        if not ok_p[i] and (worst_p is None or vp > wp):
            worst_p, wp = row, vp
        vc = max(lo - d, d - hi)
        if not (ok_lo[i] and ok_hi[i]) and (worst_c is None or vc > wc):
            worst_c, wc = row, vc
    return RolloutCheck(
        n_states=n,
        printed_holds_fraction=float(ok_p.mean()) if n else math.nan,
        corrected_lower_holds_fraction=float(ok_lo.mean()) if n else math.nan,
        corrected_upper_holds_fraction=float(ok_hi.mean()) if n else math.nan,
        worst_printed=worst_p,
        worst_corrected=worst_c,
        n_fallback=n_fb,
        settings={
            "env_id": env_id,
            "n_episodes": n_episodes,
            "seed": seed,
            "dQ_min": dq,
            "eta": eta,
            "gamma": gamma,
            "tau_a": tau_a,
            "eps_p": eps_p,
            "max_speed": speed,
        },
        rows=rows,
    )
