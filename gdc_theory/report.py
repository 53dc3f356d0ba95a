"""The ``verify`` report: every theory claim of the source, checked, with verdicts and witnesses.

Contents:
    * :class:`~gdc_theory.claims.base.ClaimResult` (re-exported) - one checkable statement of
      the source, quoted with its hypotheses: verdict ``"holds"``, ``"false"`` (with a witness
      that meets the hypotheses), ``"vacuous"`` or ``"not applicable"`` (``"error"`` when a
      check could not run), and the numbers.
    * :class:`VerificationReport` - the list of results, :meth:`~VerificationReport.to_json`
      and :meth:`~VerificationReport.to_table`.
    * :func:`verify` - runs all checks (Lemma 3.1, Lemma 3.2, Theorem 3.3, Proposition 4.1,
      the App. K margin) on a critic (a fresh one when none is given).
    * ``ConcatCritic``, ``MinCritic``, ``make_critic``, ``load_sb3_critic`` (re-exported from
      :mod:`gdc_theory.critics`) - critics as modules called ``critic(obs, actions) -> (B,)``.
    * ``SineBump``, ``decide`` (re-exported from :mod:`gdc_theory.estimator_risk` and
      :mod:`gdc_theory.claims.base`).

The checks live one module per claim in :mod:`gdc_theory.claims`. A check that raises is
reported as ``"error"`` with the message, so one failing check never hides the others. No
verdict is written down: each is computed from the numbers by its claim's verdict function
(such as :func:`~gdc_theory.claims.theorem33.source_settings_verdict`), which the tests call
as well.

Example:
    >>> report = verify(quick=True, seed=0)  # doctest: +SKIP
    >>> print(report.to_table())  # doctest: +SKIP
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from gdc_theory.claims import estimator, lemma31, lemma32, margin, prop41, theorem33
from gdc_theory.claims.base import CheckInputs, ClaimResult, decide, guard, jsonable
from gdc_theory.critics import ConcatCritic, MinCritic, load_sb3_critic, make_critic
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
            "settings": jsonable(self.settings),
            "seconds": self.seconds,
            "claims": [c.to_dict() for c in self.claims],
        }

    def to_json(self, indent: int | None = 2) -> str:
        """The report as JSON (standard JSON: non-finite numbers are strings)."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    def critic_use(self, c: ClaimResult) -> str:
        """How row ``c`` relates to the critic of the run: ``"-"`` (it uses none), ``"model"``
        (the model given), ``"fresh"`` (no model was given: a fresh critic), or
        ``"instead: ..."`` (a model was given and the row could not use it)."""
        if not c.critic:
            return "-"
        if c.critic == self.settings.get("critic"):
            return "model" if self.settings.get("critic_given") else "fresh"
        return "instead: " + c.critic

    def to_table(self, key_numbers: int = 3, width: int | None = None) -> str:
        """A plain-text table: claim, verdict and critic use (:meth:`critic_use`), then for each
        row what it tests, the reading, the hypotheses and the first ``key_numbers`` numbers,
        wrapped to ``width`` columns (default: the terminal's)."""
        import shutil
        import textwrap

        from gdc_theory.claims.base import KINDS

        width = width if width is not None else shutil.get_terminal_size((100, 24)).columns
        width = max(width, 40)
        head = [(c.claim, c.verdict, self.critic_use(c)) for c in self.claims]
        w0 = max(len("claim"), *(len(h[0]) for h in head))
        w1 = max(len("verdict"), *(len(h[1]) for h in head))
        lines = [f"{'claim':<{w0}}  {'verdict':<{w1}}  critic", "-" * min(width, 120)]
        indent = " " * 4
        for c, (claim, verdict, use) in zip(self.claims, head, strict=True):
            first = f"{claim:<{w0}}  {verdict:<{w1}}  "
            lines.append(first + use[: max(width - len(first), 10)])
            items = list(c.numbers.items())[:key_numbers]
            nums = ", ".join(f"{k}={_fmt(v)}" for k, v in items if not isinstance(v, dict | list))
            for label, text in (
                ("tests", KINDS[c.kind]),
                ("reading", c.reading),
                ("hypotheses", c.hypotheses),
                ("numbers", nums),
            ):
                if text:
                    lines += textwrap.wrap(
                        f"{label}: {text}",
                        width,
                        initial_indent=indent,
                        subsequent_indent=indent + "  ",
                    )
        notes = self.critic_notes()
        if notes:
            lines += ["", "The model given was not used everywhere:"]
            for n in notes:
                lines += textwrap.wrap(n, width, initial_indent="  ", subsequent_indent="    ")
        return "\n".join(lines)

    def critic_notes(self) -> list[str]:
        """One sentence per row that was given a model and could not use it (what it used)."""
        if not self.settings.get("critic_given"):
            return []
        return [
            f"{c.claim}: did not use the model; used {c.critic}"
            for c in self.claims
            if self.critic_use(c).startswith("instead")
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


def _refuse_non_finite(critic: Any, obs: torch.Tensor, act: torch.Tensor, env_id: str) -> None:
    """A ``ValueError`` when the given critic's values on the batch are not all finite:
    every comparison with NaN is false, so a check could read "holds" on such a critic. A
    critic that raises is left to the checks, which report the error per claim."""
    try:
        with torch.no_grad():
            q = torch.as_tensor(critic(obs, act))
    except Exception:
        return
    bad = int((~torch.isfinite(q)).sum())
    if bad:
        raise ValueError(
            f"the critic returns non-finite values at {bad} of {q.numel()} points of the "
            f"{env_id} batch: no claim can be checked on it"
        )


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
        quick: small critic, batch and searches.
        hidden: hidden widths of the fresh critic.
        n_batch: batch size of states/actions for the critic-based checks.
        checks: subset of ``("lemma31", "estimator", "lemma32", "theorem33", "prop41",
            "margin")``.

    Proposition 4.1's rollouts run on ``GDC/DynamicOptimalTrap-v0``; when ``critic`` does not
    take its 4-D observation a fresh critic of the same widths is used there: the row's
    ``critic`` says so, and :meth:`VerificationReport.critic_use` and
    :meth:`VerificationReport.critic_notes` report it.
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
    given = critic is not None
    if critic is None:
        critic = make_critic(obs_dim, act_dim, widths, seed=seed)
        kind = f"fresh ReLU MLP {[obs_dim + act_dim, *widths, 1]}"
    else:
        kind = f"the given {type(critic).__name__}"
    rng = np.random.default_rng(seed)
    lo, hi = env.observation_space.low, env.observation_space.high
    obs = torch.as_tensor(rng.uniform(lo, hi, size=(n, obs_dim)), dtype=torch.float32)
    act = torch.as_tensor(rng.uniform(-1, 1, size=(n, act_dim)), dtype=torch.float32)
    if given:
        _refuse_non_finite(critic, obs, act, env_id)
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
        dyn_kind = (
            f"fresh tanh MLP {[dyn_obs + act_dim, *widths, 1]} (the critic of the run takes "
            f"{obs_dim}-D observations, GDC/DynamicOptimalTrap-v0 gives {dyn_obs}-D)"
        )
    inputs = CheckInputs(
        critic=critic,
        config=cfg,
        obs=obs,
        actions=act,
        seed=seed,
        quick=quick,
        R_inf=R_inf,
        dynamic_critic=dyn_critic,
        dynamic_critic_kind=dyn_kind,
        dQ_min=dQ_min,
        critic_kind=kind,
    )
    plan: list[tuple[str, str, str, Callable[[CheckInputs], list[ClaimResult]]]] = [
        ("lemma31", "Lemma 3.1", "kappa_eps is Lipschitz (in Q, sup norm)", lemma31.check),
        ("estimator", "Lemma 3.1 (estimator)", "the Monte-Carlo kappa", estimator.check),
        ("lemma32", "Lemma 3.2", "architectural bounds via spectral norms", lemma32.check),
        ("theorem33", "Theorem 3.3", "contraction of the GDC operator", theorem33.check),
        ("prop41", "Proposition 4.1", "safety distance under a moving boundary", prop41.check),
        ("margin", "App. K margin", "logged contraction margin", margin.check),
    ]
    claims: list[ClaimResult] = []
    timings: dict[str, float] = {}
    for key, claim, statement, fn in plan:
        if key not in todo:
            continue
        t = time.perf_counter()
        claims += guard(claim, statement, lambda fn=fn: fn(inputs))
        timings[key] = time.perf_counter() - t
    settings = {
        "env_id": env_id,
        "seed": seed,
        "quick": quick,
        "critic": kind,
        "critic_given": given,
        "config": cfg.to_dict(),
        "n_batch": n,
        "R_inf": R_inf,
        "seconds_per_check": timings,
    }
    return VerificationReport(claims, settings, time.perf_counter() - t0)
