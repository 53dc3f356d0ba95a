"""SB3 callbacks of A-GDC: attach-and-log, and hard target copies.

Classes:
    * :class:`GDCCallback` - attaches the GDC buffer at training start and logs ``gdc/...``.
    * :class:`HardTargetSync` - hard target copies every N gradient updates (SB3's own
      ``target_update_interval`` has no effect at one gradient step per call).
"""

from __future__ import annotations

from stable_baselines3.common.callbacks import BaseCallback

from ..config import GDCConfig
from .buffers import GDCReplayBuffer
from .sac import attach_gdc

__all__ = ["GDCCallback", "HardTargetSync"]


class GDCCallback(BaseCallback):
    """Attach the GDC buffer at training start and log ``gdc/...`` through the SB3 logger.

    Recorded after every rollout with SB3's ``record_mean``, so each logged ``gdc/...``
    value is the mean over the logging interval (of the per-rollout means over its
    gradient steps):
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
                self.logger.record_mean(f"gdc/{key}", value)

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
