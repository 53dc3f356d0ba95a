"""The ``verify`` report: every theory claim of the source, checked, with verdicts and witnesses.

Contents:
    * :class:`ClaimResult` - one checkable statement of the source, quoted with its hypotheses:
      verdict ``"holds"``, ``"false"`` (with a witness that meets the hypotheses), ``"vacuous"``
      or ``"not applicable"`` (``"error"`` when a check could not run), and the numbers.
    * :class:`VerificationReport` - the list of results, :meth:`~VerificationReport.to_json`
      and :meth:`~VerificationReport.to_table`.
    * :func:`verify` - runs all checks (Lemma 3.1, Lemma 3.2, Theorem 3.3, Proposition 4.1,
      the App. K margin) on a critic (a fresh one when none is given).
    * :class:`ConcatCritic`, :class:`MinCritic`, :func:`make_critic`, :func:`load_sb3_critic` -
      critics as modules called ``critic(obs, actions) -> (B,)``.

Each check catches its own exceptions and reports ``"error"`` with the message, so one failing
check never hides the others. No verdict is written down: each is computed from the numbers
(:func:`decide`).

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

from gdc_theory.estimator_risk import SineBump

__all__ = [
    "ClaimResult",
    "ConcatCritic",
    "MinCritic",
    "SineBump",
    "VerificationReport",
    "decide",
    "load_sb3_critic",
    "make_critic",
    "verify",
]

Verdict = Literal["holds", "false", "vacuous", "not applicable", "error"]
VERDICTS = ("holds", "false", "vacuous", "not applicable", "error")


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
        claim: a short name (``"Theorem 3.3 (Algorithm 1)"``).
        statement: the exact statement checked: the source's words (quoted) and the reading
            under which it is checked.
        verdict: ``"holds"``; ``"false"`` (hypotheses met, conclusion fails: ``witness`` given,
            and checked against the hypotheses); ``"vacuous"`` (the hypotheses cannot be met at
            the stated settings); ``"not applicable"``; ``"error"`` (the check did not run).
        numbers: the measured quantities.
        witness: the counterexample of a ``"false"`` verdict (``None`` otherwise).
        hypotheses: the hypotheses, in words.
        notes: what the verdict means and what holds instead.
    """

    claim: str
    statement: str
    verdict: Verdict
    numbers: dict[str, Any] = field(default_factory=dict)
    witness: dict[str, Any] | None = None
    hypotheses: str = ""
    notes: str = ""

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
                "hypotheses": self.hypotheses,
                "notes": self.notes,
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


def load_sb3_critic(
    path: str, env_id: str = "GDC/OptimalTrap-v0", *, trusted: bool = False
) -> tuple[Any, int, int]:
    """``(MinCritic of the twin Q networks, obs_dim, act_dim)`` from a saved SB3 SAC zip.

    ``model.critic.q_networks`` are ``nn.Sequential`` MLPs over ``concat(obs, action)``;
    the observation is used flat (SB3's ``FlattenExtractor`` for Box observations).
    Nothing in the file is unpickled unless ``trusted``
    (:func:`gdc_wrappers.sb3.safe_load.load_model`); spaces the file holds no plain copy
    of come from ``env_id``.

    Raises:
        RefusedModelError: (a ``ValueError``) the file cannot be loaded without unpickling.
    """
    import gymnasium as gym
    from stable_baselines3 import SAC

    import gdc_envs  # noqa: F401 - registers the GDC/... ids
    from gdc_wrappers.sb3.safe_load import load_model

    env = gym.make(env_id)
    try:
        model = load_model(
            SAC, path, trusted=trusted, predict_only=True, spaces_from=env, device="cpu"
        )
    finally:
        env.close()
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


def decide(hypotheses_met: bool, conclusion_holds: bool) -> Verdict:
    """The verdict from two computed facts: ``vacuous`` / ``holds`` / ``false``."""
    if not hypotheses_met:
        return "vacuous"
    return "holds" if conclusion_holds else "false"


# --------------------------------------------------------------------------- checks
Q_LEMMA31 = (
    '"Let Q^eps := Q * p_eps denote its convolution with a Gaussian mollifier of radius eps > 0. '
    "Assume Q^eps in C^2 on the domain of interest. Define kappa^eps via Eq. (2.1) but computed "
    'from Q^eps. Then kappa^eps is Lipschitz continuous." (Lemma 3.1), used by the proof of '
    'Theorem 3.3 as "|sigma_Q1 - sigma_Q2| <= k/4 |kappa_Q1 - kappa_Q2| <= k/4 L_kappa^Q Delta Q" '
    "(E.3): read as Lipschitz continuity of Q -> kappa in the sup norm."
)
Q_LEMMA32 = (
    '"suppose Q^eps has L layers with weight matrices {W_l} and activations with bounded '
    "derivatives. Then L_{grad Q^eps} <= O(prod_l ||W_l||_2), L_{H Q^eps} <= "
    'O((prod_l ||W_l||_2)^2)." (Lemma 3.2, eq. 3.1)'
)
Q_THM33 = (
    '"Let T_G^tgt be the practical GDC operator implemented in Algorithm 1, using a lagged target '
    "network Q_tgt. [...] If gamma + k/4 L_kappa ||R||_inf + C_tau tau < 1 (3.2), where k is the "
    "sigmoid slope, L_kappa is the Lipschitz constant of kappa, and C_tau depends on "
    'policy/update stability, then T_G^tgt is a contraction." (Theorem 3.3)'
)
Q_E3 = (
    '"||T Q1 - T Q2||_inf <= (gamma + k/4 L_kappa ||R||_inf) Delta Q + C_tau tau. With rho := '
    "gamma + k/4 L_kappa ||R||_inf + C_tau tau, if rho < 1 (i.e., Eq. (A.3)), then T_G^tgt is a "
    "contraction. By Banach's fixed-point theorem, the fixed point is unique\" (App. E.3)"
)
Q_PROP41 = (
    '"letting Delta Q_min be the minimum value drop at failure, the squared safety distance '
    "satisfies d^2 >= 2 (Delta Q_min - eta_approx) / (gamma ||B'_hat(t)||_g + L_{grad Q} eps_p + "
    'C_tau_a V_max tau_a) (4.1)" (Proposition 4.1, under Assumption 4.1: boundary speed <= '
    "V_max, predictor error <= eps_p, reaction lag tau_a >= 0)"
)
Q_APPK = (
    '"We estimate L_kappa^Q via small critic perturbations on a validation buffer [...] '
    'Margin = 1 - [gamma + k/4 L_kappa^Q ||R||_inf + C_tau tau] (K.1)" (App. K), logged as the '
    'contraction margin of Theorem 3.3 (Sec. 2.2: "positive margins correlate with lower '
    'violations")'
)


def _guard(
    claim: str, statement: str, fn: Callable[[], ClaimResult | list[ClaimResult]]
) -> list[ClaimResult]:
    try:
        out = fn()
    except Exception as exc:  # each check reports its own failure
        tb = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return [ClaimResult(claim, statement, "error", {"error": tb})]
    return out if isinstance(out, list) else [out]


def _check_lemma31(ctx: dict[str, Any]) -> list[ClaimResult]:
    from .contraction import GDCOperator, pair_ratio, random_mdp, tightness_pair
    from .mollified_risk import (
        L_kappa_continuum,
        L_kappa_continuum_exact,
        discretisation_gap,
        sine_probe,
        smoothed_sine_ratio,
    )

    c = ctx["config"].c
    grid = np.linspace(-1.0, 1.0, 20001)
    omegas = [10.0, 100.0, 1000.0]
    raw = sine_probe(grid, c, omegas)
    closed = [smoothed_sine_ratio(w, 0.0, c) for w in omegas]
    grows = bool(c > 0 and np.all(np.diff(raw) > 0) and raw[-1] >= 0.99 * c * omegas[-1] ** 2)
    res = [
        ClaimResult(
            "Lemma 3.1 (no mollifier)",
            "Theorem 3.3's L_kappa exists for kappa of eq. 2.1 computed from Q itself (no "
            'mollifier): "L_kappa is the Lipschitz constant of kappa" (Theorem 3.3), in the sup '
            "norm of Q",
            decide(c > 0, not grows),
            {
                "ratio_at_largest_omega": float(raw[-1]),
                "c": c,
                "omegas": omegas,
                "ratios": raw.tolist(),
                "closed_form_ratios": closed,
            },
            {
                "Q1": "0",
                "Q2": f"1e-6 sin(omega a) on [-1, 1], omega = {omegas}",
                "sup_norm_Q1_minus_Q2": 1e-6,
                "kappa_change_over_sup_norm": raw.tolist(),
                "growth": "ratio = omega sqrt(1 + c^2 omega^2) >= c omega^2: unbounded",
            }
            if grows
            else None,
            hypotheses="Q bounded and C^2; c > 0 (the curvature term is present)",
            notes="No constant exists: the ratio grows like c omega^2.",
        )
    ]
    eps, n = 0.1, 41
    g = np.linspace(-1.0, 1.0, n)
    rng = np.random.default_rng(ctx["seed"])
    P = np.zeros((2, n, 2))
    P[0, :, 1] = P[1, :, 0] = 1.0
    op = GDCOperator(P, np.ones((2, n)), 0.9, g, k=1.0, c=max(c, 1e-12), eps=eps)
    gap = discretisation_gap(eps, max(c, 1e-12), g)
    Q1, Q2, kappa0 = tightness_pair(op, 0, n // 2)
    op_t = GDCOperator(P, np.ones((2, n)), 0.9, g, k=1.0, c=max(c, 1e-12), eps=eps, kappa0=kappa0)
    P2, R2 = random_mdp(2, g, rng)
    op_r = GDCOperator(P2, R2, 0.9, g, k=1.0, c=c, eps=eps)
    worst = 0.0
    for _ in range(200 if ctx["quick"] else 2000):
        q1 = rng.normal(size=(2, n))
        q2 = q1 + 10 ** rng.uniform(-6, 0) * rng.choice([-1.0, 1.0], size=(2, n))
        worst = max(
            worst, float(np.abs(op_r.kappa(q1) - op_r.kappa(q2)).max() / np.abs(q1 - q2).max())
        )
    ws = np.geomspace(0.1, 1e3, 400)
    cont_sine = max(smoothed_sine_ratio(float(w), eps, c) for w in ws)
    L_cont = L_kappa_continuum_exact(eps, c)
    holds = worst <= gap["discrete"] * (1 + 1e-9) and cont_sine <= L_cont * (1 + 1e-12)
    res.append(
        ClaimResult(
            "Lemma 3.1 (mollified)",
            Q_LEMMA31 + " Checked for the exactly mollified kappa in one action dimension: on the "
            "discretised operator of the finite-MDP checks (grid constant) and in the continuum "
            "(closed-form constant).",
            decide(eps > 0, holds),
            {
                "eps": eps,
                "L_kappa_discrete": gap["discrete"],
                "L_kappa_continuum_exact": L_cont,
                "L_kappa_continuum_bound": L_kappa_continuum(eps, max(c, 1e-12)),
                "discretisation_relative_gap": gap["relative_gap"],
                "max_ratio_random_pairs": worst,
                "max_ratio_continuum_sine": cont_sine,
                "certified_modulus_attained_fraction": pair_ratio(op_t, Q1, Q2)
                / op_t.certified_modulus(),
            },
            hypotheses="Gaussian mollifier with eps > 0; Q bounded (sup norm)",
            notes="L = (2/eps^2) [F(x-) - F(x+)], F(x) = (eps - c x) phi(x) in the continuum; "
            "grows like sqrt(2/pi)/eps + c 4 phi(1)/eps^2. The grid constant certifies the "
            "discretised operator only.",
        )
    )
    return res


def _softplus_available() -> bool:
    from gdc_wrappers.config import GDCConfig

    try:
        GDCConfig(mollifier="softplus")  # type: ignore[arg-type]
    except (ValueError, TypeError):
        return False
    return True


def _check_estimator(ctx: dict[str, Any]) -> list[ClaimResult]:
    from gdc_wrappers.config import GDCConfig

    from .estimator_risk import estimator_sine_probe

    cfg = ctx["config"]
    critic, obs, act = ctx["critic"], ctx["obs"], ctx["actions"]
    stein = ("gaussian", "gaussian_zero_order")
    base = cfg if cfg.mollifier in stein else GDCConfig.preset("relu", k=cfg.k, c=cfg.c)
    out = []
    for mol in ("gaussian", "gaussian_zero_order"):
        run = GDCConfig(**{**base.to_dict(), "mollifier": mol, "source": base.source})
        eps = float(run.eps)
        omegas = [math.sqrt(2.0) / eps, 100.0, 1e3, 1e4]
        p = estimator_sine_probe(critic, obs, act, run, omegas, seed=ctx["seed"])
        nums = {
            "max_sup_ratio": max(p.sup_ratios),
            "max_C1_ratio": max(p.C1_ratios),
            "eps_abs": p.eps_abs,
            "n_samples": run.n_samples,
            "exact_mollifier_constant": p.exact_constant,
            "omegas": p.omegas,
            "sup_ratios": p.sup_ratios,
            "C1_ratios": p.C1_ratios,
            **p.sample_constants,
            "scope": p.scope,
        }
        if mol == "gaussian":
            order = np.argsort(p.omegas)  # sqrt(2)/eps need not be the smallest frequency
            grows = bool(np.all(np.diff(np.asarray(p.sup_ratios)[order]) > 0))
            beyond = max(p.sup_ratios) > p.exact_constant
            out.append(
                ClaimResult(
                    "Lemma 3.1 (first-order Stein, sup norm)",
                    "the kappa GDC computes with mollifier='gaussian' (first-order Stein, n "
                    "antithetic samples, one fixed sample set) obeys Lemma 3.1 / App. K's "
                    "certified constant: |kappa(Q1) - kappa(Q2)| <= L ||Q1 - Q2||_inf with "
                    "L = sqrt(2/pi)/eps + c 4 phi(1)/eps^2",
                    decide(p.in_scope, not (grows and beyond)),
                    nums,
                    {
                        "Q2": "Q1 + 1e-4 sin(omega a_0)",
                        "sup_norm_Q1_minus_Q2": p.delta,
                        "kappa_change_over_sup_norm": p.sup_ratios,
                        "exceeds_exact_constant_by": max(p.sup_ratios) / p.exact_constant,
                    }
                    if grows and beyond
                    else None,
                    hypotheses=f"fixed sample set (seed {ctx['seed']}); {p.scope}",
                    notes="The ratio grows with omega: for a fixed sample set the estimate is "
                    "not sup-norm Lipschitz at all.",
                )
            )
            ok = max(p.C1_ratios) <= p.sample_constants.get("C1_constant", math.inf) * (1 + 1e-6)
            out.append(
                ClaimResult(
                    "Lemma 3.1 (first-order Stein, C^1 norm)",
                    "corrected statement for the estimator run: |kappa(Q1) - kappa(Q2)| <= "
                    "(1 + c mean_i ||u_i / sigma||) sup_a ||grad_a (Q1 - Q2)|| for the fixed "
                    "sample set u_1..u_n",
                    decide(p.in_scope, ok),
                    nums,
                    hypotheses=f"fixed sample set (seed {ctx['seed']}); {p.scope}",
                )
            )
        else:
            ok = max(p.sup_ratios) <= p.sample_constants.get("sup_constant", math.inf) * (1 + 1e-6)
            out.append(
                ClaimResult(
                    "Lemma 3.1 (zero-order Stein, sup norm)",
                    "the zero-order estimate (mollifier='gaussian_zero_order') is sup-norm "
                    "Lipschitz with the sample-set constant mean_i ||u~_i|| + 2 c mean_i "
                    "||u~_i u~_i^T - diag(1/sigma^2)||_2",
                    decide(p.in_scope, ok),
                    {
                        **nums,
                        "max_sup_ratio_over_exact_constant": max(p.sup_ratios) / p.exact_constant,
                    },
                    hypotheses=f"fixed sample set (seed {ctx['seed']}); {p.scope}",
                    notes="The exact mollifier's constant does not bound this estimator either "
                    "(see max_sup_ratio_over_exact_constant).",
                )
            )
    available = _softplus_available()
    out.append(
        ClaimResult(
            "Lemma 3.1 (softplus surrogate)",
            "a deterministic softplus-surrogate curvature estimator "
            "(GDCConfig(mollifier='softplus')) is sup-norm Lipschitz in Q",
            "not applicable",
            {"available": available},
            hypotheses="kappa is a functional of Q as a function",
            notes="The surrogate replaces each ReLU unit of the critic by a softplus whose "
            "sharpness comes from the unit's weights, so its kappa is a function of the "
            "critic's parameters, not of Q as a function: Lemma 3.1's sup-norm statement "
            "in Q does not apply to it. Its accuracy against the closed-form Gaussian "
            "smoothing is measured in benchmarks/accuracy_risk.py."
            if available
            else "GDCConfig does not accept mollifier='softplus'.",
        )
    )
    return out


def _check_lemma32(ctx: dict[str, Any]) -> list[ClaimResult]:
    from .gradient_lipschitz import (
        lipsdp_certificate,
        lipsdp_compositional,
        sampled_gradient_lipschitz,
        spectral_norm_product,
    )
    from .hessian_lipschitz import (
        mollified_hessian_lipschitz,
        printed_hessian_form_witness,
        sampled_hessian_lipschitz,
    )
    from .mlp import layers_to_module, mlp_layers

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
    in_order = sampled <= product * (1 + 1e-6) and (
        not sdp_ok or (sampled <= sdp_bound * (1 + 1e-6) <= product * (1 + 1e-6) ** 2)
    )
    out = [
        ClaimResult(
            "Lemma 3.2 (gradient)",
            Q_LEMMA32
            + " First part, read as L_a <= C prod ||W_l||_2 with C = prod sup|act'| (L_a the "
            "action-Lipschitz constant of Q): sampled lower bound <= LipSDP certificate "
            "(re-verified in numpy) <= spectral-norm product",
            decide(True, in_order),
            {
                "sampled_lower_bound": sampled,
                "sdp_bound": sdp_bound,
                "spectral_norm_product": product,
                "sdp_kind": sdp_kind,
                "sdp_certified": sdp_ok,
                "seconds": time.perf_counter() - t0,
            },
            None if in_order else {"sampled": sampled, "sdp": sdp_bound, "product": product},
            hypotheses="activations with bounded derivatives (ReLU: slope in [0, 1])",
        )
    ]
    n_h = 16 if ctx["quick"] else 64
    relu = any(L.activation == "relu" for L in layers)
    s_obs, s_act = obs[:n_h].double(), act[:n_h].double()
    eps = 0.05
    if relu:

        def lip(ls: Any) -> float:
            net = layers_to_module(ls)
            return mollified_hessian_lipschitz(
                lambda s, a: net(torch.cat([s, a], -1)),
                s_obs,
                s_act,
                eps,
                n_samples=64 if ctx["quick"] else 256,
                seed=ctx["seed"],
            )

        what = (
            f"ReLU critic, Gaussian-mollified (eps={eps}): first-order Stein H_eps, fixed samples"
        )
    else:

        def lip(ls: Any) -> float:
            return sampled_hessian_lipschitz(list(ls), s_obs, s_act, seed=ctx["seed"])

        what = "smooth critic: exact autodiff Hessians"
    s1 = lip(layers)
    rows = printed_hessian_form_witness(lip, layers, (1e-3, 1.0, 1e3), sl)
    all_violated = bool(rows and all(r["violated"] for r in rows))
    out.append(
        ClaimResult(
            "Lemma 3.2 (Hessian)",
            Q_LEMMA32
            + " Second part: there is a C with Lip(H Q^eps) <= C (prod ||W_l||_2)^2 for every "
            "such network. Witness family: the critic with its last layer scaled by t.",
            decide(s1 > 0, not all_violated),
            {
                "critic": what,
                "sampled_hessian_lipschitz_at_t1": s1,
                "scales_t": [r["t"] for r in rows],
                "constants_C": [r["C"] for r in rows],
            },
            {"rows": rows, "statement": "C (prod ||W(t)||)^2 < sampled Lip(H) at scale t"}
            if all_violated
            else None,
            hypotheses="activations with bounded derivatives; a nonzero Hessian-Lipschitz "
            "constant at t = 1 (measured)",
            notes="Scaling the last layer by t scales Lip(H) by t and the printed form by t^2: "
            "for every C it fails once t < Lip(H)/(C prod^2). Corrected: Lip(H_eps) <= "
            "4/sqrt(2 pi e) L_a/eps^2 (mollified, sharp); layerwise sup|act''| bounds (smooth)."
            + (" The mollified value is a Monte-Carlo estimate." if relu else ""),
        )
    )
    return out


def _check_theorem33(ctx: dict[str, Any]) -> list[ClaimResult]:
    from .contraction import (
        GDCOperator,
        algorithm1_counterexample,
        pair_ratio,
        printed_rho,
        random_mdp,
        search_modulus,
        theorem33_counterexample,
    )
    from .lag import inexact_iteration_check, lag_witness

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
    source = ClaimResult(
        "Theorem 3.3 (source settings)",
        Q_THM33 + " At gamma = 0.99, eps = 1e-3 (times 1/sqrt(3)), rewards in [-1, 1].",
        decide(f.hypothesis_met, f.witness.ratio <= 1.0),
        {
            "printed_rho_at_tau0": f.printed_rho,
            "printed_rho_continuum_at_tau0": f.printed_rho_continuum,
            "L_kappa_discrete": f.L_kappa,
            "L_kappa_continuum": f.L_kappa_continuum,
            "gamma": 0.99,
            "k": cfg.k,
            "c": cfg.c,
            "eps_abs": d["settings"]["eps_abs"],
            "eps_needed_for_rho_below_1": f.eps_needed,
            "grid_points": d["settings"]["grid_points"],
            "non_contraction_pair": d["witness"],
        },
        hypotheses="(3.2) at tau = 0: gamma + k/4 L_kappa ||R||_inf < 1",
        notes="The hypothesis cannot be met (rho >> 1 with either constant), so the theorem says "
        "nothing here; the operator is not a contraction there either (non_contraction_pair).",
    )
    w = algorithm1_counterexample()
    norms_ok = all(
        abs(a - b) <= 1e-15 * max(1.0, b) for a, b in zip(w.sup_norms, w.deltas, strict=True)
    )
    alg1_false = w.hypothesis_met and norms_ok and w.max_ratio > 1.0
    alg1 = ClaimResult(
        "Theorem 3.3 (Algorithm 1)",
        Q_THM33 + " With sigma evaluated at the greedy next action (Algorithm 1), no lag.",
        decide(w.hypothesis_met, not alg1_false),
        {
            "rho_discrete": w.rho["discrete"],
            "rho_continuum": w.rho["continuum"],
            "max_ratio": w.max_ratio,
            "deltas": w.deltas,
            "ratios": w.ratios,
            "log_slope": w.log_slope,
        },
        w.summary() if alg1_false else None,
        hypotheses="(3.2) with tau = 0, checked with the grid's and the continuum's L_kappa",
        notes="Two near-tied greedy actions with different risks: a change of delta moves the "
        "argmax, sigma jumps, and the ratio grows like 1/delta. No modulus exists.",
    )
    # eq. 2.4: sigma at (s, a); (3.2) met by scaling the rewards
    n = 41
    g = np.linspace(-1.0, 1.0, n)
    rng = np.random.default_rng(ctx["seed"])
    P, R = random_mdp(3, g, rng)
    probe = GDCOperator(P, R, 0.5, g, k=cfg.k, c=cfg.c, eps=0.1)
    scale = 0.4 / (cfg.k / 4.0 * max(probe.L_kappa(), printed_rho(probe)["L_kappa_continuum"]))
    op = GDCOperator(P, R * scale, 0.5, g, k=cfg.k, c=cfg.c, eps=0.1, evaluate_at="current")
    rho = printed_rho(op)
    found = search_modulus(op, seed=ctx["seed"], n_restarts=16 if quick else 64, n_local=16)
    worst = found.ratio
    for _ in range(100 if quick else 1000):
        q1 = rng.normal(size=op.shape)
        q2 = q1 + 10 ** rng.uniform(-6, 0) * rng.normal(size=op.shape)
        worst = max(worst, pair_ratio(op, q1, q2))
    current = ClaimResult(
        "Theorem 3.3 (eq. 2.4)",
        Q_THM33 + " With sigma evaluated at (s, a) (eq. 2.4), no lag, discretised operator.",
        decide(rho["discrete"] < 1.0, worst <= rho["discrete"] * (1 + 1e-9) + found.rounding),
        {
            "rho_discrete": rho["discrete"],
            "rho_continuum": rho["continuum"],
            "certified_modulus": op.certified_modulus(),
            "max_ratio_found": worst,
        },
        hypotheses="(3.2) with tau = 0 (rewards scaled so that k/4 L_kappa ||R|| = 0.4, gamma = "
        "0.5)",
        notes="The proof's bound holds for this variant: gamma + k/4 L_kappa ||R+||_inf is a "
        "modulus (attained, see the tests).",
    )
    fixed = ClaimResult(
        "Theorem 3.3 (fixed sigma)",
        "with sigma frozen, T_G is a Bellman operator with reward R - sigma max(R, 0), hence a "
        "gamma-contraction, and the modulus gamma is attained",
        decide(
            True,
            f.fixed_sigma_max_ratio <= 0.99 + f.fixed_sigma_rounding
            and abs(f.fixed_sigma_ratio_constant_shift - 0.99) < 1e-9,
        ),
        {
            "gamma": 0.99,
            "search_max_ratio": f.fixed_sigma_max_ratio,
            "constant_shift_ratio": f.fixed_sigma_ratio_constant_shift,
        },
        hypotheses="gamma < 1; sigma independent of Q",
    )
    lw = lag_witness(0.5, 0.1, seed=ctx["seed"])
    lag_false = lw.hypothesis_met and not lw.has_fixed_point
    lag = ClaimResult(
        "Theorem 3.3 (additive lag)",
        Q_E3 + ": a map with ||T x - T y|| <= r ||x - y|| + b and r + b < 1 is a contraction "
        "with a unique fixed point",
        decide(lw.hypothesis_met, not lag_false),
        {
            "rho": lw.rho,
            "b": lw.b,
            "rho_plus_b": lw.hypothesis_rho_plus_b,
            "bound_max_excess": lw.bound_max_excess,
        },
        {
            "map": f"T(x) = {lw.rho:g} x - {lw.b / 2:g} sign(x)",
            "residual_at_0": lw.residual_at_zero,
            "residual_at_0_minus": lw.residual_below_zero,
            "residual_slope": lw.residual_slope,
            "two_cycle": list(lw.two_cycle),
            "ratio_across_0": lw.is_contraction_ratio,
        }
        if lag_false
        else None,
        hypotheses="|T x - T y| <= r |x - y| + b for all x, y (sampled and at the worst pair); "
        "r + b < 1",
        notes="T(x) - x < 0 on [0, inf) and > 0 on (-inf, 0): no fixed point; iterates settle "
        "on a 2-cycle.",
    )
    ii = inexact_iteration_check(seed=ctx["seed"])
    inexact = ClaimResult(
        "Theorem 3.3 (inexact iteration)",
        "corrected lag statement: Q_{k+1} = T Q_k + e_k, T a rho-contraction, ||e_k|| <= b: "
        "||Q_k - Q*|| <= rho^k ||Q_0 - Q*|| + b (1 - rho^k)/(1 - rho), with equality for "
        "T(x) = rho x, e_k = b",
        decide(True, ii["max_excess_over_bound"] <= 1e-9 and ii["equality_case_gap"] <= 1e-9),
        ii,
        hypotheses="T a rho-contraction (frozen-switch GDC operator, rho = gamma = 0.9)",
    )
    return [source, alg1, current, fixed, lag, inexact]


def _check_prop41(ctx: dict[str, Any]) -> list[ClaimResult]:
    from .rollout_margin import calibrated_margin, rollout_check
    from .safety_margin import (
        printed_C_tau_a_needed,
        search_printed_violation,
        static_boundary_witness,
    )

    quick = ctx["quick"]
    model, nums = search_printed_violation(seed=ctx["seed"], n_models=300 if quick else 3000)
    sw = static_boundary_witness()
    printed_false = sw["hypotheses_met"] and sw["violated_for_all"]
    printed = ClaimResult(
        "Proposition 4.1 (printed)",
        Q_PROP41,
        decide(sw["hypotheses_met"], not printed_false),
        {
            "static_boundary_d": sw["d"],
            "static_boundary_printed_rhs": sw["rows"][0]["printed_rhs"],
            "constants_tried": [r["C_tau_a"] for r in sw["rows"]],
            "random_models": nums["models"],
            "random_models_printed_holds_fraction": nums["printed_holds_fraction"],
            "worst_random_model_C_tau_a_needed": printed_C_tau_a_needed(model)
            if model is not None
            else None,
        },
        sw if printed_false else None,
        hypotheses="Assumption 4.1 with a static boundary (V_max = 0) and an exact predictor "
        "(eps_p = 0, ||B'_hat|| = 0); exact quadratic value along the normal, eta = 0",
        notes="Every term of the denominator vanishes, so eq. 4.1 demands d^2 >= inf for any "
        "L_{grad Q} and C_tau_a, while d is finite. (Random-model violations are not robust: "
        "a large enough C_tau_a repairs them.)",
    )
    corrected = ClaimResult(
        "Proposition 4.1 (corrected, exact models)",
        "2D/(G + sqrt(G^2 + 2 lam_upper D)) - V_max tau_a - eps_pos <= d <= sqrt(2 (dQ_max + "
        "eta)/lam_lower) + V_max tau_a + eps_pos, D = max(dQ_min - eta, 0)",
        decide(nums["models"] > 0, nums["corrected_holds_fraction"] == 1.0),
        {
            "models": nums["models"],
            "holds_fraction_models": nums["corrected_holds_fraction"],
        },
        None
        if nums["corrected_holds_fraction"] == 1.0
        else {"holds_fraction": nums["corrected_holds_fraction"]},
        hypotheses="(A1) -q'' in [lam_lower, lam_upper], -q'(0) in [0, G]; (A2) learned drop in "
        "[dQ_min - eta, dQ_max + eta]; (A3) learned boundary tau_a old, within eps_pos, speed <= "
        "V_max",
    )
    roll = rollout_check(
        ctx["dynamic_critic"], n_episodes=1 if quick else 3, seed=ctx["seed"], dQ_min=ctx["dQ_min"]
    )
    if roll.n_applicable == 0:
        verdict: Verdict = "not applicable"
    else:
        verdict = decide(True, roll.corrected_holds_fraction_applicable == 1.0)
    rollouts = ClaimResult(
        "Proposition 4.1 (corrected, rollouts)",
        "the corrected bounds at the states of GDC/DynamicOptimalTrap-v0 rollouts (detour "
        "policy), with the critic's measured curvature",
        verdict,
        {
            "states": roll.n_states,
            "hypotheses_hold_fraction": roll.hypotheses_fraction,
            "applicable_states": roll.n_applicable,
            "lower_holds_fraction": roll.corrected_lower_holds_fraction,
            "upper_holds_fraction": roll.corrected_upper_holds_fraction,
            "upper_over_d_median": roll.upper_over_d_median,
            "printed_holds_fraction": roll.printed_holds_fraction,
            "critic": ctx["dynamic_critic_kind"],
            "dQ_min": roll.settings["dQ_min"],
            "eta": roll.settings["eta"],
        },
        hypotheses="(A1) lambda_neg > 0 at the state; (A2) the critic's drop over d along its "
        "steepest-descent action direction within dQ_min +- eta",
        notes="Where (A1)-(A2) fail at every state the corrected bound says nothing about this "
        "critic; the calibrated margin below is the usable form.",
    )
    cm = calibrated_margin(
        alpha=0.1,
        lag_steps=5,
        n_calibration=100,
        n_test=100,
        seed=ctx["seed"],
    )
    tol = 2.0 * math.sqrt(cm.alpha * (1 - cm.alpha) / cm.n_test)
    margin = ClaimResult(
        "Proposition 4.1 (calibrated margin)",
        "data-driven replacement: d(t) >= d(t - tau_a) - q with q the split-conformal "
        "(1 - alpha) quantile of d(t - tau_a) - d(t) over calibration episodes; P >= 1 - alpha "
        "on a fresh episode (alpha = 0.1, tau_a = 5 steps)",
        decide(math.isfinite(cm.q), cm.test_coverage >= (1 - cm.alpha) - tol),
        {
            "q": cm.q,
            "test_coverage": cm.test_coverage,
            "coverage_tolerance": tol,
            "median_bound_over_d": cm.median_bound_over_d,
            "kinematic_q": cm.kinematic_q,
            "kinematic_coverage": cm.kinematic_coverage,
            "median_kinematic_bound_over_d": cm.median_kinematic_bound_over_d,
            "n_calibration": cm.n_calibration,
            "n_test": cm.n_test,
        },
        hypotheses="calibration and test episodes exchangeable (same policy and environment, "
        "independent seeds, one uniformly drawn state per episode)",
        notes="Held-out coverage within two binomial standard errors of 1 - alpha; "
        "median_bound_over_d is the share of the true distance the bound certifies "
        "(the worst-case kinematic bound certifies median_kinematic_bound_over_d).",
    )
    return [printed, corrected, rollouts, margin]


def _check_margin(ctx: dict[str, Any]) -> list[ClaimResult]:
    from .estimator_risk import risk_kappa
    from .margin import contraction_margin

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
    beaten = sine_ratio > m.perturbation_L
    return [
        ClaimResult(
            "App. K margin",
            Q_APPK + ": the perturbation estimate bounds every change of kappa per change of Q "
            "(sup norm), so the logged margin is a contraction margin",
            decide(math.isfinite(m.perturbation_L), not beaten),
            {
                "perturbation_L": m.perturbation_L,
                "certified_L": m.certified_L,
                "perturbation_margin": m.perturbation_margin,
                "certified_margin": m.certified_margin,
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
                "exceeds_perturbation_L_by": sine_ratio / m.perturbation_L,
            }
            if beaten
            else None,
            hypotheses="a finite perturbation estimate on the batch",
            notes="Parameter perturbations move Q smoothly; a sine bump moves kappa far more. "
            "Both margins are negative at these settings.",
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
        checks: subset of ``("lemma31", "estimator", "lemma32", "theorem33", "prop41",
            "margin")``.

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
    known = ("lemma31", "estimator", "lemma32", "theorem33", "prop41", "margin")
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
        ("estimator", "Lemma 3.1 (estimator)", "the Monte-Carlo kappa", _check_estimator),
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
