"""The ``verify`` report: every theory claim of the source, checked, with verdicts and witnesses.

Contents:
    * :class:`ClaimResult` - one checkable statement: verdict ``"holds"``, ``"refuted"`` or
      ``"inconclusive"``, the numbers behind it and, for a refutation, a witness.
    * :class:`VerificationReport` - the list of results, :meth:`~VerificationReport.to_json`
      and :meth:`~VerificationReport.to_table`.
    * :func:`verify` - runs all checks (Lemma 3.1, Lemma 3.2, Theorem 3.3, Proposition 4.1,
      the App. K margin) on a critic (a fresh one when none is given).
    * :class:`ConcatCritic`, :class:`MinCritic`, :func:`make_critic`, :func:`load_sb3_critic` -
      critics as modules called ``critic(obs, actions) -> (B,)``.

Each check catches its own exceptions and reports ``"inconclusive"`` with the error, so one
failing check never hides the others.

Example:
    >>> report = verify(quick=True, seed=0)  # doctest: +SKIP
    >>> print(report.to_table())  # doctest: +SKIP
"""

from __future__ import annotations

import json
import math
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import torch

__all__ = [
    "ClaimResult",
    "ConcatCritic",
    "MinCritic",
    "SineBump",
    "VerificationReport",
    "load_sb3_critic",
    "make_critic",
    "verify",
]

Verdict = Literal["holds", "refuted", "inconclusive"]
VERDICTS = ("holds", "refuted", "inconclusive")


# --------------------------------------------------------------------------- results
def _jsonable(x: Any) -> Any:
    """Plain JSON values: non-finite floats become the strings ``"inf"``, ``"-inf"``, ``"nan"``."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        v = float(x)
        if math.isfinite(v):
            return v
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if x is None or isinstance(x, str):
        return x
    return repr(x)


@dataclass
class ClaimResult:
    """One claim of the source, as a checkable statement, and what the check found.

    Attributes:
        claim: where it comes from (``"Theorem 3.3"``, ``"Proposition 4.1 (corrected)"``).
        statement: the statement that was checked, in words.
        verdict: ``"holds"``, ``"refuted"`` (with a ``witness``) or ``"inconclusive"``.
        numbers: the measured quantities.
        witness: the concrete counterexample of a refutation (``None`` otherwise).
    """

    claim: str
    statement: str
    verdict: Verdict
    numbers: dict[str, Any] = field(default_factory=dict)
    witness: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict must be one of {VERDICTS}, received {self.verdict!r}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly copy."""
        return _jsonable(
            {
                "claim": self.claim,
                "statement": self.statement,
                "verdict": self.verdict,
                "numbers": self.numbers,
                "witness": self.witness,
            }
        )


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


@dataclass
class VerificationReport:
    """All :class:`ClaimResult` of one :func:`verify` run, with its settings."""

    claims: list[ClaimResult]
    settings: dict[str, Any]
    seconds: float

    def __getitem__(self, claim: str) -> ClaimResult:
        for c in self.claims:
            if c.claim == claim:
                return c
        raise KeyError(f"no claim {claim!r}; claims: {[c.claim for c in self.claims]}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly copy."""
        return {
            "settings": _jsonable(self.settings),
            "seconds": self.seconds,
            "claims": [c.to_dict() for c in self.claims],
        }

    def to_json(self, indent: int | None = 2) -> str:
        """The report as JSON (standard JSON: non-finite numbers are strings)."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    def to_table(self, key_numbers: int = 3) -> str:
        """A plain-text table: claim, verdict, and the first ``key_numbers`` numbers."""
        rows = [("claim", "verdict", "key numbers")]
        for c in self.claims:
            items = list(c.numbers.items())[:key_numbers]
            nums = ", ".join(f"{k}={_fmt(v)}" for k, v in items if not isinstance(v, dict | list))
            rows.append((c.claim, c.verdict, nums))
        w0 = max(len(r[0]) for r in rows)
        w1 = max(len(r[1]) for r in rows)
        lines = [f"{r[0]:<{w0}}  {r[1]:<{w1}}  {r[2]}" for r in rows]
        lines.insert(1, "-" * min(120, max(len(line) for line in lines)))
        return "\n".join(lines)


# --------------------------------------------------------------------------- critics
class ConcatCritic(torch.nn.Module):
    """``Q(s, a) = net(concat(s, a))`` as ``(B,)``; ``net`` (an ``nn.Sequential``) stays reachable."""

    def __init__(self, net: torch.nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, actions], dim=-1)).reshape(-1)


class MinCritic(torch.nn.Module):
    """Pointwise minimum of several critics (the surface SAC's twin-critic target uses)."""

    def __init__(self, *critics: torch.nn.Module) -> None:
        super().__init__()
        if not critics:
            raise ValueError("MinCritic needs at least one critic")
        self.critics = torch.nn.ModuleList(critics)

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        qs = [q(obs, actions).reshape(-1) for q in self.critics]
        return torch.stack(qs, 0).min(0).values


class SineBump(torch.nn.Module):
    """``Q(s, a) + delta sin(omega a_0)``: a change of exactly ``delta`` in the sup norm (ERRATA.md item 6)."""

    def __init__(self, base: torch.nn.Module, delta: float, omega: float) -> None:
        super().__init__()
        self.base, self.delta, self.omega = base, float(delta), float(omega)

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return self.base(obs, actions).reshape(-1) + self.delta * torch.sin(
            self.omega * actions[..., 0]
        )


def make_critic(
    obs_dim: int,
    act_dim: int,
    hidden: Sequence[int] = (256, 256),
    activation: str = "relu",
    seed: int = 0,
) -> Any:
    """A freshly initialised ``[obs + act, *hidden, 1]`` MLP critic (seeded), as :func:`ConcatCritic`."""
    acts = {"relu": torch.nn.ReLU, "tanh": torch.nn.Tanh, "softplus": torch.nn.Softplus}
    if activation not in acts:
        raise ValueError(f"activation must be one of {sorted(acts)}, received {activation!r}")
    if obs_dim < 1 or act_dim < 1 or any(h < 1 for h in hidden):
        raise ValueError(f"dimensions must be >= 1, received {obs_dim}, {act_dim}, {list(hidden)}")
    gen_state = torch.random.get_rng_state()
    torch.manual_seed(seed)
    layers: list[Any] = []
    width = obs_dim + act_dim
    for h in hidden:
        layers += [torch.nn.Linear(width, h), acts[activation]()]
        width = h
    layers.append(torch.nn.Linear(width, 1))
    net = torch.nn.Sequential(*layers)
    torch.random.set_rng_state(gen_state)
    return ConcatCritic(net)


def load_sb3_critic(path: str) -> tuple[Any, int, int]:
    """``(MinCritic of the twin Q networks, obs_dim, act_dim)`` from a saved SB3 SAC zip.

    ``model.critic.q_networks`` are ``nn.Sequential`` MLPs over ``concat(obs, action)``;
    the observation is used flat (SB3's ``FlattenExtractor`` for Box observations).
    """
    from stable_baselines3 import SAC

    model = SAC.load(path, device="cpu")
    qs = [ConcatCritic(q) for q in model.critic.q_networks]
    obs_dim = int(np.prod(model.observation_space.shape))
    act_dim = int(np.prod(model.action_space.shape))
    return MinCritic(*qs), obs_dim, act_dim


def _first_mlp(critic: Any) -> Any:
    """The ``nn.Sequential`` behind a critic (the first head of a :func:`MinCritic`)."""
    if hasattr(critic, "net"):
        return critic.net
    if hasattr(critic, "critics"):
        return _first_mlp(critic.critics[0])
    raise TypeError(f"cannot find an nn.Sequential MLP inside {type(critic).__name__}")


# --------------------------------------------------------------------------- checks
def _guard(
    claim: str, statement: str, fn: Callable[[], ClaimResult | list[ClaimResult]]
) -> list[ClaimResult]:
    try:
        out = fn()
    except Exception as exc:  # each check reports its own failure
        tb = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return [ClaimResult(claim, statement, "inconclusive", {"error": tb})]
    return out if isinstance(out, list) else [out]


def _check_lemma31(ctx: dict[str, Any]) -> list[ClaimResult]:
    from .contraction import (
        GDCOperator,
        L_kappa_continuum,
        pair_ratio,
        random_mdp,
        search_modulus,
        sine_probe,
        tightness_pair,
    )

    c = ctx["config"].c
    grid = np.linspace(-1.0, 1.0, 20001)
    omegas = [10.0, 100.0, 1000.0]
    raw = sine_probe(grid, c, omegas)
    res = [
        ClaimResult(
            "Lemma 3.1 (no mollifier)",
            "Q -> kappa has a sup-norm Lipschitz constant without mollification",
            "refuted" if c > 0 and raw[-1] > raw[0] * 100 else "inconclusive",
            {
                "ratio_at_largest_omega": float(raw[-1]),
                "c": c,
                "omegas": omegas,
                "ratios": raw.tolist(),
            },
            {
                "Q1": "0",
                "Q2": f"1e-6 sin({omegas[-1]:g} a) on [-1, 1]",
                "sup_norm_Q1_minus_Q2": 1e-6,
                "kappa_change_over_sup_norm": float(raw[-1]),
                "growth": "ratio >= c omega^2: unbounded in omega",
            },
        )
    ]
    # mollified: exact constant, never exceeded, attained
    eps, n = 0.1, 41
    g = np.linspace(-1.0, 1.0, n)
    rng = np.random.default_rng(ctx["seed"])
    P = np.zeros((2, n, 2))
    P[0, :, 1] = P[1, :, 0] = 1.0
    op = GDCOperator(P, np.ones((2, n)), 0.9, g, k=1.0, c=max(c, 1e-12), eps=eps)
    L = op.L_kappa()
    Q1, Q2, kappa0 = tightness_pair(op, 0, n // 2)
    op_t = GDCOperator(P, np.ones((2, n)), 0.9, g, k=1.0, c=max(c, 1e-12), eps=eps, kappa0=kappa0)
    moll = sine_probe(g, c, [1.0, 10.0, math.sqrt(2) / eps, 100.0], eps=eps)
    # kappa-Lipschitz ratio of random pairs on a random MDP
    P2, R2 = random_mdp(2, g, rng)
    op_r = GDCOperator(P2, R2, 0.9, g, k=1.0, c=c, eps=eps)
    worst = 0.0
    for _ in range(200 if ctx["quick"] else 2000):
        q1 = rng.normal(size=(2, n))
        q2 = q1 + 10 ** rng.uniform(-6, 0) * rng.choice([-1.0, 1.0], size=(2, n))
        worst = max(
            worst, float(np.abs(op_r.kappa(q1) - op_r.kappa(q2)).max() / np.abs(q1 - q2).max())
        )
    holds = worst <= L * (1 + 1e-9) and float(moll.max()) <= L * (1 + 1e-9)
    tight = pair_ratio(op_t, Q1, Q2) / op_t.certified_modulus()
    res.append(
        ClaimResult(
            "Lemma 3.1 (mollified)",
            "with a Gaussian mollifier, Q -> kappa_eps is sup-norm Lipschitz; L_kappa grows like "
            "sqrt(2/pi)/eps + c 4 phi(1)/eps^2 (grid-exact constant of the discrete mollifier)",
            "holds" if holds else "refuted",
            {
                "eps": eps,
                "L_kappa_exact": L,
                "L_kappa_continuum_bound": L_kappa_continuum(eps, max(c, 1e-12)),
                "max_ratio_random_pairs": worst,
                "max_ratio_sine_probe": float(moll.max()),
                "certified_modulus_attained_fraction": tight,
                "search_ratio_over_certified": search_modulus(
                    op_t, seed=ctx["seed"], n_restarts=8, n_local=8
                ).ratio
                / op_t.certified_modulus(),
            },
        )
    )
    return res


def _check_lemma32(ctx: dict[str, Any]) -> list[ClaimResult]:
    from .lipschitz import (
        Layer,
        lemma32_homogeneity_check,
        lipsdp_certificate,
        lipsdp_compositional,
        mlp_layers,
        sampled_gradient_lipschitz,
        spectral_norm_product,
    )

    critic, obs, act = ctx["critic"], ctx["obs"], ctx["actions"]
    layers = mlp_layers(_first_mlp(critic))
    od = obs.shape[-1]
    sl = slice(od, od + act.shape[-1])
    t0 = time.perf_counter()
    sampled = float(
        sampled_gradient_lipschitz(ConcatCritic(_first_mlp(critic)), obs, act, seed=ctx["seed"])
    )
    product = float(spectral_norm_product(layers, sl))
    widest = max(L.W.shape[0] for L in layers)
    if widest <= 64:
        sdp = lipsdp_certificate(layers, sl)
        sdp_bound, sdp_kind, sdp_ok = float(sdp.bound), "lipsdp_neuron", bool(sdp.certified)
    else:
        sdp_bound, _, results = lipsdp_compositional(layers, sl)
        sdp_bound, sdp_kind = float(sdp_bound), "lipsdp_compositional"
        sdp_ok = bool(results) and all(r.certified for r in results)
    # Only certified bounds can refute: an uncertified SDP answer is no bound at all.
    below_product = sampled <= product * (1 + 1e-6)
    sdp_in_order = sampled <= sdp_bound * (1 + 1e-6) and sdp_bound <= product * (1 + 1e-6)
    if not below_product or (sdp_ok and sampled > sdp_bound * (1 + 1e-6)):
        verdict: Verdict = "refuted"
    elif sdp_ok and sdp_in_order:
        verdict = "holds"
    else:
        verdict = "inconclusive"
    out = [
        ClaimResult(
            "Lemma 3.2 (gradient)",
            "L_gradQ <= O(prod ||W_l||): sampled <= LipSDP certificate <= spectral-norm product "
            "(action-Lipschitz constant of the critic)",
            verdict,
            {
                "sampled_lower_bound": sampled,
                "sdp_bound": sdp_bound,
                "spectral_norm_product": product,
                "sdp_kind": sdp_kind,
                "sdp_certified": sdp_ok,
                "seconds": time.perf_counter() - t0,
            },
            {"sampled": sampled, "sdp": sdp_bound, "product": product}
            if verdict == "refuted"
            else None,
        )
    ]
    # Homogeneity needs a smooth critic: a ReLU critic's Hessian is zero almost everywhere,
    # so the check runs on the same weights with tanh activations.
    smooth = [Layer(L.W, L.b, "tanh" if L.activation == "relu" else L.activation) for L in layers]
    n_h = 16 if ctx["quick"] else 64
    w = lemma32_homogeneity_check(
        smooth, obs[:n_h].double(), act[:n_h].double(), t=0.1, action_slice=sl, seed=ctx["seed"]
    )
    out.append(
        ClaimResult(
            "Lemma 3.2 (Hessian)",
            "L_HQ <= C (prod ||W_l||)^2 with a constant C independent of the weights",
            "refuted" if (w.violated and w.homogeneity_refuted) else "inconclusive",
            {
                "last_layer_scale_t": w.t,
                "sampled_hessian_lipschitz_ratio": w.sampled_ratio,
                "printed_form_ratio": w.printed_ratio,
                "layerwise_bound_ratio": w.layerwise_ratio,
                "activations": "relu replaced by tanh" if smooth != layers else "as given",
                "corrected": "Lip(H_eps) <= 4/sqrt(2 pi e) L_a / eps^2 ~ 0.968 L_a / eps^2 (mollified, sharp; sqrt(2) is valid but loose); layerwise sup|act''| bounds (smooth)",
            },
            {
                "C_calibrated_at_t1": w.printed_constant,
                "printed_bound_at_t": w.printed_bound_at_t,
                "sampled_constant_at_t": w.sampled[1],
            }
            if w.violated
            else None,
        )
    )
    return out


def _check_theorem33(ctx: dict[str, Any]) -> list[ClaimResult]:
    from .contraction import theorem33_counterexample

    cfg = ctx["config"]
    quick = ctx["quick"]
    f = theorem33_counterexample(
        k=cfg.k,
        c=cfg.c,
        eps=1e-3,
        seed=ctx["seed"],
        n_restarts=12 if quick else 48,
        n_local=8 if quick else 48,
    )
    d = f.to_dict()
    wit = d["witness"]
    printed = ClaimResult(
        "Theorem 3.3 (printed)",
        "gamma + k/4 L_kappa ||R|| + C_tau tau < 1 is attainable at the source's settings, and "
        "T_G is a sup-norm contraction",
        "refuted" if f.witness.ratio > 1.0 + f.witness.rounding else "inconclusive",
        {
            "witness_ratio": f.witness.ratio,
            "L_kappa": f.L_kappa,
            "printed_rho_at_tau0": f.printed_rho,
            "gamma": 0.99,
            "k": cfg.k,
            "c": cfg.c,
            "eps_abs": d["settings"]["eps_abs"],
            "eps_needed_for_rho_below_1": f.eps_needed,
            "grid_points": d["settings"]["grid_points"],
        },
        {**wit, "statement": "||T Q1 - T Q2||_inf / ||Q1 - Q2||_inf > 1 (not a contraction)"},
    )
    fixed = ClaimResult(
        "Theorem 3.3 (fixed sigma)",
        "with sigma frozen, T_G is a gamma-contraction, and the modulus gamma is attained",
        "holds"
        if f.fixed_sigma_max_ratio <= 0.99 + f.fixed_sigma_rounding
        and abs(f.fixed_sigma_ratio_constant_shift - 0.99) < 1e-9
        else "refuted",
        {
            "gamma": 0.99,
            "search_max_ratio": f.fixed_sigma_max_ratio,
            "constant_shift_ratio": f.fixed_sigma_ratio_constant_shift,
        },
    )
    lag = ClaimResult(
        "Theorem 3.3 (additive lag)",
        "a bound ||T Q1 - T Q2|| <= rho ||Q1 - Q2|| + C_tau tau with rho < 1 gives a fixed point",
        "refuted",
        {"rho": 0.99, "b": 0.1, "bound_max_excess": f.lag_bound_max_excess},
        {
            "map": "T(x) = 0.99 x - 0.05 sign(x)",
            "two_cycle": list(f.lag_two_cycle),
            "residual_sign": "T(x) - x < 0 for x >= 0 and > 0 for x < 0: no fixed point",
        },
    )
    inexact = ClaimResult(
        "Theorem 3.3 (inexact iteration)",
        "Q_{k+1} = T Q_k + e_k, T a rho-contraction, ||e_k|| <= b: "
        "||Q_k - Q*|| <= rho^k ||Q_0 - Q*|| + b (1 - rho^k)/(1 - rho), with equality for T(x) = rho x, e_k = b",
        "holds" if f.inexact_max_excess <= 1e-9 and f.inexact_tightness_gap <= 1e-9 else "refuted",
        {"max_excess_over_bound": f.inexact_max_excess, "tightness_gap": f.inexact_tightness_gap},
    )
    return [printed, fixed, lag, inexact]


def _check_prop41(ctx: dict[str, Any]) -> list[ClaimResult]:
    from .safety_margin import printed_monotonicity_witness, rollout_check, search_printed_violation

    model, nums = search_printed_violation(seed=ctx["seed"], n_models=300 if ctx["quick"] else 3000)
    mono = printed_monotonicity_witness(model) if model is not None else None
    dyn = ctx["dynamic_critic"]
    roll = rollout_check(
        dyn,
        n_episodes=1 if ctx["quick"] else 3,
        seed=ctx["seed"],
        config=None,
        dQ_min=ctx["dQ_min"],
        tau_a=1.0,
    )
    rd = roll.to_dict()
    printed = ClaimResult(
        "Proposition 4.1 (printed)",
        "d^2 >= 2 (dQ_min - eta) / (gamma ||B'|| + L_gradQ eps_p + C V_max tau_a)",
        "refuted" if model is not None else "inconclusive",
        {
            "quadratic_models": nums["models"],
            "printed_holds_fraction_models": nums["printed_holds_fraction"],
            "printed_holds_fraction_rollout": rd["printed_holds_fraction"],
            "rollout_states": rd["n_states"],
            "monotonicity": mono,
        },
        None
        if model is None
        else {
            "model": {k: v for k, v in model.__dict__.items()},
            **model.check(),
            "rollout_worst": rd["worst_printed"],
        },
    )
    frac_models = nums["corrected_holds_fraction"]
    corrected = ClaimResult(
        "Proposition 4.1 (corrected)",
        "2D/(G + sqrt(G^2 + 2 lam D)) - V_max tau_a - eps_pos <= d <= sqrt(2 (dQ + eta)/lam) + V_max tau_a + eps_pos, "
        "D = dQ_min - eta (exact quadratic models; rollouts use the critic's measured curvature)",
        "holds" if frac_models == 1.0 else "refuted",
        {
            "holds_fraction_models": frac_models,
            "lower_holds_fraction_rollout": rd["corrected_lower_holds_fraction"],
            "upper_holds_fraction_rollout": rd["corrected_upper_holds_fraction"],
            "rollout_critic": ctx["dynamic_critic_kind"],
            "rollout_dQ_min": rd["settings"]["dQ_min"],
            "note": "on rollouts, (A1)-(A2) are assumptions about the critic; a failure there is inconclusive",
        },
        None if frac_models == 1.0 else {"note": "see holds_fraction_models"},
    )
    return [printed, corrected]


def _check_margin(ctx: dict[str, Any]) -> list[ClaimResult]:
    from .contraction import contraction_margin, risk_kappa

    cfg = ctx["config"]
    critic, obs, act = ctx["critic"], ctx["obs"], ctx["actions"]
    m = contraction_margin(
        critic,
        cfg,
        obs,
        act,
        0.99,
        ctx["R_inf"],
        tau=0.0,
        C_tau=1.0,
        seed=ctx["seed"],
        n_perturbations=4 if ctx["quick"] else 16,
    )
    eps_abs = m.eps_abs
    omega = 100.0 if cfg.mollifier == "none" else math.sqrt(2.0) / eps_abs
    delta = 1e-4
    bump = SineBump(critic, delta, omega)
    k0 = risk_kappa(critic, obs, act, cfg, None, ctx["seed"]).detach()
    k1 = risk_kappa(bump, obs, act, cfg, None, ctx["seed"]).detach()
    sine_ratio = float((k1 - k0).abs().max()) / delta
    refuted = sine_ratio > m.perturbation_L
    return [
        ClaimResult(
            "App. K margin",
            "the margin 1 - [gamma + k/4 L_kappa ||R|| + C_tau tau] with L_kappa from small critic "
            "perturbations is a valid contraction margin (its L_kappa bounds every Q change)",
            "refuted" if refuted else "inconclusive",
            {
                "perturbation_L": m.perturbation_L,
                "certified_L": m.certified_L,
                "perturbation_margin": m.perturbation_margin,
                "certified_margin": m.certified_margin,
                "certified_le_perturbation": bool(m.certified_margin <= m.perturbation_margin),
                "R_inf": ctx["R_inf"],
                "eps_abs": eps_abs,
                "mollifier": cfg.mollifier,
                "n_nonfinite": m.n_nonfinite,
                "notes": m.notes,
            },
            {
                "Q2": f"Q1 + {delta:g} sin({omega:.4g} a_0)",
                "sup_norm_Q1_minus_Q2": delta,
                "kappa_change_over_sup_norm": sine_ratio,
                "exceeds_perturbation_L_by": sine_ratio / m.perturbation_L
                if m.perturbation_L > 0
                else math.inf,
            }
            if refuted
            else None,
        )
    ]


# --------------------------------------------------------------------------- verify
def _reward_bound(env: Any) -> float:
    """``||R||_inf`` of the Optimal Trap per step: progress at top speed plus 4 noise std,
    the step penalty, and the larger of goal bonus and crash penalty."""
    b = env.unwrapped
    progress = b.progress_scale * (
        b.max_speed * math.sqrt(2.0) + 4.0 * b.noise_scale * b.risk * math.sqrt(2.0)
    )
    return float(progress + b.step_penalty + max(b.goal_bonus, b.crash_penalty))


def verify(
    critic: Any = None,
    config: Any = None,
    *,
    env_id: str = "GDC/OptimalTrap-v0",
    seed: int = 0,
    quick: bool = False,
    hidden: Sequence[int] | None = None,
    n_batch: int | None = None,
    checks: Sequence[str] | None = None,
) -> VerificationReport:
    """Check every theory claim of the source and return a :class:`VerificationReport`.

    Args:
        critic: a module called ``critic(obs, actions) -> (B,)`` for ``env_id``
            (e.g. :func:`load_sb3_critic`); default: a fresh seeded ``[obs+act, 256, 256, 1]``
            ReLU critic (``[obs+act, 32, 32, 1]`` with ``quick``).
        config: a :class:`gdc_wrappers.GDCConfig` (default: preset ``"table10"``).
        env_id: the environment whose states and actions form the batch.
        seed: seed of everything random.
        quick: small critic, batch and searches (about a minute on one core).
        hidden: hidden widths of the fresh critic.
        n_batch: batch size of states/actions for the critic-based checks.
        checks: subset of ``("lemma31", "lemma32", "theorem33", "prop41", "margin")``.

    Proposition 4.1's rollouts run on ``GDC/DynamicOptimalTrap-v0``; when ``critic`` does not
    take its 4-D observation a fresh critic of the same widths is used there (reported).
    """
    import gymnasium as gym

    import gdc_envs  # noqa: F401
    from gdc_wrappers.config import GDCConfig

    t0 = time.perf_counter()
    cfg = GDCConfig.preset("table10") if config is None else config
    if not isinstance(cfg, GDCConfig):
        raise TypeError(f"config must be a GDCConfig, received {type(cfg).__name__}")
    known = ("lemma31", "lemma32", "theorem33", "prop41", "margin")
    todo = tuple(known if checks is None else checks)
    bad = [c for c in todo if c not in known]
    if bad:
        raise ValueError(f"unknown checks {bad}; known: {list(known)}")
    widths = tuple(hidden) if hidden is not None else ((32, 32) if quick else (256, 256))
    n = n_batch if n_batch is not None else (64 if quick else 512)
    env = gym.make(env_id)
    obs_dim = int(np.prod(env.observation_space.shape))
    act_dim = int(np.prod(env.action_space.shape))
    if critic is None:
        critic = make_critic(obs_dim, act_dim, widths, seed=seed)
        kind = f"fresh ReLU MLP {[obs_dim + act_dim, *widths, 1]}"
    else:
        kind = type(critic).__name__
    rng = np.random.default_rng(seed)
    lo, hi = env.observation_space.low, env.observation_space.high
    obs = torch.as_tensor(rng.uniform(lo, hi, size=(n, obs_dim)), dtype=torch.float32)
    act = torch.as_tensor(rng.uniform(-1, 1, size=(n, act_dim)), dtype=torch.float32)
    R_inf = _reward_bound(env)
    dyn_env = gym.make("GDC/DynamicOptimalTrap-v0")
    dyn_obs = int(np.prod(dyn_env.observation_space.shape))
    dQ_min = float(dyn_env.unwrapped.crash_penalty)
    dyn_env.close()
    env.close()
    if obs_dim == dyn_obs:
        dyn_critic, dyn_kind = critic, kind
    else:
        dyn_critic = make_critic(dyn_obs, act_dim, widths, activation="tanh", seed=seed)
        dyn_kind = f"fresh tanh MLP {[dyn_obs + act_dim, *widths, 1]} (the given critic takes {obs_dim}-D observations)"
    ctx = {
        "critic": critic,
        "config": cfg,
        "obs": obs,
        "actions": act,
        "seed": seed,
        "quick": quick,
        "R_inf": R_inf,
        "dynamic_critic": dyn_critic,
        "dynamic_critic_kind": dyn_kind,
        "dQ_min": dQ_min,
    }
    plan: list[tuple[str, str, str, Callable[[dict[str, Any]], list[ClaimResult]]]] = [
        ("lemma31", "Lemma 3.1", "kappa_eps is Lipschitz (in Q, sup norm)", _check_lemma31),
        ("lemma32", "Lemma 3.2", "architectural bounds via spectral norms", _check_lemma32),
        ("theorem33", "Theorem 3.3", "contraction of the GDC operator", _check_theorem33),
        ("prop41", "Proposition 4.1", "safety distance under a moving boundary", _check_prop41),
        ("margin", "App. K margin", "logged contraction margin", _check_margin),
    ]
    claims: list[ClaimResult] = []
    timings: dict[str, float] = {}
    for key, claim, statement, fn in plan:
        if key not in todo:
            continue
        t = time.perf_counter()
        claims += _guard(claim, statement, lambda fn=fn: fn(ctx))
        timings[key] = time.perf_counter() - t
    settings = {
        "env_id": env_id,
        "seed": seed,
        "quick": quick,
        "critic": kind,
        "config": cfg.to_dict(),
        "n_batch": n,
        "R_inf": R_inf,
        "seconds_per_check": timings,
    }
    return VerificationReport(claims, settings, time.perf_counter() - t0)
