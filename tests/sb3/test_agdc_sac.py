"""Stable-Baselines3 integration: the relabelled replay buffer, callback, save/load, vector envs."""

from __future__ import annotations

import copy
import csv
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize
from stable_baselines3.her import HerReplayBuffer

import gdc_envs  # noqa: F401
from gdc_wrappers.config import GDCConfig
from gdc_wrappers.core.controller import AdaptiveThreshold
from gdc_wrappers.core.hook import gdc_shaped_rewards
from gdc_wrappers.lab.runner.agents import build_agent
from gdc_wrappers.sb3 import (
    GDCCallback,
    GDCReplayBuffer,
    attach_gdc,
    load_agdc_sac,
    make_agdc_sac,
)
from gdc_wrappers.sb3.buffers import batch_stats, critic_heads

ENV_ID = "GDC/OptimalTrap-v0"
SMALL = {"policy_kwargs": {"net_arch": [16, 16]}, "batch_size": 64}
CFG = GDCConfig(c=0.5, warmup_steps=3, eta=0.5, beta=0.2, cost_target=0.1)


def filled(config: GDCConfig = CFG, n: int = 300, seed: int = 0, **kw) -> SAC:
    """An A-GDC-SAC whose buffer holds ``n`` random-action transitions (no gradient step yet)."""
    model = make_agdc_sac(gym.make(ENV_ID), config, seed=seed, learning_starts=n, **SMALL, **kw)
    model.learn(n)
    assert (
        model.replay_buffer.gdc_state.controller is None
        or model.replay_buffer.gdc_state.controller.n_updates == 0
    )
    return model


def rows(buffer: GDCReplayBuffer, inds: np.ndarray) -> dict[str, torch.Tensor]:
    return {
        name: torch.as_tensor(getattr(buffer, name)[inds, 0])
        for name in ("observations", "actions", "next_observations", "rewards", "costs")
    }


def copy_controller(model: SAC) -> AdaptiveThreshold:
    state = model.replay_buffer.gdc_state
    twin = AdaptiveThreshold(state.config)
    twin.load_state_dict(state.controller.state_dict())
    return twin


def test_costs_are_stored_from_infos() -> None:
    model = filled(n=600)
    buf = model.replay_buffer
    costs, rewards, dones = (
        buf.costs[: buf.pos, 0],
        buf.rewards[: buf.pos, 0],
        buf.dones[: buf.pos, 0],
    )
    assert set(np.unique(costs)) <= {0.0, 1.0} and costs.sum() > 0  # random play crashes
    crash = costs == 1.0
    # A crash terminates the episode and carries the crash penalty (10) in the raw reward.
    assert bool((dones[crash] == 1.0).all()) and bool((rewards[crash] < -9.0).all())


@pytest.mark.parametrize("next_action", ["mean", "sample"])
def test_relabelled_rewards_equal_the_functional_hook(next_action: str) -> None:
    model = filled(next_action=next_action)
    buf = model.replay_buffer
    twin = copy_controller(model)
    inds = np.arange(0, 256, 2)
    risk_state = buf.gdc_state.risk_generator.get_state()
    batch = buf.shaped_samples(inds)
    samples = batch.samples
    raw = rows(buf, inds)
    if next_action == "mean":
        with torch.no_grad():
            next_actions = model.actor(raw["next_observations"], deterministic=True)
    else:
        # a' ~ pi(s'): the squashed Gaussian with noise from the state's seeded generator.
        gen = torch.Generator().manual_seed(buf.gdc_state.sampler_seed)
        with torch.no_grad():
            mean, log_std, _ = model.actor.get_action_dist_params(raw["next_observations"])
        next_actions = torch.tanh(mean + log_std.exp() * torch.randn(mean.shape, generator=gen))
    torch.testing.assert_close(batch.next_actions, next_actions, rtol=0, atol=0)
    expected = gdc_shaped_rewards(
        raw["rewards"][:, None],
        raw["next_observations"],
        next_actions,
        critic_heads(model.critic_target),  # the twin heads: each sample's smaller one
        CFG,
        controller=twin,
        costs=raw["costs"],
        generator=torch.Generator().set_state(risk_state),
    )
    assert torch.equal(samples.rewards, expected.rewards)
    assert torch.equal(batch.shaped.kappa, expected.kappa)
    assert samples.rewards.shape == (len(inds), 1)
    assert buf.gdc_state.controller.state_dict() == twin.state_dict()
    assert torch.equal(samples.next_observations, raw["next_observations"])


@pytest.mark.parametrize(
    ("optimize_memory_usage", "buffer_size"),
    [(False, 1000), (False, 150), (True, 1000), (True, 150)],
    ids=["filling", "full", "memory-filling", "memory-full"],
)
def test_sample_shaped_is_sb3s_sample_with_what_the_shaping_computed(
    optimize_memory_usage: bool, buffer_size: int
) -> None:
    model = filled(
        n=200,
        buffer_size=buffer_size,
        optimize_memory_usage=optimize_memory_usage,
        replay_buffer_kwargs={"handle_timeout_termination": not optimize_memory_usage},
    )
    assert model.replay_buffer.full == (buffer_size < 200)
    twin = copy.deepcopy(model)
    attach_gdc(twin)
    np.random.seed(7)  # noqa: NPY002  (SB3 draws the rows from numpy's global RNG)
    plain = model.replay_buffer.sample(64)  # SB3's ReplayBuffer.sample
    np.random.seed(7)  # noqa: NPY002
    got = twin.replay_buffer.sample_shaped(64)
    for name in ("observations", "actions", "next_observations", "dones", "rewards"):
        assert torch.equal(getattr(got.samples, name), getattr(plain, name)), name
    assert twin.gdc_state.state_dict() == model.gdc_state.state_dict()  # one update each


def test_each_batch_returns_its_statistics_and_the_state_keeps_their_means() -> None:
    model = filled()
    buf, state = model.replay_buffer, model.gdc_state
    a, b = buf.shaped_samples(np.arange(64)), buf.shaped_samples(np.arange(64, 128))
    rewards = torch.as_tensor(buf.rewards[64:128, :1])
    assert b.stats == batch_stats(b.shaped, rewards, buf.costs[64:128, 0])
    assert set(a.stats) == {
        "kappa_mean",
        "sigma_mean",
        "grad_norm_mean",
        "curvature_mean",
        "fallback_share",
        "batch_cost",
        "positive_removed",
    }
    ctrl = state.controller
    means = state.pop_stats()
    assert ctrl.kappa_max is None and np.isnan(means.pop("kappa_max"))  # still in warm-up
    assert means == {
        **{k: (a.stats[k] + b.stats[k]) / 2 for k in a.stats},
        "n_batches": 2.0,
        "kappa0": ctrl.kappa0,
        "cost_ema": ctrl.cost_ema,
        "in_warmup": 1.0,
    }
    assert state.pop_stats() == {}  # popped
    fixed = filled(GDCConfig(c=0.0, kappa0=0.3), adaptive=False)
    fixed.replay_buffer.shaped_samples(np.arange(8))
    assert fixed.gdc_state.pop_stats()["kappa0"] == 0.3


def test_non_positive_rewards_are_unchanged() -> None:
    model = filled()
    buf = model.replay_buffer
    buf.rewards[: buf.pos] = -np.abs(buf.rewards[: buf.pos])
    inds = np.arange(buf.pos)
    samples = buf._get_samples(inds)
    assert torch.equal(samples.rewards[:, 0], torch.as_tensor(buf.rewards[inds, 0]))


def test_sigma_one_removes_positive_rewards_from_the_target() -> None:
    cfg = GDCConfig(k=50.0, c=0.0, kappa0=0.0)
    model = filled(cfg, adaptive=False)
    buf = model.replay_buffer
    with torch.no_grad():  # a steep target critic: ||grad_a Q|| >> kappa0 everywhere
        for q in model.critic_target.q_networks:
            q[-1].weight.mul_(1e4)
    inds = np.arange(buf.pos)
    batch = buf.shaped_samples(inds)
    samples = batch.samples
    raw = torch.as_tensor(buf.rewards[inds, 0])
    assert bool((raw > 0).any())
    assert torch.equal(batch.shaped.sigma, torch.ones(len(inds)))
    assert torch.equal(samples.rewards[:, 0], torch.clamp(raw, max=0.0))


@pytest.mark.parametrize("direction", ["cautious", "paper"])
def test_costs_reach_the_controller(direction: str) -> None:
    cfg = CFG.replace(controller_direction=direction, warmup_steps=1, kappa0=0.05)
    model = filled(cfg)
    buf, ctrl = model.replay_buffer, model.replay_buffer.gdc_state.controller
    inds = np.arange(64)
    buf.costs[:] = 0.0
    buf._get_samples(inds)  # warm-up step: kappa_max from this batch's kappa
    start = ctrl.kappa0
    assert 0 < start < ctrl.kappa_max
    buf.costs[:] = 1.0
    ema = ctrl.cost_ema
    for _ in range(3):
        buf._get_samples(inds)
        ema = (1 - cfg.beta) * ema + cfg.beta * 1.0
    assert ctrl.cost_ema == pytest.approx(ema, rel=1e-12)
    if direction == "cautious":
        assert ctrl.kappa0 < start  # cost above target: lower threshold, more caution
    else:
        assert ctrl.kappa0 > start  # eq. 2.7 as printed: less caution


def test_save_load_round_trip_restores_the_controller(tmp_path: Path) -> None:
    model = make_agdc_sac(gym.make(ENV_ID), CFG, seed=1, learning_starts=100, **SMALL)
    model.learn(160, callback=GDCCallback())
    state = model.replay_buffer.gdc_state
    assert state.controller.n_updates > CFG.warmup_steps
    model.save(tmp_path / "agdc.zip")
    saved = state.state_dict()
    loaded = load_agdc_sac(tmp_path / "agdc.zip", env=gym.make(ENV_ID))
    restored = loaded.replay_buffer.gdc_state
    assert restored.state_dict() == saved
    # Both continue identically on the same data (same buffer contents, same sampler stream).
    for name in ("observations", "next_observations", "actions", "rewards", "costs", "dones"):
        getattr(loaded.replay_buffer, name)[:] = getattr(model.replay_buffer, name)
    loaded.replay_buffer.pos = model.replay_buffer.pos
    inds = np.arange(50)
    a = model.replay_buffer._get_samples(inds).rewards
    b = loaded.replay_buffer._get_samples(inds).rewards
    assert torch.equal(a, b)
    assert restored.state_dict() == state.state_dict()
    # SAC.load alone keeps the state; attach_gdc attaches it (a callback only observes).
    plain = SAC.load(tmp_path / "agdc.zip", env=gym.make(ENV_ID))
    assert plain.gdc_state.state_dict() == saved
    with pytest.raises(RuntimeError, match="not attached"):
        plain.replay_buffer._get_samples(inds)
    with pytest.raises(RuntimeError, match=r"not attached.*attach_gdc"):
        plain.learn(5, callback=GDCCallback(), reset_num_timesteps=False)
    attach_gdc(plain)
    cb = GDCCallback(config=CFG)
    plain.learn(110, callback=cb, reset_num_timesteps=False)
    assert plain.replay_buffer.gdc_state is plain.gdc_state and cb.history


def test_seeded_training_is_reproducible() -> None:
    params = []
    for _ in range(2):
        model = make_agdc_sac(gym.make(ENV_ID), CFG, seed=3, learning_starts=100, **SMALL)
        model.learn(170)
        params.append([p.detach().clone() for p in model.policy.parameters()])
        kappa0 = model.replay_buffer.gdc_state.controller.kappa0
    assert all(torch.equal(a, b) for a, b in zip(*params, strict=True))
    other = make_agdc_sac(gym.make(ENV_ID), CFG, seed=4, learning_starts=100, **SMALL)
    other.learn(170)
    assert not all(
        torch.equal(a, b) for a, b in zip(params[0], other.policy.parameters(), strict=True)
    )
    assert np.isfinite(kappa0)


def test_unsupported_setups_are_refused() -> None:
    env = gym.make(ENV_ID)
    with pytest.raises(ValueError, match="HerReplayBuffer"):
        make_agdc_sac(env, CFG, replay_buffer_class=HerReplayBuffer)
    with pytest.raises(ValueError, match="n-step"):
        make_agdc_sac(env, CFG, n_steps=3)
    with pytest.raises(ValueError, match="n-step"):
        GDCReplayBuffer(10, env.observation_space, env.action_space, n_steps=3)
    box = spaces.Box(-1, 1, (2,))
    with pytest.raises(TypeError, match="Dict observation"):
        GDCReplayBuffer(10, spaces.Dict({"x": box}), box)
    with pytest.raises(TypeError, match="Box action"):
        GDCReplayBuffer(10, box, spaces.Discrete(3))
    plain = SAC("MlpPolicy", env, **SMALL)
    with pytest.raises(ValueError, match="GDCReplayBuffer"):
        attach_gdc(plain)
    with pytest.raises(ValueError, match="GDCReplayBuffer"):
        plain.learn(10, callback=GDCCallback())
    with pytest.raises(ValueError, match="gSDE"):
        make_agdc_sac(env, CFG, use_sde=True)
    model = make_agdc_sac(env, CFG, seed=0)
    with pytest.raises(ValueError, match="differs"):
        attach_gdc(model, CFG.replace(k=1.0))
    with pytest.raises(ValueError, match="differs"):
        model.learn(10, callback=GDCCallback(CFG.replace(k=1.0)))


def test_the_callback_only_observes(monkeypatch: pytest.MonkeyPatch) -> None:
    model = make_agdc_sac(gym.make(ENV_ID), CFG, seed=0, learning_starts=50, **SMALL)
    state = model.gdc_state

    def attach(*args: object) -> None:
        raise AssertionError("attached again")

    monkeypatch.setattr(model.replay_buffer, "attach", attach)
    cb = GDCCallback()
    model.learn(120, callback=cb)
    assert model.gdc_state is state and model.replay_buffer.gdc_state is state
    assert cb.history[-1]["timesteps"] == 120.0
    assert sum(h["n_batches"] for h in cb.history) == state.controller.n_updates
    assert state.controller.n_updates == model._n_updates > 0


def test_missing_cost_is_a_clear_error() -> None:
    env = gym.make("Pendulum-v1")
    model = make_agdc_sac(env, CFG, seed=0, learning_starts=5, **SMALL)
    with pytest.raises(KeyError, match="cost"):
        model.learn(3)


def test_dummy_vec_env_with_two_envs_logs_gdc_values(tmp_path: Path) -> None:
    venv = make_vec_env(ENV_ID, n_envs=2, seed=0, vec_env_cls=DummyVecEnv)
    model = make_agdc_sac(venv, CFG, seed=0, learning_starts=100, **SMALL)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    cb = GDCCallback()
    model.learn(400, callback=cb, log_interval=1)
    assert model.replay_buffer.n_envs == 2
    assert model.replay_buffer.gdc_state.controller.n_updates > 50
    with open(tmp_path / "progress.csv") as fh:
        header = next(csv.reader(fh))
    for key in (
        "gdc/kappa_mean",
        "gdc/sigma_mean",
        "gdc/kappa0",
        "gdc/cost_ema",
        "gdc/fallback_share",
    ):
        assert key in header
    last = cb.history[-1]
    assert 0.0 <= last["sigma_mean"] <= 1.0 and np.isfinite(last["kappa_mean"])
    assert set(last) == {
        *("kappa_mean", "sigma_mean", "grad_norm_mean", "curvature_mean", "fallback_share"),
        *("batch_cost", "positive_removed", "n_batches", "kappa0", "cost_ema", "kappa_max"),
        *("in_warmup", "timesteps"),
    }


def test_subproc_vec_env_with_vec_normalize_shapes_the_normalised_reward() -> None:
    # "module:id" makes each worker process import gdc_envs (which registers the id).
    venv = VecNormalize(
        make_vec_env(f"gdc_envs:{ENV_ID}", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv)
    )
    try:
        model = make_agdc_sac(venv, CFG, seed=0, learning_starts=100, next_action="mean", **SMALL)
        model.learn(200)
        buf = model.replay_buffer
        twin = copy_controller(model)
        # SB3 draws env indices from the global NumPy RNG: replay its draw.
        np.random.seed(5)  # noqa: NPY002
        inds = np.arange(64)
        env_idx = np.random.randint(0, 2, size=64)  # noqa: NPY002
        np.random.seed(5)  # noqa: NPY002
        samples = buf._get_samples(inds, env=venv)
        raw = buf.rewards[inds, env_idx].reshape(-1, 1)
        normalised = torch.as_tensor(venv.normalize_reward(raw).astype(np.float32))
        next_obs = torch.as_tensor(venv.normalize_obs(buf.next_observations[inds, env_idx]))
        with torch.no_grad():
            next_actions = model.actor(next_obs, deterministic=True)
        expected = gdc_shaped_rewards(
            normalised,
            next_obs,
            next_actions,
            model.critic_target,
            CFG,
            controller=twin,
            costs=torch.as_tensor(buf.costs[inds, env_idx]),
        )
        assert not torch.allclose(normalised, torch.as_tensor(raw))  # normalisation is active
        torch.testing.assert_close(samples.rewards, expected.rewards)
    finally:
        venv.close()


@pytest.mark.slow
def test_short_agdc_run_beats_the_random_policy() -> None:
    model = build_agent("agdc", ENV_ID, seed=0, net=[32, 32])
    model.learn(3000)

    def mean_return(policy) -> float:
        env = gym.make(ENV_ID)
        total = 0.0
        for ep in range(5):
            obs, _ = env.reset(seed=100 + ep)
            done = False
            while not done:
                obs, r, term, trunc, _ = env.step(policy(obs))
                total += float(r)
                done = term or trunc
        return total / 5

    space = gym.make(ENV_ID).action_space
    space.seed(0)
    random_return = mean_return(lambda o: space.sample())
    trained = mean_return(lambda o: model.predict(o, deterministic=True)[0])
    assert trained > random_return + 5.0, (trained, random_return)
