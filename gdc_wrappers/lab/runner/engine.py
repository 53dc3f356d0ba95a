"""Train the runs of one setting that differ only in seed together, in the batched engine.

Functions:
    * :func:`engine_problem` - why a group of :class:`~gdc_wrappers.lab.runner.train.RunSpec`
      cannot run on the batched engine (``None`` where it can).
    * :func:`train_batched` - train the group with :class:`~gdc_wrappers.batched.BatchedTrainer`
      and hand each seed back as a :class:`~gdc_wrappers.lab.runner.train.Trained` whose
      agent is an SB3 model holding that seed's weights.

Values:
    * :data:`ENGINE_VARIANTS` - the variants the engine trains.
    * :data:`ENGINE_SAC_SETTINGS` - the SAC settings it takes (every other one is refused).

The group's runs share every setting but the seed: one vector env of ``S`` sub-envs
(``gym.make_vec``; the trap's numpy-batched env gives each sub-env its own generator),
the SAC settings of :func:`~gdc_wrappers.lab.runner.agents.sac_kwargs` and, for a GDC
variant, the config of :func:`~gdc_wrappers.lab.runner.agents.gdc_setup`, as the SB3 path
builds them; SAC-Lagrangian's settings (its preset's, with the lab's shared SAC settings,
as :func:`~gdc_wrappers.lab.runner.agents.build_agent` resolves them) are read off the SB3
model the SB3 path would train, so both engines train the same settings, and its record
adds ``lagrangian_final`` (the multiplier, the cost estimate and the count of non-finite
estimates its multiplier skipped). What the SB3
path's callbacks record comes from the engine: the GDC
statistics of the last update (:meth:`~gdc_wrappers.batched.BatchedTrainer.gdc_stats`)
and the training episodes' outcomes. Each seed's ``train_seconds`` is its share of the
group's wall time (the group's time divided by ``S``).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import Any

from ..settings import SettingError
from .agents import GDC_VARIANTS
from .train import (
    RunSpec,
    Trained,
    build_spec_agent,
    dynamic_agent,
    dynamic_schedule,
    peak_rss_mb,
)

__all__ = ["ENGINE_SAC_SETTINGS", "ENGINE_VARIANTS", "engine_problem", "train_batched"]

#: The variants the batched engine trains: plain SAC, the GDC variants of
#: :func:`~gdc_wrappers.lab.runner.agents.gdc_setup`, GDC-Dynamic (each seed's own fitted
#: curvature schedule) and SAC-Lagrangian (the on-policy baselines run on SB3 only).
ENGINE_VARIANTS: tuple[str, ...] = ("sac", *GDC_VARIANTS, "gdc-dynamic", "sac-lag")

#: SAC keyword settings the engine implements (SB3's defaults for the rest: one gradient
#: step per env step, Polyak every update, ``target_entropy = -dim(A)``, no gSDE);
#: ``next_action`` is a GDC variant's.
ENGINE_SAC_SETTINGS: frozenset[str] = frozenset(
    {
        "learning_rate",
        "batch_size",
        "gamma",
        "tau",
        "learning_starts",
        "ent_coef",
        "buffer_size",
        "policy_kwargs",
        "next_action",
    }
)


class _Log:
    """The GDC statistics of a seed's last update, where the lab reads a GDC callback's
    (``history[-1]``)."""

    def __init__(self, stats: dict[str, float]) -> None:
        self.history = [stats] if stats else []


class _Syncs:
    """The hard target copies of a group, where the lab reads
    :class:`~gdc_wrappers.sb3.HardTargetSync`'s ``n_syncs``."""

    def __init__(self, n_syncs: int) -> None:
        self.n_syncs = n_syncs


class _Outcomes:
    """A seed's training-episode counts, where the lab reads
    :class:`~gdc_wrappers.sb3.EpisodeOutcomes` (``summary()``)."""

    def __init__(self, counts: dict[str, Any]) -> None:
        self._counts = dict(counts)

    def summary(self) -> dict[str, Any]:
        return dict(self._counts)


def engine_problem(specs: Sequence[RunSpec]) -> str | None:
    """Why ``specs`` cannot train together on the batched engine, or ``None``.

    They must be at least one, differ in nothing but their seeds (distinct), name a
    variant of :data:`ENGINE_VARIANTS`, train on the CPU and set no SAC setting outside
    :data:`ENGINE_SAC_SETTINGS` (a ``target_period`` trains with hard target copies).
    """
    if not specs:
        return "a seed group needs at least one run"
    first = specs[0]
    seeds = [s.seed for s in specs]
    if len(set(seeds)) != len(seeds):
        return f"a seed group's seeds must be distinct, received {seeds}"
    for spec in specs[1:]:
        if dataclasses.replace(spec, seed=first.seed) != first:
            return f"the runs of a seed group may differ only in seed ({first} vs {spec})"
    if first.variant not in ENGINE_VARIANTS:
        return (
            f"variant {first.variant!r} does not run on the batched engine "
            f"(it trains {', '.join(ENGINE_VARIANTS)}); use engine 'sb3'"
        )
    if first.device != "cpu":
        return f"the batched engine trains on the CPU, received device {first.device!r}"
    if "next_action" in first.sac and first.variant in ("sac", "sac-lag"):
        return f"next_action is a setting of the GDC variants, not of {first.variant!r}"
    extra = sorted(set(first.sac) - ENGINE_SAC_SETTINGS)
    if extra:
        return (
            f"SAC setting(s) {extra} are not implemented by the batched engine "
            f"(it takes {sorted(ENGINE_SAC_SETTINGS)})"
        )
    return None


def _lagrangian_settings(spec: RunSpec) -> tuple[dict[str, Any], list[int], dict[str, Any]]:
    """``(SAC settings, net_arch, Lagrangian settings)`` of a SAC-Lagrangian run, read off
    the SB3 model that :func:`~gdc_wrappers.lab.runner.train.build_spec_agent` builds for it.

    Raises:
        SettingError: the model trains with a setting the engine does not implement.
    """
    ref = build_spec_agent(spec)
    try:
        unsupported = {
            "use_sde": ref.use_sde,
            "gradient_steps": ref.gradient_steps != 1,
            "train_freq": tuple(ref.train_freq) != (1, ref.train_freq.unit)
            or ref.train_freq.unit.value != "step",
            "target_update_interval": ref.target_update_interval != 1,
            "learning_rate schedule": callable(ref.learning_rate),
        }
        bad = sorted(k for k, v in unsupported.items() if v)
        if bad:
            raise SettingError(
                f"SAC-Lagrangian setting(s) {bad} are not implemented by the batched engine"
            )
        sac = {
            "learning_rate": float(ref.learning_rate),
            "batch_size": int(ref.batch_size),
            "gamma": float(ref.gamma),
            "tau": float(ref.tau),
            "learning_starts": int(ref.learning_starts),
            "ent_coef": ref.ent_coef,
            "buffer_size": int(ref.buffer_size),
            "target_entropy": float(ref.target_entropy),
        }
        lagrangian = {
            "cost_limit": ref.cost_limit,
            "episode_length": ref.episode_length,
            "cost_gamma": ref.cost_gamma,
            "lagrange_init": ref.lagrange_init,
            "lagrange_lr": ref.lagrange_lr,
            "n_cost_critics": ref.n_cost_critics,
        }
        net_arch = [int(w) for w in ref.policy_kwargs["net_arch"]]
    finally:
        env = ref.get_env()
        if env is not None:
            env.close()
    return sac, net_arch, lagrangian


def train_batched(specs: Sequence[RunSpec], *, compile_risk: bool = False) -> list[Trained]:
    """Train ``specs`` (one seed group) together and return one :class:`Trained` per spec.

    A seed that diverged is named in its ``Trained.extra["engine_failure"]`` (step and
    reason); the caller decides what its record is. ``compile_risk`` runs a GDC variant's
    risk closed form through ``torch.compile``
    (:class:`~gdc_wrappers.batched.agdc.StackedAGDC`); the group's record says whether it
    did (``risk_compiled``, and ``compile_fallback``: why not, where torch could not).

    Raises:
        SettingError: :func:`engine_problem` found a reason, before any work.
    """
    import gymnasium as gym

    from ...batched import BatchedTrainer, copy_to_sb3
    from .agents import gdc_setup, sac_kwargs

    specs = list(specs)
    problem = engine_problem(specs)
    if problem is not None:
        raise SettingError(problem)
    first = specs[0]
    # the clock runs from before GDC-Dynamic's predictors are fitted, as the SB3 path's
    start = time.perf_counter()
    fitted: list[tuple[Any, dict[str, Any]]] = []
    kwargs = sac_kwargs(first.net, **first.sac)
    net_arch = kwargs.pop("policy_kwargs")["net_arch"]
    # Plain SAC reads no cost: an env without one (e.g. Pendulum-v1) trains as under SB3.
    gdc: dict[str, Any] = {"algorithm": "sac", "cost_default": 0.0}
    if first.variant == "sac-lag":
        kwargs, net_arch, lagrangian = _lagrangian_settings(first)
        gdc = {"algorithm": "sac-lag", "lagrangian": lagrangian}
    elif first.variant != "sac":
        if first.variant == "gdc-dynamic":
            # the SB3 path's GDC-Dynamic: the run's config, the adaptive controller, and
            # each seed's predictor fitted on that seed's rollouts
            config, adaptive = first.config, True
            fitted = [dynamic_schedule(spec) for spec in specs]
        else:
            config, adaptive = gdc_setup(first.variant, first.config)
        gdc = {"algorithm": "gdc", "gdc_config": config, "adaptive": adaptive}
        if fitted:
            gdc["curvature_schedules"] = [schedule for schedule, _ in fitted]
        if compile_risk:
            gdc["compile_risk"] = True
    envs = gym.make_vec(first.env_id, num_envs=len(specs), **first.env_kwargs)
    try:
        trainer = BatchedTrainer(
            envs,
            [s.seed for s in specs],
            net_arch=net_arch,
            target_period=first.target_period or None,
            **gdc,
            **kwargs,
        )
        result = trainer.learn(first.steps)
    finally:
        envs.close()
    wall = time.perf_counter() - start
    failures = {f.seed_index: f for f in result.failures}
    group: dict[str, Any] = {"seeds": [s.seed for s in specs], "group_seconds": wall}
    if "compile_risk" in gdc:
        from ...core.surrogate import compiled_fallbacks

        why = compiled_fallbacks()
        group["risk_compiled"] = why is None
        if why is not None:
            group["compile_fallback"] = why
    out = []
    for i, spec in enumerate(specs):
        agent = dynamic_agent(spec, fitted[i][0]) if fitted else build_spec_agent(spec)
        copy_to_sb3(trainer.engine, i, agent)
        extra: dict[str, Any] = {"engine": "batched", "engine_group": group}
        if fitted:
            extra.update(fitted[i][1])
        if gdc["algorithm"] == "sac-lag":
            # the multiplier, cost estimate and skipped (non-finite) estimates at the end
            extra["lagrangian_final"] = trainer.lagrangian_stats(i)
        if i in failures:
            extra["engine_failure"] = {"step": failures[i].step, "reason": failures[i].reason}
        log = _Log(trainer.gdc_stats(i)) if gdc["algorithm"] == "gdc" else None
        out.append(
            Trained(
                agent,
                log,
                None if trainer.target_period is None else _Syncs(trainer.n_syncs),
                _Outcomes(result.outcomes[i]),
                wall / len(specs),
                peak_rss_mb(),
                extra,
            )
        )
    return out
