"""AGDCSAC.train: one ``a'`` for the risk and the target, and the target critics read once.

The reference is SB3's own ``SAC.train`` on a deep copy of the same model, with its
next-action draw replaced by the buffer's (the one the risk was read at): with the same
``a'`` both updates must leave bit-identical networks, temperature and controller.
"""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import SAC

import gdc_envs  # noqa: F401
from gdc_wrappers.config import GDCConfig
from gdc_wrappers.core.hook import gdc_shaped_rewards
from gdc_wrappers.sb3 import AGDCSAC, GDCReplayBuffer, attach_gdc
from gdc_wrappers.sb3.buffers import GDCSamples, critic_heads

ENV_ID = "GDC/OptimalTrap-v0"


def _model(config: GDCConfig, **kw) -> AGDCSAC:
    kw.setdefault("policy_kwargs", {"net_arch": [32, 32]})
    model = AGDCSAC(
        "MlpPolicy",
        gym.make(ENV_ID),
        gdc_config=config,
        seed=0,
        learning_starts=200,
        buffer_size=1000,
        batch_size=64,
        **kw,
    )
    model.learn(200)  # random-action transitions only: learning_starts == steps
    return model


def _recording(buffer: GDCReplayBuffer) -> list[GDCSamples]:
    """Every shaped batch ``buffer`` returns from now on, in order (also through ``sample``)."""
    seen: list[GDCSamples] = []
    shape = buffer.shaped_samples

    def shaped_samples(batch_inds, env=None):
        seen.append(shape(batch_inds, env))
        return seen[-1]

    buffer.shaped_samples = shaped_samples
    return seen


def _reference_with_buffer_draw(model: AGDCSAC) -> AGDCSAC:
    """A deep copy whose SB3 target takes the buffer's a' and log-prob instead of a new draw."""
    ref = copy.deepcopy(model)
    attach_gdc(ref)
    own = ref.actor.action_log_prob
    shaped = _recording(ref.replay_buffer)  # SB3's sample -> _get_samples -> shaped_samples

    def next_from_buffer(obs: torch.Tensor):
        if torch.is_grad_enabled():  # the policy's action at s (the actor loss)
            return own(obs)
        return shaped[-1].next_actions, shaped[-1].next_log_prob  # the target's a' ~ pi(s')

    ref.actor.action_log_prob = next_from_buffer
    return ref


def _seed(n: int) -> None:
    """SB3 samples batch indices from numpy's global RNG and the policy's noise from torch's."""
    np.random.seed(n)  # noqa: NPY002 - the global stream SB3's ReplayBuffer.sample reads
    torch.manual_seed(n)


def _train_both(model: AGDCSAC, ref: AGDCSAC, seed: int, steps: int) -> None:
    """``steps`` updates of ``model`` by its own ``train`` and of ``ref`` by SB3's
    ``SAC.train``, each from the same global RNG state."""
    _seed(seed)
    model.train(gradient_steps=steps, batch_size=64)
    _seed(seed)
    SAC.train(ref, gradient_steps=steps, batch_size=64)


def _max_param_diff(a: AGDCSAC, b: AGDCSAC) -> float:
    return max(
        float((p - q).detach().abs().max())
        for p, q in zip(a.policy.parameters(), b.policy.parameters(), strict=True)
    )


@pytest.mark.parametrize(
    ("config", "policy_kwargs", "ent_coef"),
    [
        (GDCConfig.preset("softplus", warmup_steps=5), {"net_arch": [32, 32]}, "auto"),
        (
            GDCConfig(c=0.0, warmup_steps=5),
            {"net_arch": [32, 32], "optimizer_class": torch.optim.SGD},
            0.05,
        ),
    ],
    ids=["softplus-adam-auto-alpha", "gradient-sgd-fixed-alpha"],
)
def test_update_equals_sb3_train_at_the_same_next_action(config, policy_kwargs, ent_coef):
    model = _model(config, policy_kwargs=policy_kwargs, ent_coef=ent_coef)
    ref = _reference_with_buffer_draw(model)
    _train_both(model, ref, seed=3, steps=6)

    assert _max_param_diff(model, ref) == 0.0
    if ent_coef == "auto":
        assert model.log_ent_coef.item() == ref.log_ent_coef.item()
    c_model, c_ref = model.gdc_state.controller, ref.gdc_state.controller
    assert c_model.n_updates == c_ref.n_updates == 6
    assert c_model.kappa0 == c_ref.kappa0
    assert model._n_updates == ref._n_updates == 6
    # ... and the update moved the networks (the comparison is not between two no-ops).
    fresh = _model(config, policy_kwargs=policy_kwargs, ent_coef=ent_coef)
    assert _max_param_diff(model, fresh) > 0.0


def test_update_differs_from_sb3_train_with_its_own_draw():
    """Without the shared draw SB3's target uses another a': the updates differ, so the
    equality above is the shared draw's doing."""
    config = GDCConfig.preset("softplus", warmup_steps=5)
    model = _model(config)
    ref = copy.deepcopy(model)
    attach_gdc(ref)
    _train_both(model, ref, seed=3, steps=3)
    assert _max_param_diff(model, ref) > 0.0


def test_target_batch_reuses_the_risks_draw_and_values():
    model = _model(GDCConfig.preset("softplus", warmup_steps=5))
    buf = model.replay_buffer
    shaped = _recording(buf)
    batch = buf.sample_with_target(64)
    data = batch.samples
    assert len(shaped) == 1 and batch.next_actions is shaped[0].next_actions
    with torch.no_grad():
        q = torch.cat(model.critic_target(data.next_observations, batch.next_actions), dim=1)
        mean, log_std, _ = model.actor.get_action_dist_params(data.next_observations)
    assert torch.equal(batch.next_q, q.min(dim=1, keepdim=True).values)
    # log pi(a'|s') of the same draw, by SB3's squashed-Gaussian density at atanh(a').
    dist = model.actor.action_dist.proba_distribution(mean, log_std)
    expected = dist.log_prob(batch.next_actions).reshape(-1, 1)
    assert torch.allclose(batch.next_log_prob, expected, atol=1e-3, rtol=1e-4)
    # The shaped rewards are the buffer's own shaping of this batch.
    assert data.rewards is shaped[0].samples.rewards and batch.shaped is shaped[0].shaped


def test_min_critic_values_are_the_critics_values():
    model = _model(GDCConfig.preset("softplus", warmup_steps=5))
    obs = torch.randn(50, 2)
    act = torch.rand(50, 2) * 2 - 1
    shaped = gdc_shaped_rewards(
        torch.ones(50),
        obs,
        act,
        critic_heads(model.critic_target),
        GDCConfig.preset("softplus"),
    )
    with torch.no_grad():
        q = torch.cat(model.critic_target(obs, act), dim=1)
    assert shaped.risk.values is not None and shaped.risk.values.shape == (2, 50)
    assert torch.equal(shaped.risk.values.T, q)
    assert torch.equal(shaped.q_min, q.min(dim=1).values)
    single = gdc_shaped_rewards(
        torch.ones(50), obs, act, critic_heads(model.critic_target)[0], GDCConfig.preset("softplus")
    )
    assert single.q_min is None


def test_mean_next_action_draws_its_own_target_sample():
    model = _model(GDCConfig(c=0.0, warmup_steps=5), next_action="mean")
    buf = model.replay_buffer
    shaped = _recording(buf)
    batch = buf.sample_with_target(64)
    # The risk's a' is tanh(mean); the target's is a sample, with its log-prob.
    assert shaped[0].next_log_prob is None
    assert not torch.equal(batch.next_actions, shaped[0].next_actions)
    assert batch.next_log_prob.shape == (64, 1) and batch.next_q.shape == (64, 1)
    with torch.no_grad():
        q = torch.cat(model.critic_target(batch.samples.next_observations, batch.next_actions), 1)
    assert torch.equal(batch.next_q, q.min(dim=1, keepdim=True).values)
    model.train(gradient_steps=2, batch_size=64)
    assert model._n_updates == 2


def test_shared_target_off_is_sb3s_train():
    model = _model(GDCConfig(c=0.0, warmup_steps=5), shared_target=False)
    ref = copy.deepcopy(model)
    attach_gdc(ref)
    _train_both(model, ref, seed=5, steps=3)
    assert _max_param_diff(model, ref) == 0.0
    with pytest.raises(TypeError, match="shared_target"):
        _model(GDCConfig(c=0.0), shared_target="yes")


@pytest.mark.parametrize(
    ("config", "policy_kwargs"),
    [
        # kappa read at (s, a) (eq. 2.4): the risk's values are not the target's.
        (GDCConfig(c=0.0, warmup_steps=5, evaluate_at="current"), {"net_arch": [32, 32]}),
        # One critic: min_critic_risk keeps no values.
        (GDCConfig(c=0.0, warmup_steps=5), {"net_arch": [32, 32], "n_critics": 1}),
    ],
    ids=["evaluate-at-current", "one-critic"],
)
def test_target_values_fall_back_to_the_target_critics(config, policy_kwargs):
    model = _model(config, policy_kwargs=policy_kwargs)
    batch = model.replay_buffer.sample_with_target(64)
    with torch.no_grad():
        q = torch.cat(model.critic_target(batch.samples.next_observations, batch.next_actions), 1)
    assert torch.equal(batch.next_q, q.min(dim=1, keepdim=True).values)
    ref = _reference_with_buffer_draw(model)
    _train_both(model, ref, seed=4, steps=3)
    assert _max_param_diff(model, ref) == 0.0


def test_gsde_with_the_mean_next_action_trains_on_fresh_noise():
    model = _model(GDCConfig(c=0.0, warmup_steps=5), next_action="mean", use_sde=True)
    before = [p.detach().clone() for p in model.actor.parameters()]
    noise = model.actor.action_dist.exploration_mat.clone()
    model.train(gradient_steps=2, batch_size=64)
    assert model._n_updates == 2
    assert not torch.equal(model.actor.action_dist.exploration_mat, noise)
    assert any(not torch.equal(p, q) for p, q in zip(model.actor.parameters(), before, strict=True))
