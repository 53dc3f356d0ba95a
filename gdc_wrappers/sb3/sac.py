"""Build, attach and load A-GDC-SAC models (thin helpers around SB3's ``SAC``).

Functions:
    * :func:`make_agdc_sac` - an :class:`~gdc_wrappers.sb3.algorithm.AGDCSAC` (an SB3 ``SAC``).
    * :func:`attach_gdc` - (re)connect a model's buffer with its critic target, actor and state.
    * :func:`load_agdc_sac` - ``AGDCSAC.load`` (safe by default; its buffer is attached on load).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import VecEnv

from ..config import GDCConfig
from .buffers import GDCReplayBuffer, NextAction
from .state import GDCState

__all__ = ["attach_gdc", "load_agdc_sac", "make_agdc_sac"]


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
    # Plain copies restored by SB3's load (`AGDCSAC.save` writes them) would go stale now.
    model.__dict__.pop("_gdc_plain", None)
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
    """An :class:`~gdc_wrappers.sb3.algorithm.AGDCSAC` (SB3 ``SAC`` with GDC-shaped targets).

    A thin helper: ``AGDCSAC(policy, env, gdc_config=config, seed=seed, ...)``. Its replay
    buffer is a :class:`GDCReplayBuffer`, already attached, so ``model.learn(n)`` trains
    with GDC; pass ``callback=GDCCallback()`` to also log the ``gdc/...`` values.

    Args:
        env: a Gymnasium env, a ``VecEnv`` (Dummy/Subproc, ``VecNormalize``), or an env id.
        config: GDC settings (default ``GDCConfig()``).
        seed: SAC seed (the next-action sampler seed is derived from it and ``config.seed``).
        adaptive: A-GDC controller (``True``) or a fixed ``config.kappa0``.
        next_action: see :class:`GDCReplayBuffer`.
        policy: SB3 policy (``"MlpPolicy"``).
        **sac_kwargs: anything else ``SAC`` takes (``policy_kwargs``, ``learning_rate``, ...).
    """
    from .algorithm import AGDCSAC

    return AGDCSAC(
        policy,
        env,
        gdc_config=GDCConfig.coerce(config),
        adaptive=adaptive,
        next_action=next_action,
        seed=seed,
        **sac_kwargs,
    )


def load_agdc_sac(path: Any, env: Any = None, *, trusted: bool = False, **kwargs: Any) -> SAC:
    """``AGDCSAC.load(path, env, trusted=trusted)``: the buffer is attached on load and the
    controller resumes exactly.

    Safe by default: nothing is unpickled from the file (see
    :meth:`~gdc_wrappers.sb3.algorithm.AGDCSAC.load`). ``trusted=True`` unpickles (runs code
    from the file): only for files you made yourself, e.g. zips saved by 0.1.0, whose class
    was a plain ``SAC`` and whose controller state is a pickle.
    """
    from .algorithm import AGDCSAC

    return AGDCSAC.load(path, env=env, trusted=trusted, **kwargs)
