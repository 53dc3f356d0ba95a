"""The stacked SAC update against S separate SB3 ``SAC.train`` calls, element by element.

Each SB3 model trains on a fixed list of minibatches (its replay buffer replaced by a
feeder that hands out those batches) with torch's global generator seeded before each
``train(1)``; the engine gets the same batches and the noise SB3 draws from that seed
(two ``(B, d)`` standard normal draws: ``a ~ pi(s)``, then ``a' ~ pi(s')``).
"""

from __future__ import annotations

import pytest
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from support import (
    ReplayFeeder,
    SpacesOnlyEnv,
    sac_parameter_pairs,
    sb3_noise,
    sb3_noise_seed,
    stacked_minibatches,
)

from gdc_wrappers.batched import StackedSAC, copy_from_sb3

OBS, ACT = SpacesOnlyEnv.observation_space.shape[0], SpacesOnlyEnv.action_space.shape[0]
B = 64


def _batches(n_seeds, n_updates, seed):
    return stacked_minibatches(n_seeds, n_updates, seed, B, OBS, ACT)


def _noise(n_seeds, t):
    return sb3_noise(n_seeds, t, B, ACT)


def _models(n_seeds, arch):
    models = []
    for s in range(n_seeds):
        m = SAC(
            "MlpPolicy",
            SpacesOnlyEnv(),
            seed=100 + s,
            learning_rate=1e-3,
            batch_size=B,
            policy_kwargs={"net_arch": arch},
            device="cpu",
        )
        m.set_logger(configure(None, []))
        models.append(m)
    return models


def _run_sb3(models, batches):
    for s, m in enumerate(models):
        m.replay_buffer = ReplayFeeder(
            ReplayBufferSamples(
                b.observations[s], b.actions[s], b.next_observations[s], b.dones[s], b.rewards[s]
            )
            for b in batches
        )
        for t in range(len(batches)):
            torch.manual_seed(sb3_noise_seed(s, t))
            m.train(gradient_steps=1, batch_size=B)


def _worst(engine, models):
    worst = 0.0
    for name, mine, ref in sac_parameter_pairs(engine, models):
        err = float((mine.detach() - ref.detach()).abs().max())
        scale = float(ref.detach().abs().max())
        worst = max(worst, err / max(scale, 1e-12))
        assert torch.isfinite(mine).all(), name
    return worst


@pytest.mark.parametrize("arch", [[64, 64], [8]])
@pytest.mark.parametrize("n_updates, tol", [(1, 1e-5), (50, 1e-4)])
def test_stacked_updates_match_sb3(arch, n_updates, tol):
    n_seeds = 3
    models = _models(n_seeds, arch)
    engine = StackedSAC(n_seeds, OBS, ACT, arch, learning_rate=1e-3)
    copy_from_sb3(engine, models)
    assert _worst(engine, models) == 0.0  # the copy itself is exact
    batches = _batches(n_seeds, n_updates, seed=3)
    _run_sb3(models, batches)
    for t, b in enumerate(batches):
        engine.update(b, *_noise(n_seeds, t))
    worst = _worst(engine, models)
    assert worst <= tol, f"largest relative difference {worst:.3g} > {tol}"
    # the update moved the weights: an engine that does nothing would fail above
    assert all(m.log_ent_coef.item() != 0.0 for m in models)


def test_seeds_do_not_leak_into_each_other():
    n_seeds, arch = 3, [16, 16]
    models = _models(n_seeds, arch)
    batches = _batches(n_seeds, 5, seed=4)
    runs = []
    for perturb in (False, True):
        engine = StackedSAC(n_seeds, OBS, ACT, arch)
        copy_from_sb3(engine, models)
        for t, b in enumerate(batches):
            if perturb:
                r = b.rewards.clone()
                r[0] += 10.0
                b = b.replace_rewards(r)
            engine.update(b, *_noise(n_seeds, t))
        runs.append(engine.state_dict())
    changed = {k for k in runs[0] if not torch.equal(runs[0][k][0], runs[1][k][0])}
    assert changed, "perturbing seed 0's rewards must change seed 0"
    for key, value in runs[0].items():
        for s in range(1, n_seeds):
            member = slice(2 * s, 2 * s + 2) if value.shape[0] == 2 * n_seeds else s
            assert torch.equal(value[member], runs[1][key][member]), (key, s)


def test_bad_shapes_are_refused_with_the_expected_shape():
    engine = StackedSAC(2, OBS, ACT, [8])
    b = _batches(3, 1, seed=0)[0]
    with pytest.raises(ValueError, match=r"batch.observations must have shape \(2, 64, 3\)"):
        engine.update(b, *_noise(3, 0))
    with pytest.raises(ValueError, match="n_seeds must be an integer >= 1"):
        StackedSAC(0, OBS, ACT)
