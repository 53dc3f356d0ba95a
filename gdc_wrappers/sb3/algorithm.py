"""A-GDC-SAC as an SB3 algorithm class: setup and persistence where SB3 keeps them.

Classes:
    * :class:`AGDCSAC` - SB3's ``SAC`` whose replay buffer is a
      :class:`~gdc_wrappers.sb3.buffers.GDCReplayBuffer` attached to the model in
      ``_setup_model`` (so also after ``AGDCSAC.load``) and after ``load_replay_buffer``.

SB3's own algorithms build their networks and buffers in ``_setup_model`` and list
what ``save`` leaves out in ``_excluded_save_params``; this class does the same with
the GDC state: ``_setup_model`` attaches the buffer to the model's target critic, actor
and :class:`~gdc_wrappers.sb3.state.GDCState` (the controller saved with the model, or a
fresh one), so a loaded model trains with GDC without any callback.

Saving and loading: ``save`` also writes plain (JSON) copies of everything SB3 pickles
(:func:`~gdc_wrappers.sb3.safe_load.plain_save_data`, under ``_gdc_plain``), and ``load``
rebuilds those entries from the plain copies, so loading never unpickles (runs code
from) the file; ``load(..., trusted=True)`` is SB3's own loading, for files you made
yourself (and zips saved before the plain copies existed, e.g. by 0.1.0).
"""

from __future__ import annotations

from typing import Any

from stable_baselines3 import SAC

from ..config import GDCConfig
from .buffers import GDCReplayBuffer, NextAction, _as_config
from .sac import _refuse_unsupported, attach_gdc
from .safe_load import PlainSaveLoad

__all__ = ["AGDCSAC"]


class AGDCSAC(PlainSaveLoad, SAC):
    """Soft Actor-Critic with GDC-shaped targets and the A-GDC threshold controller.

    Takes SB3 ``SAC``'s arguments plus:

    Args:
        gdc_config: :class:`~gdc_wrappers.config.GDCConfig` (or its dict; default
            ``GDCConfig()``).
        adaptive: A-GDC controller (``True``) or a fixed ``gdc_config.kappa0``.
        next_action: ``"sample"`` (``a' ~ pi(s')``) or ``"mean"``; see the buffer.

    ``replay_buffer_class`` is always :class:`GDCReplayBuffer` (another class, n-step
    returns, HER and ``Dict`` observations are refused); ``replay_buffer_kwargs`` may add
    e.g. ``cost_key``, ``cost_default`` or a ``curvature_schedule``.

    Example:
        >>> import gymnasium as gym
        >>> import gdc_envs
        >>> from gdc_wrappers.config import GDCConfig
        >>> model = AGDCSAC("MlpPolicy", gym.make("GDC/OptimalTrap-v0"),
        ...                 gdc_config=GDCConfig(c=0.0, warmup_steps=5), seed=0,
        ...                 learning_starts=50, policy_kwargs={"net_arch": [16, 16]})
        >>> _ = model.learn(80)
        >>> model.gdc_state.controller.n_updates > 0, model.replay_buffer.attached
        (True, True)
    """

    def __init__(
        self,
        policy: Any,
        env: Any,
        *,
        gdc_config: GDCConfig | dict[str, Any] | None = None,
        adaptive: bool = True,
        next_action: NextAction = "sample",
        **sac_kwargs: Any,
    ) -> None:
        config = _as_config(gdc_config)
        _refuse_unsupported(env, sac_kwargs)
        rb_kwargs = dict(sac_kwargs.pop("replay_buffer_kwargs", None) or {})
        rb_kwargs.update(config=config, adaptive=adaptive, next_action=next_action)
        sac_kwargs.pop("replay_buffer_class", None)
        self.gdc_config = config
        super().__init__(
            policy,
            env,
            replay_buffer_class=GDCReplayBuffer,
            replay_buffer_kwargs=rb_kwargs,
            **sac_kwargs,
        )

    def _setup_model(self) -> None:
        super()._setup_model()
        # After SB3's load, `gdc_state` is the saved one (restored with the other
        # attributes before this runs), so the controller resumes exactly.
        state = attach_gdc(self)
        self.gdc_config = state.config  # also for 0.1.0 zips, which did not save it

    def load_replay_buffer(self, path: Any, truncate_last_traj: bool = True) -> None:
        """SB3's ``load_replay_buffer``, then the loaded buffer is attached (no callback needed)."""
        super().load_replay_buffer(path, truncate_last_traj)
        attach_gdc(self)
