# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.7
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # GDC walkthrough
#
# Make the Optimal Trap, wrap a Stable-Baselines3 SAC with A-GDC, train briefly,
# look at the risk `kappa` and the switch `sigma` the critic produces, and run
# the theory checks. `GDC_BUDGET=tiny` (used in CI) shortens training to a
# smoke run; the default `small` budget takes a few minutes on two cores.

# %%
import os

import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np
import torch

import gdc_envs  # noqa: F401  (registers GDC/OptimalTrap-v0)
from gdc_envs.policies import detour_policy, edge_policy
from gdc_wrappers import geometric_risk, risk_switch
from gdc_wrappers.lab.runner.agents import DEFAULT_CONFIG, sac_kwargs
from gdc_wrappers.sb3 import GDCCallback, make_agdc_sac

BUDGET = os.environ.get("GDC_BUDGET", "small")
STEPS = {"tiny": 300, "small": 8_000, "full": 30_000}[BUDGET]
torch.manual_seed(0)
print("budget:", BUDGET, "training steps:", STEPS)

# %% [markdown]
# ## The environment and its trade-off
#
# The edge path is shorter (higher return without noise) but falls into the
# death zone often under actuation noise; the detour is safe.

# %%
env = gym.make("GDC/OptimalTrap-v0", render_mode="rgb_array")
for name, make_policy in [("edge", edge_policy), ("detour", detour_policy)]:
    obs, info = env.reset(seed=0)
    policy, total = make_policy(env), 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += reward
        if terminated or truncated:
            break
    print(f"{name:6s} return={total:6.2f} success={info['success']} crashed={info['crashed']}")
plt.imshow(env.render())
plt.axis("off")
plt.title("last scripted episode")
plt.show()

# %% [markdown]
# ## A-GDC-SAC with Stable-Baselines3
#
# `make_agdc_sac` returns a plain SB3 `SAC` whose replay buffer relabels rewards
# at sample time with the current target critic (Algorithm 1). The critic is a
# ReLU network, so the curvature term needs the Gaussian mollifier (preset
# `"relu"`): without it the exact action-Hessian is zero almost everywhere.

# %%
config = DEFAULT_CONFIG.replace(
    warmup_steps=100 if BUDGET == "tiny" else DEFAULT_CONFIG.warmup_steps
)
kwargs = sac_kwargs("quick", learning_starts=100 if BUDGET == "tiny" else 1000)
model = make_agdc_sac(gym.make("GDC/OptimalTrap-v0"), config, seed=0, **kwargs)
callback = GDCCallback()
model.learn(total_timesteps=STEPS, callback=callback)
history = callback.history
print(
    f"{len(history)} logged rollouts; last:",
    {k: round(v, 4) for k, v in history[-1].items()} if history else None,
)

# %%
if history:
    t = [h["timesteps"] for h in history]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3))
    for ax, key in zip(axes, ["kappa_mean", "sigma_mean", "kappa0"], strict=True):
        ax.plot(t, [h.get(key, np.nan) for h in history])
        ax.set_title(key)
        ax.set_xlabel("timesteps")
    plt.tight_layout()
    plt.show()

# %% [markdown]
# ## The risk field of the trained critic
#
# `geometric_risk` is one batched call: here it evaluates `kappa(s, pi(s))` on a
# grid of positions, the way the replay buffer does for a sampled batch.

# %%
base = gym.make("GDC/OptimalTrap-v0", render_mode="rgb_array").unwrapped
X, Y = base.arena_grid(48)
obs = torch.as_tensor(np.stack([X.ravel(), Y.ravel()], 1), dtype=torch.float32)
with torch.no_grad():
    actions = model.actor(obs, deterministic=True)
critic = model.critic_target


def q_min(o, a):
    return torch.min(*critic(o, a)).squeeze(-1)


risk = geometric_risk(q_min, obs, actions, config)
kappa = risk.kappa.reshape(X.shape).numpy()
sigma = risk_switch(risk.kappa, model.replay_buffer.gdc_state.controller.kappa0, config.k).reshape(
    X.shape
)
fig, axes = plt.subplots(1, 2, figsize=(9, 4))
for ax, field, title in [(axes[0], kappa, "kappa"), (axes[1], sigma.numpy(), "sigma")]:
    im = ax.imshow(field, extent=(-1, 1, -1, 1), origin="upper")
    ax.add_patch(
        plt.Rectangle(
            tuple(base.trap_lower), *(base.trap_upper - base.trap_lower), fill=False, color="red"
        )
    )
    ax.set_title(title)
    fig.colorbar(im, ax=ax)
plt.show()
print("fallbacks:", risk.n_fallback, "method:", risk.method)

# %% [markdown]
# ## The theory checks
#
# `gdc_theory.verify` checks each theory claim of the source numerically and says
# what holds and what does not, with a witness.

# %%
from gdc_theory import verify

report = verify(quick=True, seed=0, checks=("lemma32", "theorem33") if BUDGET == "tiny" else None)
print(report.to_table())
