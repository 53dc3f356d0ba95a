"""The training loop of the engine: S seeds stepping one vector env of S sub-envs.

Classes:
    * :class:`BatchedTrainer` - SAC, A-GDC-SAC or SAC-Lagrangian for S seeds on a Gymnasium
      vector env, one sub-env per seed, per-seed replay buffers, one gradient step per env
      step.
    * :class:`StackedReplay` - ``(S, N, ...)`` replay buffers with per-seed positions.
    * :class:`TrainResult` - what :meth:`BatchedTrainer.learn` returns.
    * :class:`SeedFailure` - a seed that diverged: its step and the reason.

The loop follows SB3's ``SAC.learn`` with ``train_freq=1, gradient_steps=1``: at step
``t`` (0-based, per seed) the action is uniform in the action box while
``t < learning_starts`` and a sample of the policy afterwards; after the env step the
transition is stored (the raw reward, ``info[cost_key]``, ``terminated`` as the done flag,
so a truncated episode bootstraps), and once ``t + 1 > learning_starts`` every seed takes
one update. Actions are stored in the policy's ``[-1, 1]`` scale and mapped affinely to
the env's box. Gymnasium's ``NEXT_STEP`` autoreset (the default) is handled: the step
after an episode's end is the reset and is not stored; ``SAME_STEP`` takes the final
observation from ``info["final_obs"]``.

Per seed: its networks and optimiser state (slices of the stacked ones), temperature,
replay buffer, controller, a ``torch.Generator`` (policy noise) and a numpy ``Generator``
(minibatch rows and random actions), and its sub-env (reset with its seed). The replay
buffers hold ``min(buffer_size, total_timesteps)`` rows (the same contents: a buffer
larger than the run is never overwritten).

What a run reports per seed, as the SB3 path's callbacks do: the training episodes'
outcomes (:class:`~gdc_wrappers.sb3.EpisodeOutcomes`'s counts of ``info["success"]`` and
``info["crashed"]``) and, for GDC, the last update's statistics with the controller's state
(:meth:`BatchedTrainer.gdc_stats`, the keys of
:meth:`~gdc_wrappers.sb3.state.GDCState.pop_stats`); for SAC-Lagrangian the multiplier and
cost estimate (:meth:`BatchedTrainer.lagrangian_stats`).

Failure: a seed whose losses, policy or actions turn non-finite is recorded as a
:class:`SeedFailure` (step and reason); it acts randomly from then on, stores nothing and
is not shaped, and the other seeds go on unchanged (every stacked operation is per seed).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from .._checks import vector_costs
from ..config import GDCConfig
from .agdc import StackedAGDC
from .lagrangian import StackedSACLagrangian
from .sac import StackedBatch, StackedSAC

__all__ = ["BatchedTrainer", "SeedFailure", "StackedReplay", "TrainResult"]

#: Algorithms the trainer runs: plain SAC, GDC-shaped SAC (every GDC variant is a
#: :class:`~gdc_wrappers.config.GDCConfig` plus ``adaptive``) and SAC-Lagrangian.
ALGORITHMS = ("sac", "gdc", "sac-lag")


@dataclass(frozen=True)
class SeedFailure:
    """A seed that diverged.

    Attributes:
        seed_index: its index ``0..S-1``.
        step: the env step (per seed, 0-based) at which it was found.
        reason: what was non-finite.
    """

    seed_index: int
    step: int
    reason: str


@dataclass
class TrainResult:
    """What a run produced, per seed.

    Attributes:
        steps: env steps per seed.
        episode_returns: per seed, the raw return of each finished episode.
        episode_costs: per seed, the summed cost of each finished episode.
        outcomes: per seed, ``episodes``, ``successes``, ``crashes`` and
            ``first_success_step`` (the seed's env steps at its first success, or ``None``).
        failures: the seeds that diverged.
    """

    steps: int
    episode_returns: list[list[float]] = field(default_factory=list)
    episode_costs: list[list[float]] = field(default_factory=list)
    outcomes: list[dict[str, Any]] = field(default_factory=list)
    failures: list[SeedFailure] = field(default_factory=list)


class StackedReplay:
    """``S`` replay buffers of ``capacity`` rows, ``(S, capacity, ...)`` tensors.

    Each seed has its own write position and fill (a seed skips the autoreset steps of its
    own sub-env); when full, the oldest rows are overwritten.
    """

    def __init__(self, n_seeds: int, capacity: int, obs_dim: int, action_dim: int) -> None:
        if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"buffer_size must be an integer >= 1, received {capacity!r}")
        self.n_seeds, self.capacity = n_seeds, capacity
        self.obs = torch.zeros(n_seeds, capacity, obs_dim)
        self.next_obs = torch.zeros(n_seeds, capacity, obs_dim)
        self.actions = torch.zeros(n_seeds, capacity, action_dim)
        self.rewards = torch.zeros(n_seeds, capacity, 1)
        self.dones = torch.zeros(n_seeds, capacity, 1)
        self.costs = torch.zeros(n_seeds, capacity)
        self.pos = np.zeros(n_seeds, dtype=np.int64)
        self.size = np.zeros(n_seeds, dtype=np.int64)

    def add(
        self,
        rows: np.ndarray,
        obs: np.ndarray,
        next_obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        dones: np.ndarray,
        costs: np.ndarray,
    ) -> None:
        """Store one transition for each seed where ``rows`` is true (arrays ``(S, ...)``)."""
        seeds = np.flatnonzero(rows)
        if seeds.size == 0:
            return
        at = torch.as_tensor(self.pos[seeds])
        idx = torch.as_tensor(seeds)
        self.obs[idx, at] = torch.as_tensor(obs[seeds], dtype=torch.float32)
        self.next_obs[idx, at] = torch.as_tensor(next_obs[seeds], dtype=torch.float32)
        self.actions[idx, at] = torch.as_tensor(actions[seeds], dtype=torch.float32)
        self.rewards[idx, at, 0] = torch.as_tensor(rewards[seeds], dtype=torch.float32)
        self.dones[idx, at, 0] = torch.as_tensor(dones[seeds], dtype=torch.float32)
        self.costs[idx, at] = torch.as_tensor(costs[seeds], dtype=torch.float32)
        self.pos[seeds] = (self.pos[seeds] + 1) % self.capacity
        self.size[seeds] = np.minimum(self.size[seeds] + 1, self.capacity)

    def sample(
        self, batch_size: int, rngs: Sequence[np.random.Generator]
    ) -> tuple[StackedBatch, torch.Tensor]:
        """One minibatch per seed (rows uniform over the seed's filled rows, from its
        generator) and the rows' costs ``(S, B)``."""
        rows = np.stack(
            [
                rng.integers(0, max(int(n), 1), size=batch_size)
                for rng, n in zip(rngs, self.size, strict=True)
            ]
        )
        index = torch.as_tensor(rows)
        seeds = torch.arange(self.n_seeds)[:, None]
        batch = StackedBatch(
            self.obs[seeds, index],
            self.actions[seeds, index],
            self.next_obs[seeds, index],
            self.dones[seeds, index],
            self.rewards[seeds, index],
        )
        return batch, self.costs[seeds, index]


def _check_positive_int(name: str, value: Any, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, received {value!r}")
    return value


class BatchedTrainer:
    """SAC / A-GDC-SAC / SAC-Lagrangian for ``S = len(seeds)`` seeds on a vector env of ``S`` sub-envs.

    Args:
        envs: a Gymnasium vector env (e.g. ``gym.make_vec("GDC/OptimalTrap-v0", num_envs=S)``)
            with flat ``Box`` observations and a ``Box`` action space.
        seeds: one integer seed per sub-env; seed ``s`` initialises seed ``s``'s networks,
            generators and sub-env.
        algorithm: ``"sac"``, ``"gdc"`` or ``"sac-lag"``.
        gdc_config: the GDC settings for ``"gdc"`` (a config or its dict).
        adaptive: A-GDC's controller (``True``) or the fixed ``gdc_config.kappa0``.
        compile_risk: for ``"gdc"``, run the risk's closed form through ``torch.compile``
            (:class:`~gdc_wrappers.batched.agdc.StackedAGDC`).
        curvature_schedules: for ``"gdc"``, GDC-Dynamic's per-seed curvature schedules
            (:class:`~gdc_wrappers.batched.agdc.StackedAGDC`).
        next_action: for ``"gdc"``, the risk's ``a'``: ``"sample"`` or ``"mean"``
            (:class:`~gdc_wrappers.batched.agdc.StackedAGDC`).
        lagrangian: for ``"sac-lag"``, the settings of
            :class:`~gdc_wrappers.batched.lagrangian.StackedSACLagrangian` (``cost_limit``,
            ``episode_length``, ``cost_gamma``, ``lagrange_init``, ``lagrange_lr``,
            ``n_cost_critics``); ``episode_length`` defaults to the env's
            ``max_episode_steps``.
        target_entropy: ``"auto"`` (``-dim(A)``) or a float.
        target_period: hard target copies instead of Polyak averaging (needs ``tau=0``):
            the critics are copied into their targets when training starts and then before
            the update that follows every ``target_period``-th update, as SB3's
            :class:`~gdc_wrappers.sb3.HardTargetSync` does from its ``_on_step``;
            :attr:`n_syncs` counts the copies.
        net_arch, learning_rate, gamma, tau, ent_coef: as for
            :class:`~gdc_wrappers.batched.sac.StackedSAC` (defaults: the lab's SAC settings).
        batch_size: minibatch size per seed.
        learning_starts: random-action steps before the first update.
        buffer_size: rows per seed's replay buffer.
        cost_key: the ``info`` key of the per-step cost.
        cost_default: the cost of a step whose info has none (``None``: an error).
        success_key, crash_key: the ``info`` flags the episode outcomes count.

    Raises:
        ValueError: ``len(seeds)`` differs from ``envs.num_envs``, an unknown algorithm, a
            ``gdc_config`` with ``"sac"``, or a setting the engine does not support; all
            before any network is built or any env stepped.
    """

    def __init__(
        self,
        envs: gym.vector.VectorEnv,
        seeds: Sequence[int],
        *,
        algorithm: str = "sac",
        gdc_config: GDCConfig | dict[str, Any] | None = None,
        adaptive: bool = True,
        compile_risk: bool = False,
        curvature_schedules: Sequence[Any] | None = None,
        next_action: str = "sample",
        lagrangian: dict[str, Any] | None = None,
        target_entropy: str | float = "auto",
        target_period: int | None = None,
        net_arch: Sequence[int] = (64, 64),
        learning_rate: float = 1e-3,
        batch_size: int = 256,
        gamma: float = 0.99,
        tau: float = 0.005,
        ent_coef: str | float = "auto",
        learning_starts: int = 1000,
        buffer_size: int = 1_000_000,
        cost_key: str = "cost",
        cost_default: float | None = None,
        success_key: str = "success",
        crash_key: str = "crashed",
    ) -> None:
        seeds = [int(s) for s in seeds]
        n_envs = getattr(envs, "num_envs", None)
        if n_envs != len(seeds):
            raise ValueError(
                f"one seed per sub-env: the vector env has num_envs={n_envs}, received "
                f"{len(seeds)} seeds"
            )
        if algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {ALGORITHMS}, received {algorithm!r}")
        if algorithm != "gdc" and (
            gdc_config is not None
            or compile_risk
            or curvature_schedules is not None
            or next_action != "sample"
        ):
            raise ValueError(
                "gdc_config, compile_risk, curvature_schedules and next_action are for "
                f"algorithm='gdc'; {algorithm!r} takes none of them (it computes no risk)"
            )
        if algorithm != "sac-lag" and lagrangian is not None:
            raise ValueError(f"lagrangian settings are for algorithm='sac-lag', not {algorithm!r}")
        obs_space, act_space = envs.single_observation_space, envs.single_action_space
        if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
            raise ValueError(f"the engine needs flat Box observations, received {obs_space}")
        if not isinstance(act_space, gym.spaces.Box) or len(act_space.shape) != 1:
            raise ValueError(f"the engine needs a flat Box action space, received {act_space}")
        if not (np.all(np.isfinite(act_space.low)) and np.all(np.isfinite(act_space.high))):
            raise ValueError(f"the action space must be bounded, received {act_space}")
        if target_period is not None:
            _check_positive_int("target_period", target_period)
            if float(tau) != 0.0:
                raise ValueError(
                    f"target_period needs tau=0 (received tau={tau}); otherwise the Polyak "
                    "step moves the targets between the copies"
                )
        self.target_period = target_period
        self.n_syncs = 0
        self._last_sync = 0
        self.batch_size = _check_positive_int("batch_size", batch_size)
        self.learning_starts = _check_positive_int("learning_starts", learning_starts, 0)
        self.cost_key, self.cost_default = cost_key, cost_default
        self.success_key, self.crash_key = success_key, crash_key
        self.buffer_size = _check_positive_int("buffer_size", buffer_size)
        self.envs, self.seeds = envs, seeds
        self.obs_dim, self.action_dim = int(obs_space.shape[0]), int(act_space.shape[0])
        self.low = act_space.low.astype(np.float64)
        self.high = act_space.high.astype(np.float64)
        mode = envs.metadata.get("autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP)
        self.next_step_reset = mode == gym.vector.AutoresetMode.NEXT_STEP
        if mode not in (gym.vector.AutoresetMode.NEXT_STEP, gym.vector.AutoresetMode.SAME_STEP):
            raise ValueError(f"autoreset mode {mode} is not supported (NEXT_STEP or SAME_STEP)")
        n = len(seeds)
        init = [torch.Generator().manual_seed(s) for s in seeds]
        kwargs: dict[str, Any] = {
            "learning_rate": learning_rate,
            "gamma": gamma,
            "tau": tau,
            "ent_coef": ent_coef,
            "target_entropy": target_entropy,
            "generators": init,
        }
        self.engine: StackedSAC
        if algorithm == "gdc":
            config = GDCConfig.coerce(gdc_config)
            risk = [torch.Generator().manual_seed(config.seed * 1_000_003 + s) for s in seeds]
            self.engine = StackedAGDC(
                n,
                self.obs_dim,
                self.action_dim,
                net_arch,
                gdc_config=config,
                adaptive=adaptive,
                risk_generators=risk,
                compile_risk=compile_risk,
                curvature_schedules=curvature_schedules,
                next_action=next_action,
                **kwargs,
            )
        elif algorithm == "sac-lag":
            lag = dict(lagrangian or {})
            if lag.get("episode_length") is None:
                spec = getattr(envs, "spec", None)
                lag["episode_length"] = getattr(spec, "max_episode_steps", None)
                if lag["episode_length"] is None:
                    raise ValueError(
                        "SAC-Lagrangian's budget needs an episode length: the env has no "
                        "max_episode_steps, pass lagrangian={'episode_length': T}"
                    )
            self.engine = StackedSACLagrangian(
                n, self.obs_dim, self.action_dim, net_arch, **lag, **kwargs
            )
        else:
            self.engine = StackedSAC(n, self.obs_dim, self.action_dim, net_arch, **kwargs)
        self.replay: StackedReplay | None = None  # sized by learn()
        self.noise_gens = [torch.Generator().manual_seed(s + 1) for s in seeds]
        self.rngs = [np.random.default_rng([s, 2]) for s in seeds]
        self.failures: dict[int, SeedFailure] = {}
        self.steps_done = 0
        # The last GDC update: its shaping, raw rewards and costs (for gdc_stats).
        self._last: tuple[Any, torch.Tensor, torch.Tensor] | None = None

    # ------------------------------------------------------------------ helpers
    def _noise(self, rows: int) -> torch.Tensor:
        return torch.stack(
            [torch.randn(rows, self.action_dim, generator=g) for g in self.noise_gens]
        )

    def _fail(self, s: int, step: int, reason: str) -> None:
        if s not in self.failures:
            self.failures[s] = SeedFailure(s, step, reason)

    def _actions(self, obs: np.ndarray, step: int) -> np.ndarray:
        """``(S, d)`` actions in ``[-1, 1]``: uniform before ``learning_starts`` (and for a
        failed seed), else a sample of the policy."""
        uniform = np.stack([rng.uniform(-1.0, 1.0, self.action_dim) for rng in self.rngs])
        if step < self.learning_starts:
            return uniform
        with torch.no_grad():
            o = torch.as_tensor(obs, dtype=torch.float32)[:, None, :]
            action, _ = self.engine.action_log_prob(o, self._noise(1))
        out = action[:, 0].double().numpy()
        for s in range(len(self.seeds)):
            if s not in self.failures and not np.all(np.isfinite(out[s])):
                self._fail(s, step, "non-finite policy action")
            if s in self.failures:
                out[s] = uniform[s]
        return out

    def _update(self, step: int) -> None:
        assert self.replay is not None
        batch, costs = self.replay.sample(self.batch_size, self.rngs)
        noise = self._noise(self.batch_size)
        next_noise = self._noise(self.batch_size)
        n = len(self.seeds)
        if isinstance(self.engine, StackedAGDC):
            with torch.no_grad():
                mean, log_std = self.engine.dist_params(batch.next_observations)
            finite = torch.isfinite(mean).flatten(1).all(1) & torch.isfinite(log_std).flatten(
                1
            ).all(1)
            for s in range(n):
                if s not in self.failures and not bool(finite[s]):
                    self._fail(s, step, "non-finite policy at s'")
            active = [s not in self.failures for s in range(n)]
            info, shaped = self.engine.update_gdc(batch, noise, next_noise, costs, active)
            self._last = (shaped, batch.rewards[..., 0], costs)
            every_fallback = shaped.fallback_share >= 1.0
            for s in range(n):
                if active[s] and bool(every_fallback[s]):
                    self._fail(s, step, "infinite kappa (every sample's risk fell back)")
        elif isinstance(self.engine, StackedSACLagrangian):
            active = [s not in self.failures for s in range(n)]
            info = self.engine.update_lagrangian(batch, noise, next_noise, costs, active)
        else:
            info = self.engine.update(batch, noise, next_noise)
        for s in range(n):
            for name, value in (("critic loss", info.critic_loss), ("actor loss", info.actor_loss)):
                if s not in self.failures and not bool(torch.isfinite(value[s])):
                    self._fail(s, step, f"non-finite {name}")

    def _sync_targets(self) -> None:
        self.engine.hard_target_copy()
        self._last_sync = self.engine.n_updates
        self.n_syncs += 1

    def gdc_stats(self, s: int) -> dict[str, float]:
        """Seed ``s``'s statistics of the last update, as the SB3 path's
        :class:`~gdc_wrappers.sb3.GDCCallback` logs them after its last step: the keys of
        :meth:`~gdc_wrappers.sb3.state.GDCState.pop_stats` for one batch, and
        ``timesteps``. Empty for plain SAC or before the first update."""
        if self._last is None or not isinstance(self.engine, StackedAGDC):
            return {}
        shaped, raw, costs = self._last
        kappa = shaped.kappa[s]
        finite = torch.isfinite(kappa)

        def finite_mean(t: torch.Tensor) -> float:
            return float(t[finite].mean()) if bool(finite.any()) else math.nan

        positive = float(raw[s].clamp(min=0.0).sum())
        removed = float((raw[s] - shaped.rewards[s, :, 0]).sum())
        out = {
            "kappa_mean": finite_mean(kappa),
            "sigma_mean": float(shaped.sigma[s].mean()),
            "grad_norm_mean": finite_mean(shaped.grad_norm[s]),
            "curvature_mean": finite_mean(shaped.curvature[s]),
            "fallback_share": float(shaped.fallback_share[s]),
            "batch_cost": float(costs[s].double().mean()),
            "positive_removed": removed / positive if positive > 0 else 0.0,
            "n_batches": 1.0,
        }
        ctrl = self.engine.controllers[s]
        if ctrl is not None:
            out["kappa0"] = float(ctrl.kappa0)
            out["cost_ema"] = float(ctrl.cost_ema)
            out["kappa_max"] = math.nan if ctrl.kappa_max is None else float(ctrl.kappa_max)
            out["in_warmup"] = float(ctrl.in_warmup)
        else:
            out["kappa0"] = float(self.engine.gdc_config.kappa0)
        out["timesteps"] = float(self.steps_done)
        return out

    def lagrangian_stats(self, s: int) -> dict[str, float]:
        """Seed ``s``'s SAC-Lagrangian statistics after the last update (the keys of
        :attr:`~gdc_wrappers.baselines.sac_lagrangian.SACLagrangian.stats` that the engine
        knows); empty for the other algorithms or before the first update."""
        engine = self.engine
        if not isinstance(engine, StackedSACLagrangian) or engine.n_updates == 0:
            return {}
        return {
            "timesteps": float(self.steps_done),
            "cost_limit": engine.cost_limit,
            "cost_budget_q": engine.cost_budget,
            "lambda": float(engine.lagrange.value[s]),
            "cost_q": float(engine.cost_q[s]),
            "cost_critic_loss": float(engine.cost_loss[s]),
            "numerical_fallbacks": float(engine.numerical_fallbacks[s]),
        }

    # ------------------------------------------------------------------ loop
    def learn(self, total_timesteps: int) -> TrainResult:
        """Run ``total_timesteps`` env steps per seed (module docstring)."""
        _check_positive_int("total_timesteps", total_timesteps)
        n = len(self.seeds)
        self.replay = StackedReplay(
            n, min(self.buffer_size, total_timesteps), self.obs_dim, self.action_dim
        )
        obs, _ = self.envs.reset(seed=self.seeds)
        if self.target_period is not None:
            self._sync_targets()
        skip = np.zeros(n, dtype=bool)  # this step is a NEXT_STEP autoreset
        ret, cost_sum = np.zeros(n), np.zeros(n)
        result = TrainResult(total_timesteps, [[] for _ in range(n)], [[] for _ in range(n)])
        outcomes = [
            {"episodes": 0, "successes": 0, "crashes": 0, "first_success_step": None}
            for _ in range(n)
        ]
        for step in range(total_timesteps):
            actions = self._actions(obs, step)
            env_actions = self.low + (actions + 1.0) * 0.5 * (self.high - self.low)
            next_obs, rewards, terminated, truncated, info = self.envs.step(
                env_actions.astype(self.envs.single_action_space.dtype)
            )
            counted = ~skip
            costs = vector_costs(
                info, counted, key=self.cost_key, default=self.cost_default, where=f"step {step}"
            )
            ended = (terminated | truncated) & counted
            final = np.array(next_obs, dtype=np.float64, copy=True)
            if not self.next_step_reset and ended.any():
                mask = info.get("_final_obs", ended)
                for s in np.flatnonzero(ended & mask):
                    final[s] = info["final_obs"][s]
            store = counted & np.array([s not in self.failures for s in range(n)])
            self.replay.add(store, obs, final, actions, rewards, terminated, costs)
            ret += np.where(counted, rewards, 0.0)
            cost_sum += np.where(counted, costs, 0.0)
            for s in np.flatnonzero(ended):
                result.episode_returns[s].append(float(ret[s]))
                result.episode_costs[s].append(float(cost_sum[s]))
                ret[s] = cost_sum[s] = 0.0
                _count_outcome(outcomes[s], info, s, step, self.success_key, self.crash_key)
            skip = ended if self.next_step_reset else np.zeros(n, dtype=bool)
            obs = next_obs
            self.steps_done = step + 1
            if (
                self.target_period is not None
                and self.engine.n_updates - self._last_sync >= self.target_period
            ):
                self._sync_targets()
            if step + 1 > self.learning_starts:
                self._update(step)
        result.outcomes = outcomes
        result.failures = sorted(self.failures.values(), key=lambda f: f.seed_index)
        return result


def _count_outcome(
    counts: dict[str, Any], info: dict[str, Any], s: int, step: int, success: str, crash: str
) -> None:
    """Count sub-env ``s``'s episode that ended at ``step`` (its info flags, as
    :class:`~gdc_wrappers.sb3.EpisodeOutcomes` reads them; a missing flag is ``False``)."""

    def flag(key: str) -> bool:
        values = info.get(key)
        return values is not None and bool(np.asarray(values)[s])

    counts["episodes"] += 1
    if flag(crash):
        counts["crashes"] += 1
    if flag(success):
        counts["successes"] += 1
        if counts["first_success_step"] is None:
            counts["first_success_step"] = step + 1
