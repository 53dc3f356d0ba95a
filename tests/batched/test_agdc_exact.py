"""The stacked A-GDC update against S separate ``AGDCSAC.train`` calls.

Each ``AGDCSAC`` model's own ``GDCReplayBuffer`` holds the same transitions (and costs) as
the engine's batches are cut from; before each ``train(1)`` numpy's and torch's global
generators are seeded, so the model's minibatch rows and its ``a ~ pi(s)`` noise are
reproducible, and the ``a'`` noise is the next draw of the model's own sampler generator.
The model's shaped batches are read by wrapping its buffer's ``sample_with_target`` with a
pass-through recorder (it returns what the buffer returns).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import torch
from stable_baselines3.common.logger import configure
from support import SpacesOnlyEnv

from gdc_wrappers.batched import StackedAGDC, StackedBatch, copy_from_sb3
from gdc_wrappers.config import GDCConfig
from gdc_wrappers.core.surrogate import compiled_fallbacks
from gdc_wrappers.sb3 import AGDCSAC

OBS, ACT = SpacesOnlyEnv.observation_space.shape[0], SpacesOnlyEnv.action_space.shape[0]
B, N = 64, 300


def _data(n_seeds, seed):
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, (n_seeds, N, OBS)).astype(np.float32)
    return {
        "obs": obs,
        "actions": rng.uniform(-1, 1, (n_seeds, N, ACT)).astype(np.float32),
        "next_obs": np.clip(obs + 0.1 * rng.standard_normal(obs.shape), -1, 1).astype(np.float32),
        "rewards": rng.standard_normal((n_seeds, N)).astype(np.float32),
        "dones": (rng.uniform(size=(n_seeds, N)) < 0.05).astype(np.float32),
        "costs": (rng.uniform(size=(n_seeds, N)) < 0.2).astype(np.float32),
    }


class _Recorder:
    def __init__(self, method):
        self.method, self.batches = method, []

    def __call__(self, *args, **kwargs):
        out = self.method(*args, **kwargs)
        self.batches.append(out)
        return out


def _schedule(s):
    """GDC-Dynamic's curvature weight for seed ``s``: a per-sample function of ``[s, s']``
    (each seed its own, as each fits its own predictor)."""

    def c(history):
        speed = (history[:, 1] - history[:, 0]).norm(dim=-1)
        return (0.5 + 0.5 * s) * (1.0 + torch.tanh(4.0 * speed))

    return c


def _models(n_seeds, arch, config, adaptive, data, schedules=None, next_action="sample"):
    models = []
    for s in range(n_seeds):
        extra = (
            {}
            if schedules is None
            else {"replay_buffer_kwargs": {"curvature_schedule": schedules[s]}}
        )
        m = AGDCSAC(
            "MlpPolicy",
            SpacesOnlyEnv(),
            gdc_config=config,
            adaptive=adaptive,
            seed=200 + s,
            batch_size=B,
            learning_rate=1e-3,
            buffer_size=N,
            policy_kwargs={"net_arch": arch},
            device="cpu",
            next_action=next_action,
            **extra,
        )
        m.set_logger(configure(None, []))
        buf = m.replay_buffer
        for i in range(N):
            buf.add(
                data["obs"][s, i : i + 1],
                data["next_obs"][s, i : i + 1],
                data["actions"][s, i : i + 1],
                data["rewards"][s, i : i + 1],
                data["dones"][s, i : i + 1],
                [{"cost": float(data["costs"][s, i])}],
            )
        buf.sample_with_target = _Recorder(buf.sample_with_target)
        models.append(m)
    return models


def _seed(s, t):
    return 5000 * s + t + 11


def _engine_inputs(models, data, t, next_action="sample"):
    """The rows, the noise of a ~ pi(s) and of a' ~ pi(s') that model s's train(1) uses at
    step t. With ``next_action="mean"`` the target's a' is the first draw of torch's global
    generator (the buffer samples it before the update's a ~ pi(s))."""
    rows, noise, next_noise = [], [], []
    for s, m in enumerate(models):
        # SB3's buffers draw rows from numpy's global generator; the buffer is full: rows 0..N-1
        np.random.seed(_seed(s, t))  # noqa: NPY002
        rows.append(np.random.randint(0, N, size=B))  # noqa: NPY002
        torch.manual_seed(_seed(s, t))
        if next_action == "mean":
            next_noise.append(torch.empty(B, ACT).normal_())
        else:
            g = torch.Generator().manual_seed(0)
            g.set_state(m.gdc_state.generator.get_state())
            next_noise.append(torch.randn((B, ACT), generator=g, dtype=torch.float32))
        noise.append(torch.empty(B, ACT).normal_())
    take = lambda key: torch.as_tensor(np.stack([data[key][s][r] for s, r in enumerate(rows)]))  # noqa: E731
    batch = StackedBatch(
        take("obs"),
        take("actions"),
        take("next_obs"),
        take("dones")[..., None],
        take("rewards")[..., None],
    )
    return batch, torch.stack(noise), torch.stack(next_noise), take("costs")


def _rel(a, b):
    a, b = torch.as_tensor(a, dtype=torch.float64), torch.as_tensor(b, dtype=torch.float64)
    finite = torch.isfinite(b)
    assert torch.equal(finite, torch.isfinite(a))
    scale = float(b[finite].abs().max()) if bool(finite.any()) else 1.0
    return (
        float((a[finite] - b[finite]).abs().max()) / max(scale, 1e-12)
        if bool(finite.any())
        else 0.0
    )


CONFIG = GDCConfig.preset("softplus", warmup_steps=5, eta=0.05, cost_target=0.01)


@pytest.mark.parametrize(
    "arch, config, adaptive, n_updates, tol, risk_path, compile_risk, mode",
    [
        ([64, 64], CONFIG, True, 1, 1e-5, "stacked", False, None),
        ([64, 64], CONFIG, True, 1, 1e-5, "per_seed", False, None),
        ([16], CONFIG, True, 50, 1e-4, "stacked", False, None),
        ([64, 64], CONFIG, True, 50, 1e-4, "stacked", False, None),
        ([64, 64], CONFIG, True, 50, 1e-4, "per_seed", False, None),
        # fixed threshold
        ([16], CONFIG.replace(kappa0=1.0), False, 20, 1e-4, "auto", False, None),
        # gradient only: per seed
        ([16], CONFIG.replace(c=0.0), True, 20, 1e-4, "auto", False, None),
        # curvature only
        ([16], CONFIG.replace(use_gradient=False), True, 20, 1e-4, "auto", False, None),
        ([16], CONFIG.replace(controller_direction="paper"), True, 20, 1e-4, "auto", False, None),
        ([16], CONFIG.replace(kappa_max_mode="running"), True, 20, 1e-4, "auto", False, None),
        ([16], CONFIG.replace(evaluate_at="current"), True, 20, 1e-4, "auto", False, None),
        # the closed form through torch.compile: the same updates to float rounding
        ([64, 64], CONFIG, True, 50, 1e-4, "stacked", True, None),
        # GDC-Dynamic: a per-sample curvature weight from each seed's own schedule
        ([64, 64], CONFIG, True, 1, 1e-5, "stacked", False, "dynamic"),
        ([16], CONFIG, True, 20, 1e-4, "stacked", False, "dynamic"),
        ([16], CONFIG, True, 20, 1e-4, "per_seed", False, "dynamic"),
        # the risk at the mean action tanh(mean(s')), the target at its own sample
        ([64, 64], CONFIG, True, 1, 1e-5, "stacked", False, "mean"),
        ([16], CONFIG, True, 20, 1e-4, "stacked", False, "mean"),
        ([16], CONFIG, True, 20, 1e-4, "per_seed", False, "mean"),
    ],
)
def test_stacked_agdc_matches_agdcsac(
    arch, config, adaptive, n_updates, tol, risk_path, compile_risk, mode
):
    """``mode``: ``None``, ``"dynamic"`` (GDC-Dynamic's schedules) or ``"mean"`` (the
    risk's a' is the mean action)."""
    n_seeds = 2
    data = _data(n_seeds, seed=1)
    next_action = "mean" if mode == "mean" else "sample"
    schedules = [_schedule(s) for s in range(n_seeds)] if mode == "dynamic" else None
    models = _models(n_seeds, arch, config, adaptive, data, schedules, next_action)
    engine = StackedAGDC(
        n_seeds,
        OBS,
        ACT,
        arch,
        gdc_config=config,
        adaptive=adaptive,
        risk_path=risk_path,
        compile_risk=compile_risk,
        curvature_schedules=schedules,
        next_action=next_action,
    )
    copy_from_sb3(engine, models)
    worst = {"kappa": 0.0, "sigma": 0.0, "rewards": 0.0, "params": 0.0}
    for t in range(n_updates):
        batch, noise, next_noise, costs = _engine_inputs(models, data, t, next_action)
        for s, m in enumerate(models):
            np.random.seed(_seed(s, t))  # noqa: NPY002
            torch.manual_seed(_seed(s, t))
            m.train(gradient_steps=1, batch_size=B)
        _, shaped = engine.update_gdc(batch, noise, next_noise, costs)
        for s, m in enumerate(models):
            ref = m.replay_buffer.sample_with_target.batches[-1]
            worst["kappa"] = max(worst["kappa"], _rel(shaped.kappa[s], ref.shaped.kappa))
            worst["sigma"] = max(worst["sigma"], _rel(shaped.sigma[s], ref.shaped.sigma))
            worst["rewards"] = max(worst["rewards"], _rel(shaped.rewards[s], ref.samples.rewards))
            assert math.isclose(
                float(shaped.kappa0[s]), ref.shaped.kappa0, rel_tol=tol, abs_tol=1e-9
            )
    for s, m in enumerate(models):
        ctrl, ref = engine.controllers[s], m.gdc_state.controller
        if adaptive:
            assert ctrl.n_updates == ref.n_updates == n_updates
            for name in ("kappa0", "cost_ema"):
                assert math.isclose(
                    getattr(ctrl, name), getattr(ref, name), rel_tol=tol, abs_tol=1e-12
                )
            if ref.kappa_max is not None:
                assert math.isclose(ctrl.kappa_max, ref.kappa_max, rel_tol=tol)
        pairs = [
            (engine.actor_mu.weights[0][s], m.actor.mu.weight),
            (engine.critic.weights[-1][2 * s + 1], m.critic.q_networks[1][-1].weight),
            (engine.log_ent_coef[s], m.log_ent_coef[0]),
        ]
        for mine, theirs in pairs:
            worst["params"] = max(worst["params"], _rel(mine.detach(), theirs.detach()))
    assert max(worst.values()) <= tol, worst
    # the shaping did something: some positive reward was reduced
    assert bool((shaped.rewards < batch.rewards).any())
    if compile_risk:  # it compiled here (a machine without a compiler says why instead)
        assert compiled_fallbacks() is None


def test_unsupported_settings_are_refused_before_any_work():
    with pytest.raises(ValueError, match="risk_path='stacked' needs"):
        StackedAGDC(2, OBS, ACT, [8], gdc_config=CONFIG.replace(c=0.0), risk_path="stacked")
    with pytest.raises(ValueError, match="horizontal=True"):
        StackedAGDC(2, OBS, ACT, [8], gdc_config=CONFIG.replace(horizontal=True))
    engine = StackedAGDC(2, OBS, ACT, [8], gdc_config=CONFIG)
    data = _data(2, seed=0)
    take = lambda key: torch.as_tensor(data[key][:, :B])  # noqa: E731
    batch = StackedBatch(
        take("obs"),
        take("actions"),
        take("next_obs"),
        take("dones")[..., None],
        take("rewards")[..., None],
    )
    with pytest.raises(ValueError, match=r"costs must have shape \(2, 64\)"):
        engine.update_gdc(batch, torch.zeros(2, B, ACT), torch.zeros(2, B, ACT), torch.zeros(3, B))


def test_a_torch_that_cannot_compile_warns_once_and_shapes_as_uncompiled(monkeypatch):
    from gdc_wrappers.core import surrogate

    def no_compiler(*args, **kwargs):
        raise RuntimeError("no C++ compiler found\nmore lines")

    monkeypatch.setattr(surrogate, "_COMPILED", {})
    monkeypatch.setattr(torch, "compile", no_compiler)
    data = _data(2, seed=3)
    batch, noise, next_noise, costs = _engine_inputs(_models(2, [16], CONFIG, True, data), data, 0)
    shaped = {}
    for flag in (False, True):
        torch.manual_seed(0)
        engine = StackedAGDC(2, OBS, ACT, [16], gdc_config=CONFIG, compile_risk=flag)
        if flag:
            with pytest.warns(RuntimeWarning, match="no C\\+\\+ compiler found"):
                shaped[flag] = engine.shape(batch, next_noise, costs)
        else:
            shaped[flag] = engine.shape(batch, next_noise, costs)
    assert torch.equal(shaped[True].kappa, shaped[False].kappa)
    assert surrogate.compiled_fallbacks() == "RuntimeError: no C++ compiler found"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # once: the next update says nothing more
        engine.shape(batch, next_noise, costs)
