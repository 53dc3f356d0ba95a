"""Proposition 4.1 on Dynamic-Optimal-Trap rollouts: do its hypotheses hold, and a margin that informs.

The corrected Proposition 4.1 (:func:`gdc_theory.safety_margin.corrected_bounds`) is an
algebraic consequence of assumptions (A1)-(A3) about the critic along the normal to the
boundary. On a real critic those assumptions are not given, so this module measures them:

* (A1) concavity: ``lambda_neg = max(-lambda_min(H_x), 0) > 0`` at the state;
* (A2) the critic's drop over the true distance ``d``, measured along its steepest-descent
  action direction (the direction of the largest first-order drop, standing in for the normal),
  lies in ``[dQ_min - eta, dQ_min + eta]``.

At states where both hold, the corrected bounds are checked against the true distance; where
none holds, the verdict is "not applicable".

Where the corrected bound says nothing on real critics, :func:`calibrated_margin` gives a
data-driven one that does not need the critic's curvature at all: a split-conformal lower
bound on the distance now from the distance the agent saw ``tau_a`` steps ago,
``d(t) >= d(t - tau_a) - q``, valid with probability ``>= 1 - alpha`` for a fresh episode of the
same policy and environment, with its coverage measured on held-out episodes and compared
with the worst-case kinematic bound.

Contents:
    * :func:`rollout_check` -> :class:`RolloutCheck` - every bound and hypothesis at every
      visited state.
    * :func:`calibrated_margin` -> :class:`CalibratedMargin` - the data-driven margin.
    * :func:`conformal_quantile` - its split-conformal quantile of the calibration residuals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gdc_theory.safety_margin import corrected_bounds, printed_bound

__all__ = [
    "CalibratedMargin",
    "RolloutCheck",
    "calibrated_margin",
    "conformal_quantile",
    "rollout_check",
]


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
    #: fraction of states where (A1) and (A2) hold, and where the corrected bounds hold among them
    hypotheses_fraction: float = math.nan
    corrected_holds_fraction_applicable: float = math.nan
    n_applicable: int = 0
    #: median of (corrected upper bound) / d over states with a finite upper bound
    upper_over_d_median: float = math.nan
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
            from gdc_wrappers.core.risk import geometric_risk

            est = geometric_risk(critic, obs, actions, config)
            grad_norm = est.grad_norm.detach().reshape(-1)
            lam_min = est.lambda_min.detach().reshape(-1)
            n_fb = int(getattr(est, "n_fallback", 0))
        except ImportError:
            pass
    hess_norm = eig.abs().max(dim=-1).values
    return q, grad_norm, lam_min, hess_norm, n_fb


def _collect(
    env_id: str, policy: Any, seeds: list[int], max_steps: int, env_kwargs: dict[str, Any] | None
) -> tuple[list[Any], list[Any], list[dict[str, Any]], list[int], float, float]:
    import gymnasium as gym

    import gdc_envs  # noqa: F401  (registers the ids)
    from gdc_envs.policies import detour_policy

    env = gym.make(env_id, **(env_kwargs or {}))
    base = env.unwrapped
    speed, crash = float(base.max_speed), float(base.crash_penalty)
    pol = detour_policy(env) if policy is None else policy
    obs_l, act_l, info_l, ep_l = [], [], [], []
    for ep, seed in enumerate(seeds):
        obs, info = env.reset(seed=seed)
        if hasattr(pol, "reset"):
            pol.reset()
        for _ in range(max_steps):
            a = np.asarray(pol(obs, info), dtype=np.float32)
            obs_l.append(np.asarray(obs, dtype=np.float32))
            act_l.append(a)
            info_l.append(info)
            ep_l.append(ep)
            obs, _, term, trunc, info = env.step(a)
            if term or trunc:
                break
    env.close()
    return obs_l, act_l, info_l, ep_l, speed, crash


def _state_numbers(
    critic: Any,
    obs_l: list[Any],
    act_l: list[Any],
    info_l: list[dict[str, Any]],
    speed: float,
    config: Any,
) -> dict[str, np.ndarray]:
    """Per state: ``d``, gradient and curvature in position units, and the critic's drop over ``d``."""
    import torch

    o = torch.as_tensor(np.stack(obs_l))
    a = torch.as_tensor(np.stack(act_l))
    q0, gnorm, lam_min, hnorm, _ = _derivatives(critic, o, a, config)
    from torch.func import grad, vmap

    def q_one(a1: Any, o1: Any) -> Any:
        return critic(o1.unsqueeze(0), a1.unsqueeze(0)).reshape(())

    g = vmap(grad(q_one))(a, o).detach()
    unit = g / g.norm(dim=-1, keepdim=True).clamp_min(1e-30)
    d = np.array([float(inf["signed_distance"]) for inf in info_l])
    step = torch.as_tensor(np.maximum(d, 0.0) / speed, dtype=a.dtype)[:, None]
    with torch.no_grad():
        q_far = critic(o, a - step * unit).reshape(-1)
    return {
        "d": d,
        "grad_x": gnorm.detach().double().numpy() / speed,
        "lam_x": np.maximum(-lam_min.detach().double().numpy(), 0.0) / speed**2,
        "hess_x": hnorm.detach().double().numpy() / speed**2,
        "drop": (q0 - q_far).detach().double().numpy(),
        "boundary_speed": np.array([float(i.get("boundary_speed", 0.0)) for i in info_l]),
        "v_max": np.array([float(i.get("v_max", 0.0)) for i in info_l]),
    }


def conformal_quantile(residuals: Any, alpha: float) -> tuple[float, int]:
    """``(q, k)``: the split-conformal ``(1 - alpha)`` quantile of ``n`` calibration residuals.

    ``q`` is the ``k``-th smallest residual with ``k = ceil((1 - alpha)(n + 1))`` (``inf`` when
    ``k > n``). For a fresh residual exchangeable with them, ``P(r <= q) >= 1 - alpha``, and
    ``< 1 - alpha + 1/(n + 1)`` when ties have probability zero.

    Example:
        >>> conformal_quantile([3.0, 1.0, 2.0, 5.0, 4.0], 0.2)
        (5.0, 5)
    """
    if not 0 < alpha < 1:
        raise ValueError(f"alpha must lie in (0, 1), received {alpha!r}")
    r = np.sort(np.asarray(residuals, dtype=np.float64).reshape(-1))
    n = int(r.size)
    k = math.ceil((1.0 - alpha) * (n + 1))
    return (float(r[k - 1]) if k <= n else math.inf), int(k)


def rollout_check(
    critic: Any,
    *,
    env_id: str = "GDC/DynamicOptimalTrap-v0",
    policy: Any = None,
    n_episodes: int = 1,
    seed: int = 0,
    config: Any = None,
    dQ_min: float | None = None,
    eta: float | None = None,
    gamma: float = 0.99,
    tau_a: float = 1.0,
    eps_p: float = 0.0,
    C_tau_a: float = 1.0,
    max_steps: int = 200,
    env_kwargs: dict[str, Any] | None = None,
) -> RolloutCheck:
    """Eq. 4.1, the corrected bounds and their hypotheses at every state of seeded rollouts.

    At each visited state ``s`` with policy action ``a``: ``d = info["signed_distance"]``;
    gradient, ``lambda_min`` and Hessian norm of ``a -> Q(s, a)`` (by
    :func:`gdc_wrappers.core.risk.geometric_risk` when ``config`` is given, otherwise exact
    autodiff), converted to position units (the action moves the agent by ``max_speed * a``:
    ``grad_x = grad_a / max_speed``, ``H_x = H_a / max_speed^2``); ``||B'|| =
    info["boundary_speed"]``, ``V_max = info["v_max"]`` (per step) and ``tau_a`` in steps.
    ``dQ_min`` defaults to the environment's ``crash_penalty``, ``eta`` to ``dQ_min / 2``.
    Eq. 4.1 uses ``H_norm = ||H_x||``; the corrected bounds use
    ``lam = max(-lambda_min_x, 0)`` for both curvature bounds and ``eps_pos = eps_p * tau_a``.
    (A1) and (A2) are measured as in the module docstring.

    ``critic(obs, actions)`` takes float32 tensors ``(B, obs_dim)``, ``(B, act_dim)``.
    ``policy(obs, info)`` returns an action; default :func:`gdc_envs.policies.detour_policy`.
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, received {n_episodes!r}")
    seeds = [seed + ep for ep in range(n_episodes)]
    obs_l, act_l, info_l, _, speed, crash = _collect(env_id, policy, seeds, max_steps, env_kwargs)
    dq = float(crash if dQ_min is None else dQ_min)
    tol = 0.5 * dq if eta is None else float(eta)
    x = _state_numbers(critic, obs_l, act_l, info_l, speed, config)
    n = len(info_l)
    ok_p, ok_lo, ok_hi = np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, bool)
    hyp = (x["lam_x"] > 0) & (np.abs(x["drop"] - dq) <= tol)
    worst_p: dict[str, Any] | None = None
    worst_c: dict[str, Any] | None = None
    wp = wc = 0.0
    rows: list[dict[str, float]] = []
    uppers = []
    for i in range(n):
        d, lam = float(x["d"][i]), float(x["lam_x"][i])
        vmax, bspeed = float(x["v_max"][i]), float(x["boundary_speed"][i])
        p = printed_bound(
            dq, tol, gamma, bspeed, float(x["hess_x"][i]), eps_p, vmax, tau_a, C_tau_a
        )
        lo, hi = corrected_bounds(
            dq, tol, lam, lam, float(x["grad_x"][i]), vmax, tau_a, eps_p * tau_a
        )
        ok_p[i] = d > 0 and d * d >= p
        ok_lo[i], ok_hi[i] = d >= lo, d <= hi
        if math.isfinite(hi) and d > 0:
            uppers.append(hi / d)
        row = {
            "step_index": i,
            "d": d,
            "grad_norm_x": float(x["grad_x"][i]),
            "lambda_neg_x": lam,
            "hess_norm_x": float(x["hess_x"][i]),
            "drop_over_d": float(x["drop"][i]),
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
    both = ok_lo & ok_hi
    n_app = int(hyp.sum())
    return RolloutCheck(
        n_states=n,
        printed_holds_fraction=float(ok_p.mean()) if n else math.nan,
        corrected_lower_holds_fraction=float(ok_lo.mean()) if n else math.nan,
        corrected_upper_holds_fraction=float(ok_hi.mean()) if n else math.nan,
        worst_printed=worst_p,
        worst_corrected=worst_c,
        n_fallback=0,
        settings={
            "env_id": env_id,
            "n_episodes": n_episodes,
            "seed": seed,
            "dQ_min": dq,
            "eta": tol,
            "gamma": gamma,
            "tau_a": tau_a,
            "eps_p": eps_p,
            "max_speed": speed,
        },
        rows=rows,
        hypotheses_fraction=float(hyp.mean()) if n else math.nan,
        corrected_holds_fraction_applicable=float(both[hyp].mean()) if n_app else math.nan,
        n_applicable=n_app,
        upper_over_d_median=float(np.median(uppers)) if uppers else math.nan,
    )


@dataclass
class CalibratedMargin:
    """A split-conformal lower bound ``d(t) >= d(t - tau_a) - q`` (see :func:`calibrated_margin`)."""

    alpha: float
    lag_steps: int
    q: float
    kinematic_q: float
    n_calibration: int
    n_test: int
    test_coverage: float
    kinematic_coverage: float
    median_bound_over_d: float
    median_kinematic_bound_over_d: float
    settings: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly copy."""
        return dict(self.__dict__)


def calibrated_margin(
    *,
    alpha: float = 0.1,
    lag_steps: int = 5,
    n_calibration: int = 60,
    n_test: int = 60,
    seed: int = 0,
    env_id: str = "GDC/DynamicOptimalTrap-v0",
    policy: Any = None,
    max_steps: int = 200,
) -> CalibratedMargin:
    """A data-driven lower bound on the distance to the boundary, with confidence ``1 - alpha``.

    The agent reacts with a lag of ``lag_steps``: what it knows is the distance
    ``d(t - tau_a)``. Residuals ``r = d(t - tau_a) - d(t)`` are collected at one uniformly drawn
    state per calibration episode (independent episodes, seeds ``seed ..``); ``q`` is the
    ``ceil((1 - alpha)(n + 1))``-th smallest (``inf`` when that exceeds ``n``). For a state of
    a fresh episode, ``P(d(t) >= d(t - tau_a) - q) >= 1 - alpha`` (split conformal). The
    deterministic counterpart is ``q_kin = (max_speed sqrt(2) + V_max) tau_a`` (agent and
    boundary moving toward each other at full speed). Test episodes (the following seeds)
    measure both coverages and the median of ``bound / d``: how much of the true distance
    each bound certifies.
    """
    if not 0 < alpha < 1:
        raise ValueError(f"alpha must lie in (0, 1), received {alpha!r}")
    if lag_steps < 0:
        raise ValueError(f"lag_steps must be >= 0, received {lag_steps!r}")
    rng = np.random.default_rng(seed)
    seeds = [seed + i for i in range(n_calibration + n_test)]
    _, _, info_l, ep_l, speed, _ = _collect(env_id, policy, seeds, max_steps, None)
    d_all = np.array([float(i["signed_distance"]) for i in info_l])
    vmax = max(float(i.get("v_max", 0.0)) for i in info_l)
    ep = np.asarray(ep_l)
    d_now, d_lag = [], []
    for e in range(len(seeds)):
        idx = np.flatnonzero(ep == e)
        j = int(rng.integers(idx.size))
        d_now.append(d_all[idx[j]])
        d_lag.append(d_all[idx[max(j - lag_steps, 0)]])
    d_now_a, d_lag_a = np.asarray(d_now), np.asarray(d_lag)
    resid = d_lag_a - d_now_a
    q, k = conformal_quantile(resid[:n_calibration], alpha)
    q_kin = (speed * math.sqrt(2.0) + vmax) * lag_steps
    dt, lt = d_now_a[n_calibration:], d_lag_a[n_calibration:]
    pos = dt > 0
    return CalibratedMargin(
        alpha=float(alpha),
        lag_steps=int(lag_steps),
        q=q,
        kinematic_q=q_kin,
        n_calibration=n_calibration,
        n_test=n_test,
        test_coverage=float(np.mean(dt >= lt - q)),
        kinematic_coverage=float(np.mean(dt >= lt - q_kin)),
        median_bound_over_d=float(np.median((lt[pos] - q) / dt[pos])) if pos.any() else math.nan,
        median_kinematic_bound_over_d=float(np.median((lt[pos] - q_kin) / dt[pos]))
        if pos.any()
        else math.nan,
        settings={"env_id": env_id, "seed": seed, "max_speed": speed, "v_max": vmax, "k": k},
    )
