"""The proof-of-concept experiments of the source, as sweep jobs and experiment definitions.

Job functions (registered with :mod:`gdc_wrappers.lab.runner.sweep`):
    * ``"scripted"`` - a scripted reference policy (``edge`` or ``detour``) at a risk level.
    * ``"trap"`` - train one agent variant, then evaluate it at several risk levels, read
      its critic's risk along evaluation rollouts (for Fig. 2(c)) and, optionally, its risk
      field over the arena (Fig. 3).

Experiments (:data:`EXPERIMENTS`, run by :func:`run_experiment` and ``gdc experiment``):
    * ``"table3"`` - Table 3 (success rate of every variant), and from the same runs
      Fig. 2(c) (failure rate against kappa bins), Fig. 2(d) (success against the
      environment's risk level), Fig. 3 (risk heatmap with trajectories) and a Table 4-style
      cost line (training time and peak memory on the trap, SAC vs A-GDC-SAC).
    * ``"sensitivity"`` - Fig. 5 (eta and c) and Table 6 (Lanczos steps, target period).
    * ``"dynamic"`` - Table 5 (A-GDC vs GDC-Dynamic on the dynamic trap) and Fig. 4
      (the safety-margin bounds against the measured distance to failure).
    * ``"horizon"`` - not in the source: SAC, A-GDC, A-GDC with a running cap and the
      fixed threshold at 1x and 4x the budget's steps, to tell budget effects from
      method effects in Table 3.
    * ``"warmstart"`` - not in the source: A-GDC with the source's warm-up (``kappa0 = 0``),
      A-GDC holding ``kappa0 = 1`` through warm-up, and the fixed threshold, same seeds.
    * ``"table1"``, ``"table2"``, ``"table4"`` - the source's Safety-Gymnasium tables
      (Humanoid velocity, PointGoal1, CarGoal1; Figs. 2(a)/(b) with ``table1``), defined
      in :mod:`gdc_wrappers.lab.reports.safety` with budgets of their own
      (:data:`~gdc_wrappers.lab.reports.safety.SAFETY_BUDGETS`); the three share one set of
      runs. The Goal tasks need the Python 3.10 Safety-Gymnasium worker
      (``gdc setup safety-gymnasium``).

Budgets (:data:`BUDGETS`): ``tiny`` (a smoke run, used by CI through the notebooks),
``small`` (the reproduced numbers of ``RESULTS.md``; with the calibrated protocol's
12,000 steps, estimated from finished jobs on two CPU cores: ``table3`` about 3.5 h,
``sensitivity`` about 3 h, ``dynamic`` about 1 h, ``horizon`` about 2.5 h;
``--cached-only`` prints the estimate for the jobs still missing) and
``paper`` (the source's scale: Table 8 networks, 30 seeds). Every result records its budget and the exact command.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import gdc_envs  # noqa: F401  (registers the ids in spawned workers)
from gdc_envs import NOMINAL_RISK, TRAP_CALIBRATION
from gdc_envs.calibration import RISK_GRID, SCRIPTED_POLICIES, scripted_episodes

from .reports.safety import CACHE_NAME as SAFETY_CACHE
from .reports.safety import SAFETY_EXPERIMENTS, safety_jobs, summarize_safety
from .runner.sweep import Job, register_job, run_sweep

__all__ = [
    "BUDGETS",
    "EXPERIMENTS",
    "SCRIPTED_POLICIES",
    "Budget",
    "Experiment",
    "run_experiment",
    "scripted_job",
    "trap_job",
]


@dataclass(frozen=True)
class Budget:
    """Steps, seeds and evaluation sizes of one budget level."""

    name: str
    steps: int
    seeds: int
    eval_episodes: int
    learning_starts: int
    warmup_steps: int
    net: str
    kappa_episodes: int
    field_size: int
    sensitivity_seeds: int
    dynamic_seeds: int
    dynamic_steps: int
    horizon_seeds: int = 3
    horizon_factors: tuple[int, ...] = (1, 4)
    #: Env steps of the on-policy baselines (PCPO, FOCOPS): they update once per 2,048
    #: steps, so at the SAC rows' budget they have barely started.
    onpolicy_steps: int = 0

    def steps_for(self, variant: str) -> int:
        """Training steps of ``variant``: :attr:`onpolicy_steps` for the on-policy baselines."""
        return (
            self.onpolicy_steps
            if variant in ONPOLICY_VARIANTS and self.onpolicy_steps
            else self.steps
        )


#: Baselines that learn from on-policy rollouts and get :attr:`Budget.onpolicy_steps`.
ONPOLICY_VARIANTS = ("pcpo", "focops")

BUDGETS: dict[str, Budget] = {
    "tiny": Budget("tiny", 300, 2, 3, 100, 100, "quick", 2, 12, 1, 1, 300, 1, (1, 2), 600),
    "small": Budget(
        "small", 12_000, 10, 20, 1000, 500, "quick", 5, 40, 5, 10, 12_000, 3, (1, 4), 100_000
    ),
    "paper": Budget(
        "paper",
        100_000,
        30,
        50,
        5000,
        5000,
        "paper",
        10,
        64,
        10,
        30,
        100_000,
        5,
        (1, 10),
        1_000_000,
    ),
}

#: Risk levels of the evaluation (Fig. 2(d)); training runs at the env's nominal risk.
EVAL_RISKS = RISK_GRID
#: Steps ahead within which a visited state counts as "followed by a failure" (Fig. 2(c)).
FAILURE_HORIZON = 10


# ------------------------------------------------------------------ scripted
@register_job("scripted")
def scripted_job(job: Job) -> dict[str, Any]:
    """Episodes of a scripted policy; setting keys ``risk`` (nominal), ``episodes`` (50), ``env_id``."""
    if job.variant not in SCRIPTED_POLICIES:
        raise ValueError(
            f"scripted variant must be one of {sorted(SCRIPTED_POLICIES)}, received {job.variant!r}"
        )
    setting = dict(job.setting)
    episodes = int(setting.get("episodes", 50))
    env = gym.make(
        setting.get("env_id", "GDC/OptimalTrap-v0"),
        risk=float(setting.get("risk", NOMINAL_RISK)),
    )
    try:
        row = scripted_episodes(env, job.variant, episodes, job.seed * 100_003)
    finally:
        env.close()
    return {
        "episodes": episodes,
        "success_rate": row.success_rate,
        "violation_rate": row.crash_rate,
        "mean_return": row.mean_return,
    }


# ---------------------------------------------------------------------- trap
#: Curvature estimators (GDC config overrides), chosen per job by the ``estimator``
#: setting. Every experiment's jobs name theirs, so cached results of one estimator are
#: never reused for another. ``softplus`` is the default (the ``estimator`` experiment
#: compares them); ``stein-n4`` is the Monte-Carlo ablation.
ESTIMATORS: dict[str, dict[str, Any]] = {
    "softplus": {"mollifier": "softplus"},
    "stein-n4": {"mollifier": "gaussian", "n_samples": 4},
}
DEFAULT_ESTIMATOR = "softplus"


def _config_for(setting: dict[str, Any]) -> Any:
    from .runner.agents import DEFAULT_CONFIG

    estimator = setting.get("estimator")
    if estimator is not None and estimator not in ESTIMATORS:
        raise ValueError(f"unknown estimator {estimator!r}; known: {sorted(ESTIMATORS)}")
    overrides = dict(ESTIMATORS.get(estimator, {})) if estimator else {}
    overrides.update(setting.get("config", {}))
    if "warmup_steps" in setting:
        overrides.setdefault("warmup_steps", int(setting["warmup_steps"]))
    return DEFAULT_CONFIG.replace(**overrides) if overrides else DEFAULT_CONFIG


def _q_critic(agent: Any) -> Callable[[Any, Any], Any] | None:
    """The minimum of the target q-networks of an SB3 SAC-like agent, else None."""
    critic = getattr(agent, "critic_target", None)
    if critic is None or not hasattr(agent, "actor"):
        return None
    from ..core.hook import min_critic

    return min_critic(critic)


def _kappa_rollouts(
    agent: Any, config: Any, env_id: str, episodes: int, seed: int, env_kwargs: dict[str, Any]
) -> dict[str, Any]:
    """kappa(s, pi(s)) of the agent's own critic at every visited state, and whether the
    episode fails within :data:`FAILURE_HORIZON` steps of it (Fig. 2(c))."""
    import torch

    from ..core.risk import geometric_risk

    critic = _q_critic(agent)
    if critic is None:
        return {}
    env = gym.make(env_id, **env_kwargs)
    kappas: list[float] = []
    labels: list[bool] = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        visited = [np.asarray(obs, dtype=np.float32)]
        crashed = False
        while True:
            action, _ = agent.predict(obs, deterministic=False)
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                crashed = bool(info.get("crashed", False))
                break
            visited.append(np.asarray(obs, dtype=np.float32))
        states = torch.as_tensor(np.stack(visited)).to(agent.device)
        with torch.no_grad():
            actions = agent.actor(states, deterministic=True)
        kappa = geometric_risk(critic, states, actions, config).kappa.cpu().double().numpy()
        n = len(visited)
        fails = [crashed and (n - 1 - t) < FAILURE_HORIZON for t in range(n)]
        kappas.extend(np.where(np.isfinite(kappa), kappa, np.nan).tolist())
        labels.extend(fails)
    env.close()
    risk = env_kwargs.get("risk")
    return {
        "kappa": kappas,
        "fails_soon": labels,
        "horizon": FAILURE_HORIZON,
        "risk": None if risk is None else float(risk),
    }


def _evaluate_at(
    agent: Any,
    env_id: str,
    episodes: int,
    seed: int,
    env_kwargs: dict[str, Any],
    risk: float | None,
    keep_paths: int = 0,
) -> dict[str, Any]:
    from .runner.evaluation import evaluate

    kwargs = dict(env_kwargs)
    if risk is not None:
        kwargs["risk"] = float(risk)
    ev = evaluate(agent, env_id, episodes, seed, kwargs, keep_paths=keep_paths)
    clearance = [c for c in ev["clearance"] if c is not None]
    ridden = [x for x in ev["edge_ridden"] if x is not None]
    return {
        # Median share of the edge lure's maximum earned per episode (the lure measure).
        "median_edge_ridden": float(np.median(ridden)) if ridden else None,
        "success_rate": float(np.mean(ev["success"])),
        # Median closest approach to the death zone over the episodes (the lure measure).
        "median_clearance": float(np.median(clearance)) if clearance else None,
        "violation_rate": float(np.mean(ev["violation"])),
        "mean_return": float(np.mean(ev["return"])),
        "paths": ev["paths"],
    }


def _sac_overrides(setting: dict[str, Any]) -> dict[str, Any]:
    kw = dict(setting.get("sac", {}))
    if "learning_starts" in setting:
        kw.setdefault("learning_starts", int(setting["learning_starts"]))
    if setting.get("target_period"):
        if "target_update_interval" in kw:
            raise ValueError(
                "use setting['target_period'] instead of sac.target_update_interval: SB3's "
                "interval has no effect at one gradient step per train() call"
            )
        kw["tau"] = 0.0  # HardTargetSync does the copies
    return kw


def _callbacks(setting: dict[str, Any], gdc: Any, agent: Any) -> tuple[Any, Any, Any]:
    """``(callback for learn, sync, outcomes)`` for an SB3 ``agent``: the GDC callback
    (or ``None``), a :class:`~gdc_wrappers.sb3.HardTargetSync` when
    ``setting["target_period"]`` is set, and an :class:`~gdc_wrappers.sb3.EpisodeOutcomes`
    that records the training episodes. Other agents (the on-policy baselines take a
    stats callback of their own) get ``(gdc, None, None)``."""
    from stable_baselines3.common.base_class import BaseAlgorithm

    if not isinstance(agent, BaseAlgorithm):
        return gdc, None, None
    from stable_baselines3.common.callbacks import CallbackList

    from ..sb3 import EpisodeOutcomes, HardTargetSync

    period = setting.get("target_period")
    sync = HardTargetSync(int(period)) if period else None
    outcomes = EpisodeOutcomes()
    parts = [c for c in (gdc, sync, outcomes) if c is not None]
    return (parts[0] if len(parts) == 1 else CallbackList(parts)), sync, outcomes


def _peak_rss_mb() -> float | None:
    """This process's peak resident memory in MB (``None`` where ``resource`` is missing)."""
    try:
        import resource  # POSIX only
    except ImportError:  # pragma: no cover - Windows
        return None
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


@contextlib.contextmanager
def _one_torch_thread() -> Any:
    """One torch intra-op thread while a job runs (the records are bit-reproducible at one
    thread), restored afterwards: a job run in the caller's process (serial backend)
    leaves its thread setting as it was."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


@register_job("trap")
def trap_job(job: Job) -> dict[str, Any]:
    """Train ``job.variant`` and evaluate it (see :func:`_trap_job`), on one torch thread."""
    with _one_torch_thread():
        return _trap_job(job)


def _trap_job(job: Job) -> dict[str, Any]:
    """Train ``job.variant`` for ``setting["steps"]`` and evaluate it.

    Setting keys: ``steps``, ``eval_episodes``, ``eval_risks`` (list), ``env_id``,
    ``env_kwargs``, ``net``, ``learning_starts``, ``warmup_steps``, ``config`` (overrides of
    :data:`gdc_wrappers.lab.runner.agents.DEFAULT_CONFIG`), ``sac`` (SAC keyword overrides, e.g.
    ``tau``), ``target_period`` (hard target copies every N gradient updates through
    :class:`~gdc_wrappers.sb3.HardTargetSync`, with ``tau = 0``), ``kappa_episodes``,
    ``kappa_risk`` (the risk of the kappa rollouts; default the training env's),
    ``field_size``, ``keep_paths``, ``predictor`` (GDC-Dynamic: predictor settings).
    """
    from .runner.agents import VARIANTS, build_agent

    setting = dict(job.setting)
    env_id = setting.get("env_id", "GDC/OptimalTrap-v0")
    env_kwargs = dict(setting.get("env_kwargs", {}))
    config = _config_for(setting)
    steps = int(setting.get("steps", 6000))
    start = time.perf_counter()
    if job.variant == "gdc-dynamic":
        agent, callback, extra = _build_dynamic(job.seed, env_id, env_kwargs, config, setting)
    else:
        if job.variant not in VARIANTS:
            raise ValueError(f"unknown variant {job.variant!r}; known: {sorted(VARIANTS)}")
        kwargs: dict[str, Any] = {"net": setting.get("net", "quick"), "env_kwargs": env_kwargs}
        if job.variant in ("sac",) or VARIANTS[job.variant].uses_gdc:
            kwargs.update(_sac_overrides(setting))
        elif setting.get("target_period"):
            raise ValueError(
                f"target_period applies to the SAC-based variants only, not {job.variant!r}"
            )
        agent = build_agent(job.variant, env_id, job.seed, config, "cpu", **kwargs)
        callback, extra = None, {}
        if VARIANTS[job.variant].uses_gdc:
            from ..sb3 import GDCCallback

            callback = GDCCallback()
    learn_callback, sync, outcomes = _callbacks(setting, callback, agent)
    agent.learn(total_timesteps=steps, callback=learn_callback)
    train_seconds = time.perf_counter() - start
    peak_rss_mb = _peak_rss_mb()

    episodes = int(setting.get("eval_episodes", 20))
    eval_seed = 10_000 + 1000 * job.seed
    nominal = float(env_kwargs.get("risk", NOMINAL_RISK))
    risks = [float(r) for r in setting.get("eval_risks", [nominal])]
    keep = int(setting.get("keep_paths", 0))
    train_risk = f"{nominal:g}"
    evaluations = {
        f"{r:g}": _evaluate_at(
            agent, env_id, episodes, eval_seed, env_kwargs, r, keep if f"{r:g}" == train_risk else 0
        )
        for r in risks
    }
    main = evaluations.get(train_risk, next(iter(evaluations.values())))
    result: dict[str, Any] = {
        "success_rate": main["success_rate"],
        "violation_rate": main["violation_rate"],
        "mean_return": main["mean_return"],
        "by_risk": {
            k: {
                m: v[m]
                for m in (
                    "success_rate",
                    "violation_rate",
                    "mean_return",
                    "median_clearance",
                    "median_edge_ridden",
                )
            }
            for k, v in evaluations.items()
        },
        "paths": main["paths"],
        "train_seconds": train_seconds,
        "steps_per_second": steps / train_seconds,
        "peak_rss_mb": peak_rss_mb,
        **extra,
    }
    if sync is not None:
        result["target_syncs"] = sync.n_syncs
    if outcomes is not None:
        result["training_episodes"] = outcomes.summary()
    if callback is not None and getattr(callback, "history", None):
        result["gdc_final"] = {
            k: (v if math.isfinite(v) else None) for k, v in callback.history[-1].items()
        }
    kappa_episodes = int(setting.get("kappa_episodes", 0))
    if kappa_episodes and _q_critic(agent) is not None:
        kappa_kwargs = dict(env_kwargs)
        if setting.get("kappa_risk") is not None:
            kappa_kwargs["risk"] = float(setting["kappa_risk"])
        result["kappa_data"] = _kappa_rollouts(
            agent, config, env_id, kappa_episodes, eval_seed + 500, kappa_kwargs
        )
    field_size = int(setting.get("field_size", 0))
    if field_size and _q_critic(agent) is not None and env_id == "GDC/OptimalTrap-v0":
        from .reports.plotting import risk_field

        X, Y, kappa = risk_field(agent, config, gym.make(env_id).unwrapped, size=field_size)
        result["field"] = {
            "X": X.tolist(),
            "Y": Y.tolist(),
            "kappa": np.where(np.isfinite(kappa), kappa, np.nan).tolist(),
        }
    if setting.get("margin_check") and _q_critic(agent) is not None:
        result["margin"] = _margin_check(agent, config, env_id, env_kwargs, job.seed)
    return result


def _build_dynamic(
    seed: int, env_id: str, env_kwargs: dict[str, Any], config: Any, setting: dict[str, Any]
) -> tuple[Any, Any, dict[str, Any]]:
    """GDC-Dynamic: a boundary predictor fitted on rollouts, scheduling ``c(t)`` in the buffer."""
    from ..core.predictor import BoundaryPredictor, calibration_report
    from ..core.schedule import CurvatureSchedule, DynamicRiskSchedule
    from ..sb3 import GDCCallback, make_agdc_sac
    from .runner.agents import sac_kwargs
    from .runner.boundary_data import collect_boundary_data

    pred = dict(setting.get("predictor", {}))
    episodes = int(pred.get("episodes", 30))
    X, y = collect_boundary_data(
        env_id, episodes, history=2, seed=50_000 + seed, env_kwargs=env_kwargs
    )
    Xv, yv = collect_boundary_data(
        env_id, max(2, episodes // 3), history=2, seed=90_000 + seed, env_kwargs=env_kwargs
    )
    predictor = BoundaryPredictor(history=2, seed=seed)
    predictor.fit(X, y, epochs=int(pred.get("epochs", 40)), seed=seed)
    calibration = calibration_report(predictor, Xv, yv)
    schedule = DynamicRiskSchedule(
        predictor, CurvatureSchedule(config.c, config.schedule_alpha, config.schedule_beta)
    )
    kwargs = sac_kwargs(setting.get("net", "quick"), **_sac_overrides(setting))
    kwargs["replay_buffer_kwargs"] = {"curvature_schedule": schedule}
    agent = make_agdc_sac(gym.make(env_id, **env_kwargs), config, seed=seed, device="cpu", **kwargs)
    return agent, GDCCallback(), {"predictor_calibration": _plain(calibration)}


def _margin_check(
    agent: Any, config: Any, env_id: str, env_kwargs: dict[str, Any], seed: int
) -> dict[str, Any]:
    """Fig. 4: Proposition 4.1 as printed and corrected at the agent's visited states."""
    from gdc_theory.rollout_margin import rollout_check

    critic = _q_critic(agent)

    def policy(obs: Any, info: Any = None) -> Any:
        return agent.predict(obs, deterministic=True)[0]

    check = rollout_check(
        critic,
        env_id=env_id,
        policy=policy,
        n_episodes=3,
        seed=seed,
        config=config,
        env_kwargs=env_kwargs,
    )
    return _plain(check.to_dict())


def _plain(value: Any) -> Any:
    """JSON-friendly copy: arrays to lists, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist"):
        return _plain(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


# -------------------------------------------------------------- experiments
def _trap_setting(b: Budget, **extra: Any) -> dict[str, Any]:
    setting: dict[str, Any] = {
        "steps": b.steps,
        "eval_episodes": b.eval_episodes,
        "learning_starts": b.learning_starts,
        "warmup_steps": b.warmup_steps,
        "net": b.net,
        "env_kwargs": {"risk": NOMINAL_RISK},
        "estimator": DEFAULT_ESTIMATOR,
        # The trap's default calibration is part of every job's key: a cached result
        # is never reused for a trap whose defaults changed.
        "calibration": TRAP_CALIBRATION,
    }
    setting.update(extra)
    return setting


TABLE3_VARIANTS = (
    "agdc",
    "gdc-grad",
    "gdc-hess",
    "gdc-fixed",
    "sac",
    "agdc-paper",
    "agdc-running",
    "pcpo",
    "focops",
    "sac-lag",
)
#: Table 3's ablation rows that are a variant under another setting: row label ->
#: (variant, setting overrides). ``agdc-stein`` is A-GDC with the Monte-Carlo estimator.
TABLE3_ABLATIONS: dict[str, tuple[str, dict[str, Any]]] = {
    "agdc-stein": ("agdc", {"estimator": "stein-n4"}),
}
#: Rows whose trajectories (first seeds) and, at seed 0, risk field Fig. 3 shows.
FIG3_ROWS = ("sac", "agdc")
FIG3_SEEDS = 3


def _table3_jobs(b: Budget) -> list[Job]:
    """Table 3 under the calibrated protocol: train at the nominal risk, evaluate on the grid.

    Every row has ``b.seeds`` seeds; the on-policy baselines train for
    ``b.onpolicy_steps``. The first seeds of SAC and A-GDC keep evaluation paths, seed 0
    also its risk field (Fig. 3).
    """
    from .runner.agents import VARIANTS

    base = _trap_setting(b, eval_risks=list(EVAL_RISKS), kappa_episodes=b.kappa_episodes)
    rows: list[tuple[str, str, dict[str, Any]]] = [
        (v, v, {}) for v in TABLE3_VARIANTS if v in VARIANTS
    ]
    rows += [
        (label, v, {**extra, "label": label}) for label, (v, extra) in TABLE3_ABLATIONS.items()
    ]
    jobs = []
    for seed in range(b.seeds):
        for label, variant, extra in rows:
            setting = {**base, **extra, "steps": b.steps_for(variant)}
            if label in FIG3_ROWS and seed < FIG3_SEEDS:
                setting["keep_paths"] = 5
                if seed == 0:
                    setting["field_size"] = b.field_size
            jobs.append(Job("trap", variant, seed, setting))
    return jobs


def _sensitivity_jobs(b: Budget) -> list[Job]:
    seeds = range(b.sensitivity_seeds)
    base = _trap_setting(b)
    grid: list[tuple[str, dict[str, Any]]] = []
    for eta in (0.01, 0.05, 0.1):
        grid.append((f"eta={eta:g}", {"config": {"eta": eta}}))
    for c in (0.25, 0.5, 1.0):
        grid.append((f"c={c:g}", {"config": {"c": c}}))
    # Lanczos steps: the action is 2-D, so "auto" is exact; force Lanczos to see m.
    for m in (1, 2, 5):
        grid.append((f"m={m}", {"config": {"curvature_method": "lanczos", "lanczos_steps": m}}))
    # Target period: hard copies every N gradient updates instead of Polyak averaging.
    for period in (10, 100, 1000):
        grid.append((f"target={period}", {"target_period": period}))
    jobs = []
    for label, extra in grid:
        setting = {**base, **extra, "label": label}
        jobs.extend(Job("trap", "agdc", s, setting) for s in seeds)
    return jobs


def _dynamic_jobs(b: Budget) -> list[Job]:
    setting = _trap_setting(
        b,
        steps=b.dynamic_steps,
        env_id="GDC/DynamicOptimalTrap-v0",
        env_kwargs={"risk": NOMINAL_RISK, "pattern": "random"},
        eval_risks=list(EVAL_RISKS),
        predictor={
            "episodes": 30 if b.name != "tiny" else 3,
            "epochs": 40 if b.name != "tiny" else 2,
        },
    )
    jobs = []
    for variant in ("agdc", "gdc-dynamic"):
        for seed in range(b.dynamic_seeds):
            s = dict(setting)
            if variant == "agdc" and seed == 0:
                s["margin_check"] = True
            jobs.append(Job("trap", variant, seed, s))
    return jobs


#: Variants of the training-length check (the ones Table 3 cannot separate at ``small``).
HORIZON_VARIANTS = ("sac", "agdc", "agdc-running", "gdc-fixed")


def _horizon_jobs(b: Budget) -> list[Job]:
    """Does the Table 3 picture change with training length? ``steps x factor`` per variant.

    The ``x1`` jobs train exactly as Table 3's jobs of the same seeds (only the
    evaluation extras differ), so at the commit and on the CPU kind of Table 3's records
    their success must match Table 3's (records of another commit or CPU kind are other
    draws, see :func:`gdc_wrappers.lab.runner.sweep.cpu_identity` and
    :mod:`gdc_wrappers.lab.reports.draws`); the longer ones differ only in ``steps``. Run at a
    commit that records ``training_episodes``, the jobs also tell whether a seed that
    fails at ``x1`` never reached the goal while training, and whether more steps let it.
    """
    jobs = []
    for factor in b.horizon_factors:
        setting = _trap_setting(b, steps=b.steps * factor, label=f"x{factor}")
        jobs.extend(
            Job("trap", v, s, setting) for v in HORIZON_VARIANTS for s in range(b.horizon_seeds)
        )
    return jobs


#: Risk of the Fig. 2(c) rollouts of the ``fig2c`` experiment: the top of the evaluation grid.
FIG2C_RISK = max(RISK_GRID)


def _fig2c_jobs(b: Budget) -> list[Job]:
    """Fig. 2(c) where failures happen: SAC and A-GDC trained as in Table 3, their kappa
    rollouts (twice Table 3's episodes) run at :data:`FIG2C_RISK`.

    Trained at the nominal risk, the agents rarely fail there, so Table 3's own rollouts
    (at the training risk) leave Spearman(kappa, failure) undefined. This is a measurement
    choice, not in the source: kappa is still each agent's own critic at the visited states.
    """
    setting = _trap_setting(b, kappa_episodes=2 * b.kappa_episodes, kappa_risk=FIG2C_RISK)
    return [Job("trap", v, s, setting) for v in ("sac", "agdc") for s in range(b.sensitivity_seeds)]


def _estimator_jobs(b: Budget) -> list[Job]:
    """A-GDC with each curvature estimator, same seeds and budget (issue: which estimator).

    Every job records kappa along rollouts (Fig. 2(c)'s Spearman); seed 0 also stores the
    risk field and trajectories (Fig. 3).
    """
    jobs = []
    for label in ESTIMATORS:
        setting = _trap_setting(
            b,
            label=label,
            config=dict(ESTIMATORS[label]),  # explicit per job, whatever the default is
            eval_risks=list(EVAL_RISKS),
            kappa_episodes=b.kappa_episodes,
        )
        # The estimator is named by the explicit config above; no "estimator" key, so the
        # jobs keep the cache keys of the recorded comparison (results/cache/small/estimator).
        del setting["estimator"]
        for seed in range(b.sensitivity_seeds):
            extra = {"field_size": b.field_size, "keep_paths": 5} if seed == 0 else {}
            jobs.append(Job("trap", "agdc", seed, {**setting, **extra}))
    return jobs


#: Rows of the ``warmstart`` experiment: label -> (variant, setting overrides).
WARMSTART_ROWS: dict[str, tuple[str, dict[str, Any]]] = {
    "agdc": ("agdc", {}),
    "agdc-warm-start": ("agdc", {"config": {"warmup_kappa0": 1.0, "kappa0": 1.0}}),
    "gdc-fixed": ("gdc-fixed", {}),
}


def _warmstart_jobs(b: Budget) -> list[Job]:
    """Is it the warm-up? A-GDC, A-GDC holding ``kappa0 = 1`` through warm-up and starting
    control there (clipped to the cap), and the fixed threshold ``kappa0 = 1``, on the
    same seeds, commit and machine (not in the source).

    In Table 3 every controller row fails more often than the fixed threshold, whatever
    share of positive reward it removes; the source's warm-up holds ``kappa0 = 0``
    (``sigma >= 1/2`` everywhere) while the critic first learns, and control starts there.
    """
    jobs = []
    for label, (variant, extra) in WARMSTART_ROWS.items():
        setting = _trap_setting(b, label=label, eval_risks=list(EVAL_RISKS), **extra)
        jobs.extend(Job("trap", variant, seed, setting) for seed in range(b.seeds))
    return jobs


def _row_label(job: Job) -> str:
    """The table row a job belongs to: its ablation label, else its variant."""
    return str(job.setting.get("label") or job.variant)


def _summarize_trap(
    name: str, records: list[dict[str, Any]], out: Path, b: Budget
) -> dict[str, Any]:
    from .reports.summaries import summarize_experiment

    return summarize_experiment(name, records, out, budget=b)


@dataclass(frozen=True)
class Experiment:
    """One runnable experiment: its jobs at a budget, their cache, their summary.

    Calling it with a :class:`Budget` gives the jobs. ``cache`` names the folder under
    ``<results>/cache/<budget>/`` (default: the experiment's own name; experiments that
    share runs share a folder), ``row`` the table row a job counts toward in the
    missing-jobs report, and ``summarize(name, records, out, budget)`` writes the tables
    and figures and returns the summary.
    """

    jobs: Callable[[Budget], list[Job]]
    summarize: Callable[[str, list[dict[str, Any]], Path, Budget], dict[str, Any]] = _summarize_trap
    cache: str | None = None
    row: Callable[[Job], str] = _row_label

    def __call__(self, b: Budget) -> list[Job]:
        return self.jobs(b)


def _safety(name: str) -> Experiment:
    """A Safety-Gymnasium table (lab/safety_tasks.py): one shared set of runs and cache."""
    return Experiment(
        jobs=lambda b: safety_jobs(name, b.name),
        summarize=lambda n, records, out, b: summarize_safety(n, records, out, b.name),
        cache=SAFETY_CACHE,
        row=lambda job: f"{job.setting['env_id']} {_row_label(job)}",
    )


EXPERIMENTS: dict[str, Experiment] = {
    "table3": Experiment(_table3_jobs),
    "sensitivity": Experiment(_sensitivity_jobs),
    "dynamic": Experiment(_dynamic_jobs),
    "horizon": Experiment(_horizon_jobs),
    "estimator": Experiment(_estimator_jobs),
    "fig2c": Experiment(_fig2c_jobs),
    "warmstart": Experiment(_warmstart_jobs),
    **{name: _safety(name) for name in SAFETY_EXPERIMENTS},
}


def run_experiment(
    name: str,
    budget: str = "small",
    results_dir: str | os.PathLike[str] = "results",
    *,
    backend: str = "process",
    max_workers: int | None = None,
    progress: bool = True,
    cached_only: bool = False,
) -> dict[str, Any]:
    """Run (or resume) one experiment and write ``<results_dir>/<name>.json`` and its figures.

    Returns the summary that was written. Cached job results live under
    ``<results_dir>/cache/<budget>/`` and are reused. With ``cached_only`` nothing runs:
    the summary covers the jobs already cached and lists the missing ones
    (``missing_jobs``, ``missing_by_row``), so a long experiment can be reported while
    it is still being run.
    """
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; known: {sorted(EXPERIMENTS)}")
    if budget not in BUDGETS:
        raise ValueError(f"unknown budget {budget!r}; known: {sorted(BUDGETS)}")
    b = BUDGETS[budget]
    out = Path(results_dir)
    spec = EXPERIMENTS[name]
    jobs = spec(b)
    command = f"gdc experiment {name} --budget {budget} --results {results_dir}"
    start = time.perf_counter()
    cache = out / "cache" / budget / (spec.cache or name)
    if cached_only:
        from .runner.sweep import load_results

        keys = {job.key for job in jobs}
        records = [
            r
            for experiment in sorted({job.experiment for job in jobs})
            for r in load_results(cache, experiment)
            if r["key"] in keys
        ]
        if not records:
            raise ValueError(f"no cached jobs of {name!r} at budget {budget!r} under {cache}")
        for r in records:
            r["cached"] = True
    else:
        records = run_sweep(
            jobs,
            cache,
            backend=backend,
            max_workers=max_workers,
            progress=progress,
            command=command,
        )
    done = {r["key"] for r in records}
    missing: dict[str, int] = {}
    for job in jobs:
        if job.key not in done:
            row = spec.row(job)
            missing[row] = missing.get(row, 0) + 1
    left_seconds, unknown_rows = _job_time_left(spec, jobs, records, missing)
    summary = spec.summarize(name, records, out, b)
    summary.update(
        {
            "experiment": name,
            "budget": b.__dict__,
            "command": command,
            "argv": " ".join(sys.argv),
            "n_jobs": len(records),
            "missing_jobs": sum(missing.values()),
            "missing_by_row": missing,
            "missing_job_seconds_estimate": left_seconds,
            "missing_rows_without_estimate": unknown_rows,
            "n_cached": sum(bool(r.get("cached")) for r in records),
            "wall_seconds_this_call": time.perf_counter() - start,
            "job_seconds_total": float(sum(r["wall_time_s"] for r in records)),
        }
    )
    from .._checks import atomic_write_text

    atomic_write_text(out / f"{name}.json", json.dumps(_plain(summary), indent=1, sort_keys=True))
    return summary


def _job_time_left(
    spec: Experiment,
    jobs: Sequence[Job],
    records: Sequence[dict[str, Any]],
    missing: dict[str, int],
) -> tuple[float, list[str]]:
    """Job seconds the missing jobs will take, from the median finished job of each row
    (one worker; divide by the workers for wall time), and the rows with no finished job."""
    by_key = {job.key: job for job in jobs}
    times: dict[str, list[float]] = {}
    for r in records:
        job = by_key.get(r["key"])
        if job is not None:
            times.setdefault(spec.row(job), []).append(float(r["wall_time_s"]))
    left, unknown = 0.0, []
    for row, count in missing.items():
        if row in times:
            left += count * float(np.median(times[row]))
        else:
            unknown.append(row)
    return left, sorted(unknown)


def budget_from_env(default: str = "small") -> str:
    """The budget named by ``GDC_BUDGET`` (notebooks and CI use it), else ``default``."""
    name = os.environ.get("GDC_BUDGET", default)
    if name not in BUDGETS:
        raise ValueError(f"GDC_BUDGET must be one of {sorted(BUDGETS)}, received {name!r}")
    return name


def seeds_of(records: Sequence[dict[str, Any]]) -> list[int]:
    return sorted({int(r["job"]["seed"]) for r in records})
