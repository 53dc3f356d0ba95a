"""The lab's job functions: a :class:`~gdc_wrappers.lab.runner.sweep.Job` in, its record's result out.

Functions (registered with :mod:`gdc_wrappers.lab.runner.sweep` under their job kind):
    * :func:`trap_job` - ``"trap"``: train one variant on an Optimal Trap, evaluate it on
      the risk grid, and measure what the setting asks for (kappa rollouts for Fig. 2(c),
      the risk field for Fig. 3, Proposition 4.1 for Fig. 4).
    * :func:`compare_job` - ``"compare"``: the same for ``gdc compare``, which keeps every
      evaluation episode and saves the model.
    * :func:`safety_job` - ``"safety"``: train one variant on a Safety-Gymnasium task and
      record return, violations per 1,000 steps, time, throughput and peak memory.
    * :func:`scripted_job` - ``"scripted"``: episodes of a scripted reference policy.
    * :func:`trap_group_job`, :func:`safety_group_job`, :func:`compare_group_job` - the
      ``"trap"``, ``"safety"`` or ``"compare"`` jobs of one seed group
      (``engine="batched"``) trained together on the batched engine
      (:data:`~gdc_wrappers.lab.runner.sweep.GROUP_JOBS`).

Functions (a typed setting as a :class:`~gdc_wrappers.lab.runner.train.RunSpec`, an
evaluation as a trap record's measures):
    * :func:`trap_spec`, :func:`compare_spec`, :func:`safety_spec`.
    * :func:`trap_measures` - success, violations, return and the lure measures of one evaluation.

Values:
    * :data:`ENGINE_KINDS` - the job kinds the batched engine trains, with their setting
      class and spec builder.

Every training job runs :func:`~gdc_wrappers.lab.runner.train.train_and_evaluate` on one
torch thread; the job kinds differ only in how their setting resolves and in what their
record keeps.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..records import json_float
from ..settings import (
    CompareSetting,
    SafetySetting,
    ScriptedSetting,
    SettingError,
    TrapSetting,
    config_for,
)
from .sweep import Job, register_job
from .train import (
    Run,
    RunSpec,
    evaluate_on_grid,
    one_torch_thread,
    sac_overrides,
    train_and_evaluate,
)

__all__ = [
    "ENGINE_KINDS",
    "compare_group_job",
    "compare_job",
    "compare_spec",
    "safety_group_job",
    "safety_job",
    "safety_spec",
    "scripted_job",
    "trap_group_job",
    "trap_job",
    "trap_measures",
    "trap_spec",
]


def _gdc_final(run: Run) -> dict[str, float | None] | None:
    """The GDC callback's last logged statistics (non-finite ones as ``None``), if it logged."""
    gdc = run.trained.gdc
    if gdc is None or not getattr(gdc, "history", None):
        return None
    return {k: (v if math.isfinite(v) else None) for k, v in gdc.history[-1].items()}


# ------------------------------------------------------------------ scripted
@register_job("scripted")
def scripted_job(job: Job) -> dict[str, Any]:
    """Episodes of a scripted policy (``edge`` or ``detour``): :class:`~gdc_wrappers.lab.settings.ScriptedSetting`."""
    import gymnasium as gym

    from gdc_envs import NOMINAL_RISK
    from gdc_envs.calibration import SCRIPTED_POLICIES, scripted_episodes

    if job.variant not in SCRIPTED_POLICIES:
        raise ValueError(
            f"scripted variant must be one of {sorted(SCRIPTED_POLICIES)}, received {job.variant!r}"
        )
    s = ScriptedSetting.from_dict(job.setting)
    episodes = 50 if s.episodes is None else s.episodes
    env = gym.make(
        s.env_id or "GDC/OptimalTrap-v0", risk=float(NOMINAL_RISK if s.risk is None else s.risk)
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
def trap_spec(variant: str, seed: int, s: TrapSetting) -> RunSpec:
    """A trap job's run: defaults ``GDC/OptimalTrap-v0``, 6000 steps, ``"quick"`` networks,
    20 evaluation episodes at the training risk (the nominal risk unless ``env_kwargs``
    sets one)."""
    from gdc_envs import NOMINAL_RISK

    env_kwargs = dict(s.env_kwargs or {})
    nominal = float(env_kwargs.get("risk", NOMINAL_RISK))
    return RunSpec(
        variant=variant,
        seed=seed,
        env_id=s.env_id or "GDC/OptimalTrap-v0",
        env_kwargs=env_kwargs,
        steps=6000 if s.steps is None else s.steps,
        net=s.net or "quick",
        config=config_for(s.to_dict()),
        sac=sac_overrides(variant, s.learning_starts, s.sac, s.target_period),
        target_period=s.target_period,
        predictor=s.predictor,
        eval_episodes=20 if s.eval_episodes is None else s.eval_episodes,
        eval_risks=tuple(
            float(r) for r in (s.eval_risks if s.eval_risks is not None else [nominal])
        ),
        train_risk=nominal,
        keep_paths=s.keep_paths or 0,
    )


def trap_measures(ev: dict[str, Any]) -> dict[str, Any]:
    """A trap record's measures of one evaluation (:func:`~gdc_wrappers.lab.runner.evaluation.evaluate`'s
    dict): success and violation rates, mean return, and the lure measures."""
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
    }


def _trap_probes(run: Run, s: TrapSetting) -> dict[str, Any]:
    """What a trap setting measures on the trained agent besides its evaluation."""
    import gymnasium as gym

    from .probes import kappa_rollouts, margin_check, q_critic, risk_field

    spec, agent = run.spec, run.trained.agent
    out: dict[str, Any] = {}
    if q_critic(agent) is None:
        return out
    if s.kappa_episodes:
        kappa_kwargs = dict(spec.env_kwargs)
        if s.kappa_risk is not None:
            kappa_kwargs["risk"] = float(s.kappa_risk)
        out["kappa_data"] = kappa_rollouts(
            agent, spec.config, spec.env_id, s.kappa_episodes, spec.eval_seed + 500, kappa_kwargs
        )
    if s.field_size and spec.env_id == "GDC/OptimalTrap-v0":
        X, Y, kappa = risk_field(
            agent, spec.config, gym.make(spec.env_id).unwrapped, size=s.field_size
        )
        out["field"] = {
            "X": X.tolist(),
            "Y": Y.tolist(),
            "kappa": np.where(np.isfinite(kappa), kappa, np.nan).tolist(),
        }
    if s.margin_check:
        out["margin"] = margin_check(agent, spec.config, spec.env_id, spec.env_kwargs, spec.seed)
    return out


def _trap_result(run: Run, s: TrapSetting) -> dict[str, Any]:
    """A trap record's result of a trained and evaluated run (:func:`trap_job`)."""
    trained = run.trained
    main = trap_measures(run.at_training)
    result: dict[str, Any] = {
        "success_rate": main["success_rate"],
        "violation_rate": main["violation_rate"],
        "mean_return": main["mean_return"],
        "by_risk": {k: trap_measures(ev) for k, ev in run.by_risk.items()},
        "paths": run.at_training["paths"],
        "train_seconds": trained.train_seconds,
        "steps_per_second": run.spec.steps / trained.train_seconds,
        "peak_rss_mb": trained.peak_rss_mb,
        "engine": "sb3",
        **trained.extra,
    }
    if trained.sync is not None:
        result["target_syncs"] = trained.sync.n_syncs
    if trained.outcomes is not None:
        result["training_episodes"] = trained.outcomes.summary()
    if (final := _gdc_final(run)) is not None:
        result["gdc_final"] = final
    result.update(_trap_probes(run, s))
    return result


@register_job("trap")
def trap_job(job: Job) -> dict[str, Any]:
    """Train ``job.variant`` (:class:`~gdc_wrappers.lab.settings.TrapSetting`) and evaluate
    it on the risk grid, on one torch thread.

    The result holds the evaluation at the training risk (``success_rate``,
    ``violation_rate``, ``mean_return``, ``paths``), ``by_risk`` (the same measures and the
    lure measures per risk), training time, throughput and peak memory, the training
    episodes' outcomes, the GDC callback's last statistics (``gdc_final``) and what the
    setting's probes measured. A setting with ``engine="batched"`` runs as a seed group
    of one (:func:`trap_group_job`).
    """
    s = TrapSetting.from_dict(job.setting)
    if s.engine == "batched":
        return _alone_in_a_group(trap_group_job, job)
    with one_torch_thread():
        return _trap_result(train_and_evaluate(trap_spec(job.variant, job.seed, s)), s)


def trap_group_job(jobs: list[Job]) -> list[dict[str, Any] | BaseException]:
    """The trap jobs of one seed group (one variant and setting, ``engine="batched"``)
    trained together on the batched engine, then each evaluated and probed as
    :func:`trap_job` does; on one torch thread.

    Each result is :func:`trap_job`'s, with ``engine`` (``"batched"``) and
    ``engine_group`` (the group's seeds and wall time); a seed that diverged gets a
    :class:`RuntimeError` naming its step and reason instead (the others are kept).

    Raises:
        SettingError: the jobs are not one seed group, or the engine does not train the
            setting (:func:`~gdc_wrappers.lab.runner.engine.engine_problem`), before any work.
    """
    return _group_results(jobs, "trap", _trap_result)


def _alone_in_a_group(group_job: Callable[[list[Job]], list[Any]], job: Job) -> dict[str, Any]:
    """``job`` (``engine="batched"``) as a seed group of one: its result, or the error its
    seed failed with raised."""
    (result,) = group_job([job])
    if isinstance(result, BaseException):
        raise result
    return result


def _engine_entries(trained: Any) -> dict[str, Any]:
    """A batched run's ``engine`` and ``engine_group`` record entries (none for SB3)."""
    extra = trained.extra
    return {k: extra[k] for k in ("engine", "engine_group")} if "engine" in extra else {}


def _group_results(
    jobs: list[Job], kind: str, result_of: Any
) -> list[dict[str, Any] | BaseException]:
    """A seed group of one job ``kind``: its setting and one spec per job
    (:data:`ENGINE_KINDS`), trained on the engine, evaluated
    (:func:`~gdc_wrappers.lab.runner.train.evaluate_on_grid`) and turned into results by
    ``result_of(run, setting)``; a diverged seed becomes a :class:`RuntimeError`."""
    from .engine import train_batched

    setting_class, make_spec = ENGINE_KINDS[kind]
    settings = [setting_class.from_dict(job.setting) for job in jobs]
    if any(st != settings[0] for st in settings) or len({job.variant for job in jobs}) != 1:
        raise SettingError("a seed group's jobs must share their variant and setting")
    s = settings[0]
    specs = [make_spec(job.variant, job.seed, s) for job in jobs]
    out: list[dict[str, Any] | BaseException] = []
    with one_torch_thread():
        trained_group = train_batched(specs, compile_risk=bool(s.compile_risk))
        for spec, trained in zip(specs, trained_group, strict=True):
            failure = trained.extra.get("engine_failure")
            if failure is not None:
                out.append(
                    RuntimeError(
                        f"seed {spec.seed} of variant {spec.variant!r} diverged in the batched "
                        f"engine at step {failure['step']}: {failure['reason']}"
                    )
                )
                continue
            at_training, by_risk = evaluate_on_grid(trained.agent, spec)
            run = Run(spec=spec, trained=trained, at_training=at_training, by_risk=by_risk)
            out.append(result_of(run, s))
    return out


# ------------------------------------------------------------------- compare
def compare_spec(variant: str, seed: int, s: CompareSetting) -> RunSpec:
    """A ``gdc compare`` run: everything comes from the setting; the training risk is
    ``env_kwargs["risk"]`` (``None`` for an environment without one)."""
    risk = s.env_kwargs.get("risk")
    return RunSpec(
        variant=variant,
        seed=seed,
        env_id=s.env_id,
        env_kwargs=dict(s.env_kwargs),
        steps=s.steps,
        net=s.net,
        config=config_for({"config": s.config}),
        sac=sac_overrides(variant),
        device=s.device,
        eval_episodes=s.eval_episodes,
        eval_risks=tuple(float(r) for r in s.eval_risks),
        train_risk=None if risk is None else float(risk),
        keep_paths=s.keep_paths,
    )


def _save_model(run: Run, s: CompareSetting, variant: str, seed: int) -> str:
    """Save the trained model under ``s.model_dir`` with the JSON sidecar ``gdc eval`` reads."""
    from ..._checks import atomic_path, atomic_write_text

    path = Path(str(s.model_dir)) / f"{variant}_seed{seed}.zip"
    with atomic_path(path) as tmp:
        run.trained.agent.save(str(tmp))
    meta = {"variant": variant, "env": s.env_id, "seed": seed, "steps": s.steps, "net": s.net}
    atomic_write_text(path.with_suffix(".json"), json.dumps(meta, indent=1))
    return str(path)


def _compare_result(run: Run, s: CompareSetting) -> dict[str, Any]:
    """A compare job's result from its trained and evaluated run (:func:`compare_job`)."""
    from .probes import risk_field

    spec, agent = run.spec, run.trained.agent
    result: dict[str, Any] = {
        "variant": spec.variant,
        "seed": spec.seed,
        "steps": s.steps,
        "train_seconds": run.trained.train_seconds,
        "eval": run.at_training,
    }
    by_risk = {k: {m: v for m, v in ev.items() if m != "paths"} for k, ev in run.by_risk.items()}
    if by_risk:
        result["by_risk"] = by_risk
    if (final := _gdc_final(run)) is not None:
        result["gdc_final"] = final
        result["gdc_config"] = agent.replay_buffer.gdc_state.config.to_dict()
    if s.field_size and run.trained.gdc is not None:  # a GDC variant
        X, Y, kappa = risk_field(
            agent,
            agent.replay_buffer.gdc_state.config,
            agent.get_env().envs[0].unwrapped,
            size=s.field_size,
        )
        result["field"] = {
            "X": X.tolist(),
            "Y": Y.tolist(),
            "kappa": [[json_float(v) for v in row] for row in kappa],
        }
    if s.model_dir:
        result["model"] = _save_model(run, s, spec.variant, spec.seed)
    result.update(_engine_entries(run.trained))
    return result


@register_job("compare")
def compare_job(job: Job) -> dict[str, Any]:
    """Train ``job.variant`` (:class:`~gdc_wrappers.lab.settings.CompareSetting`), evaluate
    it, save the model; on one torch thread.

    The result keeps every evaluation episode (``eval`` at the training risk with its
    paths, ``by_risk`` without), the GDC callback's last statistics and config, the risk
    field of a GDC variant where ``field_size`` asks for it, and the model's path. A
    setting with ``engine="batched"`` runs as a seed group of one
    (:func:`compare_group_job`).
    """
    s = CompareSetting.from_dict(job.setting)
    if s.engine == "batched":
        return _alone_in_a_group(compare_group_job, job)
    start = time.perf_counter()
    with one_torch_thread():
        result = _compare_result(train_and_evaluate(compare_spec(job.variant, job.seed, s)), s)
    result["seconds"] = time.perf_counter() - start
    return result


def compare_group_job(jobs: list[Job]) -> list[dict[str, Any] | BaseException]:
    """The compare jobs of one seed group (one variant and setting, ``engine="batched"``)
    trained together on the batched engine, then each evaluated, probed and saved as
    :func:`compare_job` does; on one torch thread. Each result is :func:`compare_job`'s
    with ``engine`` and ``engine_group`` (its ``seconds`` the group's share per seed); a
    seed that diverged gets a :class:`RuntimeError` naming its step and reason."""
    start = time.perf_counter()
    out = _group_results(jobs, "compare", _compare_result)
    seconds = (time.perf_counter() - start) / len(jobs)
    for result in out:
        if isinstance(result, dict):
            result["seconds"] = seconds
    return out


# -------------------------------------------------------------------- safety
def safety_spec(variant: str, seed: int, s: SafetySetting) -> RunSpec:
    """A Safety-Gymnasium run: defaults ``"paper"`` networks, 5 evaluation episodes at the
    task's own settings (no risk grid)."""
    return RunSpec(
        variant=variant,
        seed=seed,
        env_id=s.env_id,
        steps=s.steps,
        net=s.net or "paper",
        config=config_for(s.to_dict()),
        sac=sac_overrides(variant, s.learning_starts, s.sac),
        eval_episodes=5 if s.eval_episodes is None else s.eval_episodes,
    )


def _safety_result(run: Run, s: SafetySetting) -> dict[str, Any]:
    """A safety job's result from its trained and evaluated run (:func:`safety_job`)."""
    import torch

    ev, trained = run.at_training, run.trained
    total_steps = int(sum(ev["length"]))
    total_cost = float(sum(ev["cost"]))
    result: dict[str, Any] = {
        "env_id": s.env_id,
        "steps": s.steps,
        "mean_return": float(np.mean(ev["return"])),
        "returns": [float(x) for x in ev["return"]],
        "episode_costs": [float(x) for x in ev["cost"]],
        "lengths": [int(x) for x in ev["length"]],
        "violations_per_1000": 1000.0 * total_cost / max(total_steps, 1),
        "violation_rate": float(np.mean(ev["violation"])),
        "train_seconds": trained.train_seconds,
        "steps_per_second": s.steps / trained.train_seconds,
        "peak_rss_mb": trained.peak_rss_mb,
        "torch_threads": torch.get_num_threads(),
    }
    result.update(_engine_entries(trained))
    if (final := _gdc_final(run)) is not None:
        result["gdc_final"] = final
    return result


@register_job("safety")
def safety_job(job: Job) -> dict[str, Any]:
    """Train ``job.variant`` on a Safety-Gymnasium task
    (:class:`~gdc_wrappers.lab.settings.SafetySetting`) and evaluate it, on one torch thread.

    **Violations** are the summed per-step cost of the deterministic evaluation episodes
    per 1,000 environment steps. A setting with ``engine="batched"`` runs as a seed group
    of one (:func:`safety_group_job`).
    """
    s = SafetySetting.from_dict(job.setting)
    if s.engine == "batched":
        return _alone_in_a_group(safety_group_job, job)
    with one_torch_thread():
        return _safety_result(train_and_evaluate(safety_spec(job.variant, job.seed, s)), s)


def safety_group_job(jobs: list[Job]) -> list[dict[str, Any] | BaseException]:
    """The safety jobs of one seed group (one variant and setting, ``engine="batched"``)
    trained together on the batched engine (one vector env of the task, a sub-env per
    seed), then each evaluated as :func:`safety_job` does; on one torch thread.

    Each result is :func:`safety_job`'s, with ``engine`` and ``engine_group``; a seed that
    diverged gets a :class:`RuntimeError` naming its step and reason (the others are kept).

    Raises:
        SettingError: the jobs are not one seed group, or the engine does not train the
            setting, before any work.
    """
    return _group_results(jobs, "safety", _safety_result)


#: The job kinds the batched engine trains: each kind's setting class and its
#: ``(variant, seed, setting) -> RunSpec`` (the group jobs and ``on_engine`` read it).
ENGINE_KINDS: dict[str, tuple[Any, Callable[[str, int, Any], RunSpec]]] = {
    "trap": (TrapSetting, trap_spec),
    "safety": (SafetySetting, safety_spec),
    "compare": (CompareSetting, compare_spec),
}
