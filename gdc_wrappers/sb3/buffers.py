"""A-GDC for Stable-Baselines3 SAC, without forking ``SAC.train()``.

Classes:
    * :class:`GDCReplayBuffer` - a ``ReplayBuffer`` that stores ``info["cost"]`` next to the
      raw reward and relabels rewards at sample time with :func:`~gdc_wrappers.core.hook.gdc_shaped_rewards`.
    * :class:`GDCCallback` - attaches the buffer to the model at training start and logs
      ``gdc/...`` values through the SB3 logger (TensorBoard works as in any SB3 run).
    * :class:`GDCState` - the controller and the next-action sampler; saved with the model.
    * :class:`HardTargetSync` - hard target copies every N gradient updates (SB3's own
      ``target_update_interval`` has no effect at one gradient step per call).

Functions:
    * :func:`make_agdc_sac` - an SB3 ``SAC`` that trains A-GDC-SAC.
    * :func:`attach_gdc` - (re)connect a model's buffer with its critic target, actor and state.
    * :func:`load_agdc_sac` - ``SAC.load`` plus :func:`attach_gdc`.

How it hooks in. SB3's SAC target is
``replay_data.rewards + (1 - dones) * discounts * next_q``; SAC calls
``replay_buffer.sample`` once per gradient step, so relabelling the rewards in
``_get_samples`` is exactly Algorithm 1: for each sampled batch,

1. ``a' ~ pi(.|s')`` from the model's *current* actor, with noise from the state's own
   seeded ``torch.Generator`` (``next_action="sample"``, the default: reproducible and it
   leaves SB3's global RNG stream untouched), or the deterministic ``tanh(mean)``
   (``next_action="mean"``);
2. ``kappa`` from the model's *current* ``critic_target``, read from the minimum over its
   q-networks (the function the target uses);
3. the batch's costs update the :class:`~gdc_wrappers.core.controller.AdaptiveThreshold`,
   then ``sigma`` and ``R_G`` replace ``rewards`` in the returned samples.

SAC then draws its own ``a'`` for ``next_q``; the risk is read at an independent draw
of the same policy, which is what Algorithm 1 asks of ``a'`` (a sample of ``pi(s')``).

``VecNormalize``: the buffer keeps the raw reward (SB3 stores the original reward);
at sample time it is normalised exactly as SB3 would (``env.normalize_reward``) and the
*normalised* reward is shaped, i.e. the shaping acts on the reward the target uses.
Normalisation divides by a positive scale and clips symmetrically, so it never flips
the sign that decides what ``R_G`` leaves alone.

Saving: the model attribute ``gdc_state`` (a :class:`GDCState`) is serialised by
``model.save`` as a plain dict (config, controller ``state_dict()``, sampler state);
``SAC.load`` restores it, and :func:`attach_gdc` (or a :class:`GDCCallback` at the next
``learn``) reconnects the fresh buffer to it, so the controller resumes exactly.

Not supported (refused with a clear error): n-step buffers, HER and any other replay
buffer class, ``Dict`` observation spaces, gSDE with ``next_action="sample"``.

Example:
    >>> import gymnasium as gym
    >>> import gdc_envs
    >>> from gdc_wrappers.config import GDCConfig
    >>> model = make_agdc_sac(gym.make("GDC/OptimalTrap-v0"), GDCConfig(c=0.0, warmup_steps=5),
    ...                       seed=0, learning_starts=50, policy_kwargs={"net_arch": [16, 16]})
    >>> _ = model.learn(80, callback=GDCCallback())
    >>> model.replay_buffer.gdc_state.controller.n_updates > 0
    True
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, cast

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from ..config import GDCConfig
from ..core.controller import AdaptiveThreshold
from ..core.hook import ShapedBatch, gdc_shaped_rewards

__all__ = [
    "GDCCallback",
    "GDCReplayBuffer",
    "GDCState",
    "attach_gdc",
    "load_agdc_sac",
    "make_agdc_sac",
    "sample_arrays",
]

NextAction = str  # "sample" | "mean"


def _as_config(config: GDCConfig | dict[str, Any] | None) -> GDCConfig:
    if config is None:
        return GDCConfig()
    if isinstance(config, GDCConfig):
        return config
    if isinstance(config, dict):
        return GDCConfig.from_dict(config)
    raise TypeError(f"config must be a GDCConfig, a dict or None, received {type(config).__name__}")


def sample_arrays(
    buffer: ReplayBuffer, costs: np.ndarray, batch_inds: np.ndarray, env: VecNormalize | None
) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
    """``(obs, actions, next_obs, dones, rewards)`` as ``ReplayBuffer._get_samples`` lays them
    out (same use of numpy's global RNG for the env indices, which SB3's seeding covers),
    and the matching rows of ``costs`` (``(buffer_size, n_envs)``)."""
    env_indices = np.random.randint(0, high=buffer.n_envs, size=(len(batch_inds),))  # noqa: NPY002
    if buffer.optimize_memory_usage:
        next_obs = buffer.observations[(batch_inds + 1) % buffer.buffer_size, env_indices, :]
    else:
        next_obs = buffer.next_observations[batch_inds, env_indices, :]
    dones = buffer.dones[batch_inds, env_indices] * (1 - buffer.timeouts[batch_inds, env_indices])
    data = (
        buffer._normalize_obs(buffer.observations[batch_inds, env_indices, :], env),
        buffer.actions[batch_inds, env_indices, :],
        buffer._normalize_obs(next_obs, env),
        dones.reshape(-1, 1),
        buffer._normalize_reward(buffer.rewards[batch_inds, env_indices].reshape(-1, 1), env),
    )
    return data, costs[batch_inds, env_indices]


class GDCState:
    """The mutable A-GDC state of one model: controller and next-action sampler.

    Pickling (which is how ``model.save`` stores it) writes only plain data -
    ``{"config": ..., "adaptive": ..., "controller": controller.state_dict(),
    "sampler_seed": ..., "sampler_state": [...]}`` - taken at save time, so a
    checkpoint saved mid-training holds the controller exactly as it was.

    Args:
        config: GDC settings.
        adaptive: use an :class:`AdaptiveThreshold` (A-GDC); ``False`` keeps ``config.kappa0`` fixed.
        sampler_seed: seed of the generator that draws ``a' ~ pi(s')``.
    """

    def __init__(self, config: GDCConfig, adaptive: bool = True, sampler_seed: int = 0) -> None:
        self.config = config
        self.adaptive = bool(adaptive)
        self.controller: AdaptiveThreshold | None = AdaptiveThreshold(config) if adaptive else None
        self.sampler_seed = int(sampler_seed)
        self.generator = torch.Generator().manual_seed(self.sampler_seed)

    def generator_for(self, device: torch.device) -> torch.Generator:
        """The sampler generator on ``device`` (a device change re-seeds it from ``sampler_seed``)."""
        if self.generator.device != torch.device(device):
            self.generator = torch.Generator(device=device).manual_seed(self.sampler_seed)
        return self.generator

    def state_dict(self) -> dict[str, Any]:
        """Plain, JSON-serialisable state."""
        state: dict[str, Any] = {
            "config": self.config.to_dict(),
            "adaptive": self.adaptive,
            "controller": None if self.controller is None else self.controller.state_dict(),
            "sampler_seed": self.sampler_seed,
            "sampler_state": None,
        }
        if self.generator.device.type == "cpu":
            state["sampler_state"] = self.generator.get_state().tolist()
        return state

    @classmethod
    def from_state_dict(cls, state: dict[str, Any]) -> GDCState:
        """Inverse of :meth:`state_dict`."""
        missing = {"config", "adaptive", "controller", "sampler_seed", "sampler_state"} - set(state)
        if missing:
            raise ValueError(f"GDCState state is missing keys {sorted(missing)}")
        out = cls(
            GDCConfig.from_dict(dict(state["config"])), state["adaptive"], state["sampler_seed"]
        )
        if out.controller is not None:
            out.controller.load_state_dict(state["controller"])
        if state["sampler_state"] is not None:
            out.generator.set_state(torch.tensor(state["sampler_state"], dtype=torch.uint8))
        return out

    def __getstate__(self) -> dict[str, Any]:
        return self.state_dict()

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(GDCState.from_state_dict(state).__dict__)


class GDCReplayBuffer(ReplayBuffer):
    """SB3 replay buffer that stores costs and relabels rewards with GDC at sample time.

    Takes the arguments of SB3's ``ReplayBuffer`` (SB3 passes them) plus, through
    ``replay_buffer_kwargs``:

    Args:
        config: :class:`GDCConfig` (or its dict) of the risk metric, switch and controller.
        adaptive: A-GDC threshold controller (``True``) or a fixed ``config.kappa0``.
        cost_key: the ``info`` key that holds the per-step cost (values in ``[0, 1]`` for the
            A-GDC controller, e.g. ``1`` for a hard-boundary crossing).
        next_action: ``"sample"`` (``a' ~ pi(s')`` from a seeded generator) or ``"mean"``
            (the deterministic action ``tanh(mean)``).
        curvature_schedule: GDC-Dynamic: a callable that maps the batch's observation
            histories ``(B, 2, obs_dim)`` (``[s, s']``) to the curvature weight ``c(t)``
            ``(B,)``, e.g. a :class:`~gdc_wrappers.core.predictor.DynamicRiskSchedule`; ``None``
            keeps ``config.c``.

    The buffer must be attached (:func:`attach_gdc`, done by :func:`make_agdc_sac` and by
    :class:`GDCCallback`) before it is sampled; an unattached buffer refuses to sample
    rather than silently train plain SAC. Every ``sample`` call is one controller update
    (SAC samples once per gradient step).
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: torch.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        config: GDCConfig | dict[str, Any] | None = None,
        adaptive: bool = True,
        cost_key: str = "cost",
        next_action: NextAction = "sample",
        curvature_schedule: Callable[[torch.Tensor], torch.Tensor] | None = None,
        **unsupported: Any,
    ) -> None:
        if unsupported:
            hint = " (n-step returns are not supported by GDC)" if "n_steps" in unsupported else ""
            raise ValueError(
                f"GDCReplayBuffer got unsupported arguments {sorted(unsupported)}{hint}"
            )
        if isinstance(observation_space, spaces.Dict):
            raise TypeError(
                "GDCReplayBuffer does not support Dict observation spaces (DictReplayBuffer/HER); "
                f"received {observation_space}"
            )
        if not isinstance(action_space, spaces.Box):
            raise TypeError(f"GDC needs a continuous Box action space, received {action_space}")
        if next_action not in ("sample", "mean"):
            raise ValueError(f"next_action must be 'sample' or 'mean', received {next_action!r}")
        if curvature_schedule is not None and not callable(curvature_schedule):
            raise TypeError(
                f"curvature_schedule must be callable or None, received {curvature_schedule!r}"
            )
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device=device,
            n_envs=n_envs,
            optimize_memory_usage=optimize_memory_usage,
            handle_timeout_termination=handle_timeout_termination,
        )
        self.config = _as_config(config)
        self.adaptive = bool(adaptive)
        self.cost_key = cost_key
        self.next_action = next_action
        self.curvature_schedule = curvature_schedule
        self.costs = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)
        self.gdc_state: GDCState | None = None
        self._critic: Callable[..., Any] | None = None
        self._actor: Any = None
        self.last_batch: ShapedBatch | None = None
        self.last_next_actions: torch.Tensor | None = None
        self._stats: dict[str, float] = {}
        self._n_stats = 0

    # ---------------------------------------------------------------- attach
    def attach(self, critic_target: Any, actor: Any, state: GDCState) -> None:
        """Connect the model's target critic, actor and GDC state (see :func:`attach_gdc`)."""
        if self.next_action == "sample" and getattr(actor, "use_sde", False):
            raise ValueError(
                "next_action='sample' draws a' from the squashed Gaussian; with gSDE use next_action='mean'"
            )
        self._critic, self._actor, self.gdc_state = critic_target, actor, state

    @property
    def attached(self) -> bool:
        return self._critic is not None and self.gdc_state is not None

    def __getstate__(self) -> dict[str, Any]:
        # ``save_replay_buffer`` must not pickle the model's networks through this buffer.
        state = self.__dict__.copy()
        state["_critic"] = state["_actor"] = None
        state["last_batch"] = state["last_next_actions"] = None
        return state

    # ------------------------------------------------------------------- add
    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        if len(infos) != self.n_envs:
            raise ValueError(f"expected {self.n_envs} infos (one per env), received {len(infos)}")
        costs = np.empty(self.n_envs, dtype=np.float32)
        for i, info in enumerate(infos):
            if self.cost_key not in info:
                raise KeyError(
                    f"GDCReplayBuffer needs info[{self.cost_key!r}] at every step; env {i} "
                    f"returned info keys {sorted(info)}"
                )
            value = float(info[self.cost_key])
            if not math.isfinite(value):
                raise ValueError(f"info[{self.cost_key!r}] must be finite, received {value!r}")
            costs[i] = value
        self.costs[self.pos] = costs
        super().add(obs, next_obs, action, reward, done, infos)

    # ---------------------------------------------------------------- sample
    def _raw_batch(
        self, batch_inds: np.ndarray, env: VecNormalize | None
    ) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
        """SB3's sample layout (same RNG use as ``ReplayBuffer._get_samples``) plus the costs."""
        return sample_arrays(self, self.costs, batch_inds, env)

    def _next_actions(self, next_obs: torch.Tensor) -> torch.Tensor:
        actor = self._actor
        if self.next_action == "mean":
            return actor(next_obs, deterministic=True)
        mean, log_std, _ = actor.get_action_dist_params(next_obs)
        gen = self.gdc_state.generator_for(mean.device)  # type: ignore[union-attr]
        noise = torch.randn(mean.shape, generator=gen, device=mean.device, dtype=mean.dtype)
        return torch.tanh(mean + log_std.exp() * noise)

    def _get_samples(
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> ReplayBufferSamples:
        if not self.attached:
            raise RuntimeError(
                "GDCReplayBuffer is not attached to a model: call attach_gdc(model) or train with "
                "model.learn(..., callback=GDCCallback())"
            )
        data, costs = self._raw_batch(batch_inds, env)
        obs, actions, next_obs, dones, rewards = (self.to_torch(x) for x in data)
        state = cast(GDCState, self.gdc_state)  # not None: checked by `attached`
        with torch.no_grad():
            next_actions = self._next_actions(next_obs)
            c = None
            if self.curvature_schedule is not None:
                history = torch.stack([obs, next_obs], dim=1)
                c = self.curvature_schedule(history).to(device=obs.device, dtype=obs.dtype)
            shaped = gdc_shaped_rewards(
                rewards,
                next_obs,
                next_actions,
                self._critic,  # type: ignore[arg-type]
                state.config,
                controller=state.controller,
                costs=torch.as_tensor(costs),
                obs=obs,
                actions=actions,
                c=c,
                action_low=-torch.ones(actions.shape[1], device=actions.device),
                action_high=torch.ones(actions.shape[1], device=actions.device),
            )
        self.last_batch, self.last_next_actions = shaped, next_actions
        self._accumulate(shaped, rewards, costs)
        return ReplayBufferSamples(obs, actions, next_obs, dones, shaped.rewards)

    # ------------------------------------------------------------------ stats
    def _accumulate(self, shaped: ShapedBatch, rewards: torch.Tensor, costs: np.ndarray) -> None:
        kappa = shaped.kappa
        finite = torch.isfinite(kappa)
        positive = rewards.clamp(min=0.0).sum()
        removed = (rewards - shaped.rewards).sum()
        values = {
            "kappa_mean": float(kappa[finite].mean()) if bool(finite.any()) else math.nan,
            "sigma_mean": float(shaped.sigma.mean()),
            "grad_norm_mean": float(shaped.risk.grad_norm[finite].mean())
            if bool(finite.any())
            else math.nan,
            "curvature_mean": float(shaped.risk.curvature[finite].mean())
            if bool(finite.any())
            else math.nan,
            "fallback_share": shaped.fallback_share,
            "batch_cost": float(np.mean(costs)),
            "positive_removed": float(removed / positive) if float(positive) > 0 else 0.0,
        }
        for key, value in values.items():
            self._stats[key] = self._stats.get(key, 0.0) + value
        self._n_stats += 1

    def pop_stats(self) -> dict[str, float]:
        """Means of the per-batch statistics since the last call, plus the current threshold.

        Keys: ``kappa_mean``, ``sigma_mean``, ``grad_norm_mean``, ``curvature_mean``,
        ``fallback_share``, ``batch_cost``, ``positive_removed`` (share of the batch's
        positive reward removed by shaping), ``kappa0``, ``cost_ema``, ``kappa_max``,
        ``in_warmup``, ``n_batches``. Empty when nothing was sampled since the last call.
        """
        if self._n_stats == 0:
            return {}
        out = {k: v / self._n_stats for k, v in self._stats.items()}
        out["n_batches"] = float(self._n_stats)
        state = self.gdc_state
        ctrl = state.controller if state is not None else None
        if ctrl is not None:
            out["kappa0"] = float(ctrl.kappa0)
            out["cost_ema"] = float(ctrl.cost_ema)
            kmax = ctrl.kappa_max
            out["kappa_max"] = math.nan if kmax is None else float(kmax)
            out["in_warmup"] = float(ctrl.in_warmup)
        elif state is not None:
            out["kappa0"] = float(state.config.kappa0)
        self._stats, self._n_stats = {}, 0
        return out


# --------------------------------------------------------------------- helpers
def _derived_seed(config: GDCConfig, model_seed: int | None) -> int:
    seq = np.random.SeedSequence(
        [int(config.seed), 0 if model_seed is None else int(model_seed) + 1]
    )
    return int(seq.generate_state(1)[0])


def attach_gdc(model: Any, config: GDCConfig | None = None) -> GDCState:
    """Connect ``model.replay_buffer`` to the model's target critic, actor and GDC state.

    Reuses ``model.gdc_state`` when present (a fresh model, or one restored by
    ``SAC.load``: the controller then resumes exactly where it was saved); otherwise
    creates it from ``config`` or the buffer's config. Idempotent.

    Raises:
        ValueError: the model's replay buffer is not a :class:`GDCReplayBuffer` (HER,
            n-step and plain buffers are refused), the model has no ``critic_target``/``actor``,
            or ``config`` disagrees with the saved state.
    """
    buffer = getattr(model, "replay_buffer", None)
    if not isinstance(buffer, GDCReplayBuffer):
        raise ValueError(
            "A-GDC needs replay_buffer_class=GDCReplayBuffer; this model uses "
            f"{type(buffer).__name__} (n-step, HER and other buffers are not supported)"
        )
    for name in ("critic_target", "actor"):
        if getattr(model, name, None) is None:
            raise ValueError(
                f"A-GDC needs a SAC-like model with `{name}`; {type(model).__name__} has none"
            )
    state = getattr(model, "gdc_state", None)
    if state is not None and not isinstance(state, GDCState):
        raise ValueError(f"model.gdc_state must be a GDCState, received {type(state).__name__}")
    if state is None:
        cfg = buffer.config if config is None else config
        state = GDCState(cfg, buffer.adaptive, _derived_seed(cfg, getattr(model, "seed", None)))
    elif config is not None and config != state.config:
        raise ValueError(
            "config differs from the model's saved GDC state; pass config=None to resume it "
            f"(saved: {state.config}, given: {config})"
        )
    buffer.attach(model.critic_target, model.actor, state)
    model.gdc_state = state
    return state


def _refuse_unsupported(env: Any, sac_kwargs: dict[str, Any]) -> None:
    rb = sac_kwargs.get("replay_buffer_class")
    if rb is not None and not (isinstance(rb, type) and issubclass(rb, GDCReplayBuffer)):
        raise ValueError(
            f"make_agdc_sac sets replay_buffer_class=GDCReplayBuffer; received {rb!r} "
            "(HER, n-step and other buffers are not supported)"
        )
    if int(sac_kwargs.get("n_steps", 1)) != 1:
        raise ValueError(
            f"n-step returns are not supported by GDC, received n_steps={sac_kwargs['n_steps']}"
        )
    space = env.observation_space if isinstance(env, gym.Env | VecEnv) else None
    if isinstance(space, spaces.Dict):
        raise TypeError(f"A-GDC-SAC does not support Dict observation spaces, received {space}")


def make_agdc_sac(
    env: Any,
    config: GDCConfig | None = None,
    seed: int | None = None,
    *,
    adaptive: bool = True,
    next_action: NextAction = "sample",
    policy: str | type = "MlpPolicy",
    **sac_kwargs: Any,
) -> SAC:
    """An SB3 ``SAC`` that trains A-GDC-SAC (GDC-shaped targets, adaptive threshold).

    The returned model is a plain ``SAC`` whose replay buffer is a
    :class:`GDCReplayBuffer`, already attached, so ``model.learn(n)`` trains with GDC;
    pass ``callback=GDCCallback()`` to also log the ``gdc/...`` values.

    Args:
        env: a Gymnasium env, a ``VecEnv`` (Dummy/Subproc, ``VecNormalize``), or an env id.
        config: GDC settings (default ``GDCConfig()``).
        seed: SAC seed (the next-action sampler seed is derived from it and ``config.seed``).
        adaptive: A-GDC controller (``True``) or a fixed ``config.kappa0``.
        next_action: see :class:`GDCReplayBuffer`.
        policy: SB3 policy (``"MlpPolicy"``).
        **sac_kwargs: anything else ``SAC`` takes (``policy_kwargs``, ``learning_rate``, ...).
    """
    config = _as_config(config)
    _refuse_unsupported(env, sac_kwargs)
    rb_kwargs = dict(sac_kwargs.pop("replay_buffer_kwargs", None) or {})
    rb_kwargs.update(config=config, adaptive=adaptive, next_action=next_action)
    sac_kwargs.pop("replay_buffer_class", None)
    model = SAC(
        policy,
        env,
        seed=seed,
        replay_buffer_class=GDCReplayBuffer,
        replay_buffer_kwargs=rb_kwargs,
        **sac_kwargs,
    )
    attach_gdc(model)
    return model


def load_agdc_sac(path: Any, env: Any = None, **kwargs: Any) -> SAC:
    """``SAC.load(path, env)`` followed by :func:`attach_gdc` (the controller resumes exactly)."""
    model = SAC.load(path, env=env, **kwargs)
    attach_gdc(model)
    return model


class GDCCallback(BaseCallback):
    """Attach the GDC buffer at training start and log ``gdc/...`` through the SB3 logger.

    Logged after every rollout (means over the gradient steps since the last record):
    ``gdc/kappa_mean``, ``gdc/sigma_mean``, ``gdc/grad_norm_mean``, ``gdc/curvature_mean``,
    ``gdc/fallback_share``, ``gdc/batch_cost``, ``gdc/positive_removed``, ``gdc/kappa0``,
    ``gdc/cost_ema``, ``gdc/kappa_max``, ``gdc/in_warmup``.

    Args:
        config: passed to :func:`attach_gdc` (``None``: the buffer's or the saved one).
        verbose: SB3 verbosity.
    """

    def __init__(self, config: GDCConfig | None = None, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.config = config
        self.history: list[dict[str, float]] = []

    def _on_training_start(self) -> None:
        attach_gdc(self.model, self.config)

    def _record(self) -> None:
        buffer = self.model.replay_buffer
        stats = buffer.pop_stats() if isinstance(buffer, GDCReplayBuffer) else {}
        if not stats:
            return
        stats["timesteps"] = float(self.num_timesteps)
        self.history.append(stats)
        for key, value in stats.items():
            if key not in ("n_batches", "timesteps"):
                self.logger.record(f"gdc/{key}", value)

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self._record()

    def _on_training_end(self) -> None:
        self._record()


class HardTargetSync(BaseCallback):
    """Copy SAC's critic into its target every ``period`` gradient updates (hard updates).

    Why not SB3's own ``target_update_interval``: ``SAC.train`` tests
    ``gradient_step % target_update_interval == 0`` where ``gradient_step`` is the index
    *within one* ``train()`` call. With the default ``train_freq=1, gradient_steps=1``
    that index is always 0, so the target is updated after every gradient step whatever
    the interval (DLR-RM/stable-baselines3 issue #2158). This callback counts the model's
    own ``_n_updates`` instead.

    The model must be built with ``tau=0`` so that SB3's Polyak step leaves the target
    alone; training starts with one copy, then one every ``period`` updates.

    Args:
        period: gradient updates between two copies (>= 1).
        verbose: SB3 verbosity.

    Example:
        >>> import gymnasium as gym
        >>> from stable_baselines3 import SAC
        >>> model = SAC("MlpPolicy", gym.make("Pendulum-v1"), tau=0.0, learning_starts=10,
        ...             policy_kwargs={"net_arch": [8]}, seed=0)
        >>> sync = HardTargetSync(period=5)
        >>> _ = model.learn(31, callback=sync)
        >>> sync.n_syncs  # the initial copy, then after updates 5, 10, 15 and 20
        5
    """

    def __init__(self, period: int, verbose: int = 0) -> None:
        super().__init__(verbose)
        if isinstance(period, bool) or not isinstance(period, int) or period < 1:
            raise ValueError(f"period must be an int >= 1, received {period!r}")
        self.period = period
        self.n_syncs = 0
        self._last = 0

    def _sync(self) -> None:
        self.model.critic_target.load_state_dict(self.model.critic.state_dict())
        self._last = int(self.model._n_updates)
        self.n_syncs += 1

    def _on_training_start(self) -> None:
        for name in ("critic", "critic_target", "tau", "_n_updates"):
            if not hasattr(self.model, name):
                raise TypeError(
                    f"HardTargetSync needs a SAC-like model with {name!r}; "
                    f"received {type(self.model).__name__}"
                )
        if float(self.model.tau) != 0.0:
            raise ValueError(
                f"HardTargetSync needs the model built with tau=0 (received tau={self.model.tau}); "
                "otherwise SB3's Polyak step moves the target between the copies"
            )
        self._sync()

    def _on_step(self) -> bool:
        if int(self.model._n_updates) - self._last >= self.period:
            self._sync()
        return True
