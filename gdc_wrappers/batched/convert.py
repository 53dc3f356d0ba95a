"""Move weights between S single-seed SB3 SAC models and a :class:`~gdc_wrappers.batched.sac.StackedSAC`.

SAC-Lagrangian (:class:`~gdc_wrappers.batched.lagrangian.StackedSACLagrangian` and the SB3
baseline :class:`~gdc_wrappers.baselines.sac_lagrangian.SACLagrangian`) also moves its cost
critics, their targets and the multiplier's parameter.

Functions:
    * :func:`copy_from_sb3` - copy the weights, and temperature of S untrained SB3 ``SAC``
      models (``MlpPolicy``, one model per seed) into the engine's stacked tensors.
    * :func:`copy_to_sb3` - the other way: seed ``s``'s trained weights and temperature
      into an SB3 model of the same sizes (what the lab evaluates and probes).

The models are read through their attributes only (``actor.latent_pi``, ``actor.mu``,
``actor.log_std``, ``critic.q_networks``, ``critic_target.q_networks``, ``log_ent_coef``
and the three optimisers; SAC-Lagrangian's ``cost_critic``, ``cost_critic_target`` and
``lagrange.raw``), so this module imports nothing of SB3.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch

from .lagrangian import StackedSACLagrangian
from .nets import StackedMLP
from .sac import StackedSAC

__all__ = ["copy_from_sb3", "copy_to_sb3"]


def _linears(module: Any) -> list[torch.nn.Linear]:
    return [m for m in module.modules() if isinstance(m, torch.nn.Linear)]


def _copy_layers(net: StackedMLP, per_member: Sequence[list[torch.nn.Linear]], what: str) -> None:
    for s, layers in enumerate(per_member):
        if len(layers) != len(net.weights):
            raise ValueError(
                f"{what} member {s} has {len(layers)} "
                f"Linear layers, the engine {len(net.weights)} (net_arch must match)"
            )
        for w, b, lin in zip(net.weights, net.biases, layers, strict=True):
            if tuple(lin.weight.shape) != tuple(w.shape[1:]):
                raise ValueError(
                    f"{what}: layer of shape {tuple(lin.weight.shape)} where the engine has "
                    f"{tuple(w.shape[1:])} (obs/action size and net_arch must match)"
                )
            with torch.no_grad():
                w[s].copy_(lin.weight)
                b[s, 0].copy_(lin.bias)


def _fresh(optimizer: Any, what: str, s: int) -> None:
    if optimizer is not None and optimizer.state:
        raise ValueError(
            f"model {s}'s {what} optimiser has already stepped; copy_from_sb3 copies models "
            "whose optimisers have no state yet (copy before training)"
        )


def copy_from_sb3(engine: StackedSAC, models: Sequence[Any]) -> None:
    """Copy S SB3 ``SAC`` models (seed ``s`` = ``models[s]``) into ``engine``.

    Weights of actor, critics and target critics and the learned log-temperature; SB3's actor ``mu`` and
    ``log_std`` heads and its latent MLP map to the engine's actor, critic ``k`` of model
    ``s`` to member ``2 s + k``.

    Raises:
        ValueError: the number of models is not ``engine.n_seeds``, a model's layers do not
            match the engine's sizes, a model's temperature is learned where the engine's is
            fixed (or the other way round), or a model's optimiser has already stepped (its
            Adam moments are not copied).
    """
    models = list(models)
    if len(models) != engine.n_seeds:
        raise ValueError(
            f"copy_from_sb3 needs {engine.n_seeds} models (one per seed), received {len(models)}"
        )
    _copy_layers(
        engine.actor_latent, [_linears(m.actor.latent_pi) for m in models], "actor.latent_pi"
    )
    _copy_layers(engine.actor_mu, [[m.actor.mu] for m in models], "actor.mu")
    _copy_layers(engine.actor_log_std, [[m.actor.log_std] for m in models], "actor.log_std")
    _copy_ensembles(
        models,
        (("critic", engine.critic), ("critic_target", engine.critic_target)),
        2,
        "n_critics=2",
    )
    learned = [getattr(m, "log_ent_coef", None) is not None for m in models]
    if any(learned) != (engine.log_ent_coef is not None) or len(set(learned)) != 1:
        raise ValueError(
            "the models' and the engine's temperatures must all be learned or all fixed"
        )
    for s, m in enumerate(models):
        _fresh(m.actor.optimizer, "actor", s)
        _fresh(m.critic.optimizer, "critic", s)
        _fresh(getattr(m, "ent_coef_optimizer", None), "ent_coef", s)
    if engine.log_ent_coef is not None:
        with torch.no_grad():
            for s, m in enumerate(models):
                engine.log_ent_coef[s] = m.log_ent_coef.detach().reshape(())
    _check_kind(engine, models)
    if isinstance(engine, StackedSACLagrangian):
        _copy_ensembles(
            models,
            (
                ("cost_critic", engine.cost_critic),
                ("cost_critic_target", engine.cost_critic_target),
            ),
            engine.n_cost_critics,
            "n_cost_critics must match",
        )
        for s, m in enumerate(models):
            _fresh(m.cost_critic.optimizer, "cost critic", s)
            _fresh(m.lagrange.optimizer, "multiplier", s)
            engine.lagrange.raw[s] = m.lagrange.raw.detach().reshape(())


def _copy_ensembles(
    models: Sequence[Any], nets: Sequence[tuple[str, StackedMLP]], count: int, setting: str
) -> None:
    """Each model's ``count`` networks of attribute ``name`` (its ``q_networks``) into the
    stacked ``net``'s members ``count * s + k``, for every ``(name, net)`` of ``nets``."""
    for name, net in nets:
        heads = [_linears(q) for m in models for q in getattr(m, name).q_networks]
        if len(heads) != net.n_members:
            raise ValueError(f"every model must have {count} {name} networks ({setting})")
        _copy_layers(net, heads, name)


def _write_ensembles(
    model: Any, s: int, nets: Sequence[tuple[str, StackedMLP]], count: int, setting: str
) -> None:
    """The inverse of :func:`_copy_ensembles` for seed ``s``: members ``count * s + k`` of
    each stacked ``net`` into ``model``'s networks of attribute ``name``."""
    for name, net in nets:
        heads = list(getattr(model, name).q_networks)
        if len(heads) != count:
            raise ValueError(f"the model must have {count} {name} networks ({setting})")
        for k, q in enumerate(heads):
            _write_layers(net, count * s + k, _linears(q), f"{name}[{k}]")


def _check_kind(engine: StackedSAC, models: Sequence[Any]) -> None:
    """Both sides SAC-Lagrangian (a cost critic) or neither."""
    lagrangian = isinstance(engine, StackedSACLagrangian)
    for s, m in enumerate(models):
        if (getattr(m, "cost_critic", None) is not None) != lagrangian:
            raise ValueError(
                f"model {s} is {'a' if not lagrangian else 'not a'} SAC-Lagrangian model where "
                f"the engine is {'' if lagrangian else 'not '}one (cost critics must match)"
            )


def _write_layers(net: StackedMLP, member: int, layers: list[torch.nn.Linear], what: str) -> None:
    if len(layers) != len(net.weights):
        raise ValueError(
            f"{what} has {len(layers)} Linear layers, the engine {len(net.weights)} "
            "(net_arch must match)"
        )
    for w, b, lin in zip(net.weights, net.biases, layers, strict=True):
        if tuple(lin.weight.shape) != tuple(w.shape[1:]):
            raise ValueError(
                f"{what}: layer of shape {tuple(lin.weight.shape)} where the engine has "
                f"{tuple(w.shape[1:])} (obs/action size and net_arch must match)"
            )
        with torch.no_grad():
            lin.weight.copy_(w[member])
            lin.bias.copy_(b[member, 0])


def copy_to_sb3(engine: StackedSAC, seed_index: int, model: Any) -> None:
    """Write seed ``seed_index``'s actor, critics, target critics and learned temperature
    into the SB3 ``SAC`` model ``model`` (the inverse of :func:`copy_from_sb3` for one seed;
    optimiser moments are not copied, so ``model`` is for evaluation, not for training on).

    Raises:
        ValueError: ``seed_index`` is not a seed of ``engine``, the model's layers do not
            match the engine's sizes, or one temperature is learned and the other fixed.
    """
    if (
        isinstance(seed_index, bool)
        or not isinstance(seed_index, int)
        or not (0 <= seed_index < engine.n_seeds)
    ):
        raise ValueError(
            f"seed_index must be an integer in [0, {engine.n_seeds}), received {seed_index!r}"
        )
    s = seed_index
    _write_layers(engine.actor_latent, s, _linears(model.actor.latent_pi), "actor.latent_pi")
    _write_layers(engine.actor_mu, s, [model.actor.mu], "actor.mu")
    _write_layers(engine.actor_log_std, s, [model.actor.log_std], "actor.log_std")
    _write_ensembles(
        model,
        s,
        (("critic", engine.critic), ("critic_target", engine.critic_target)),
        2,
        "n_critics=2",
    )
    learned = getattr(model, "log_ent_coef", None)
    if (learned is None) != (engine.log_ent_coef is None):
        raise ValueError(
            "the model's and the engine's temperatures must both be learned or both fixed"
        )
    if learned is not None:
        assert engine.log_ent_coef is not None
        with torch.no_grad():
            learned.copy_(engine.log_ent_coef[s].detach().reshape(learned.shape))
    _check_kind(engine, [model])
    if isinstance(engine, StackedSACLagrangian):
        m = engine.n_cost_critics
        _write_ensembles(
            model,
            s,
            (
                ("cost_critic", engine.cost_critic),
                ("cost_critic_target", engine.cost_critic_target),
            ),
            m,
            f"n_cost_critics={m}",
        )
        with torch.no_grad():
            model.lagrange.raw.copy_(engine.lagrange.raw[s].reshape(model.lagrange.raw.shape))
