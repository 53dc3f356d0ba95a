"""The stacked SAC-Lagrangian update against S separate ``SACLagrangian.train`` calls.

As for plain SAC (``test_sac_exact.py``): each SB3 model trains on a fixed list of
minibatches (a feeder stands in for its replay buffer, costs included) with torch's global
generator seeded before each ``train(1)``; the engine gets the same batches and the noise
SB3 draws from that seed. Compared: every parameter of actor, critics, cost critics and
their targets, the temperature, the multiplier, and the cost estimate the multiplier
stepped on.
"""

from __future__ import annotations

import pytest
import torch
from stable_baselines3.common.logger import configure
from support import (
    ReplayFeeder,
    SpacesOnlyEnv,
    layer_pairs,
    sac_parameter_pairs,
    sb3_noise,
    sb3_noise_seed,
    stacked_minibatches,
)

from gdc_wrappers.baselines.sac_lagrangian import CostReplayBufferSamples, SACLagrangian
from gdc_wrappers.batched import (
    StackedLagrange,
    StackedSAC,
    StackedSACLagrangian,
    copy_from_sb3,
    copy_to_sb3,
)

OBS, ACT = SpacesOnlyEnv.observation_space.shape[0], SpacesOnlyEnv.action_space.shape[0]
B = 64
#: A budget the cost estimates cross: the multiplier moves both ways in 50 updates.
LIMIT, LENGTH = 1.0, 10


def _batches(n_seeds, n_updates, seed):
    return stacked_minibatches(n_seeds, n_updates, seed, B, OBS, ACT, costs=True)


def _noise(n_seeds, t):
    return sb3_noise(n_seeds, t, B, ACT)


def _models(n_seeds, arch, n_cost_critics=1, lagrange_lr=0.05):
    models = []
    for s in range(n_seeds):
        m = SACLagrangian(
            "MlpPolicy",
            SpacesOnlyEnv(),
            cost_limit=LIMIT,
            episode_length=LENGTH,
            lagrange_lr=lagrange_lr,
            n_cost_critics=n_cost_critics,
            seed=100 + s,
            learning_rate=1e-3,
            batch_size=B,
            ent_coef="auto_0.2",
            policy_kwargs={"net_arch": arch},
            device="cpu",
        )
        m.set_logger(configure(None, []))
        models.append(m)
    return models


def _engine(n_seeds, arch, n_cost_critics=1, lagrange_lr=0.05):
    return StackedSACLagrangian(
        n_seeds,
        OBS,
        ACT,
        arch,
        learning_rate=1e-3,
        ent_coef="auto_0.2",
        cost_limit=LIMIT,
        episode_length=LENGTH,
        lagrange_lr=lagrange_lr,
        n_cost_critics=n_cost_critics,
    )


def _run_sb3(models, batches):
    """Train each model on its slice of the batches; the cost estimate of each update."""
    estimates = []
    for s, m in enumerate(models):
        m.replay_buffer = ReplayFeeder(
            CostReplayBufferSamples(
                b.observations[s],
                b.actions[s],
                b.next_observations[s],
                b.dones[s],
                b.rewards[s],
                c[s][:, None],
            )
            for b, c in batches
        )
        seed_estimates = []
        for t in range(len(batches)):
            torch.manual_seed(sb3_noise_seed(s, t))
            m.train(gradient_steps=1, batch_size=B)
            seed_estimates.append(m.stats["cost_q"])
        estimates.append(seed_estimates)
    return torch.tensor(estimates).T  # (updates, S)


def _pairs(engine, models):
    """SAC's parameter pairs, the cost critics, their targets and the multiplier."""
    out = sac_parameter_pairs(engine, models)
    m_c = engine.n_cost_critics
    for s, m in enumerate(models):
        for j in range(m_c):
            for net, ref in (
                (engine.cost_critic, m.cost_critic),
                (engine.cost_critic_target, m.cost_critic_target),
            ):
                layers = [x for x in ref.q_networks[j].modules() if isinstance(x, torch.nn.Linear)]
                out += layer_pairs(net, m_c * s + j, layers, s)
        out.append((f"seed {s} multiplier", engine.lagrange.raw[s], m.lagrange.raw))
    return out


def _worst(engine, models):
    worst, where = 0.0, ""
    for name, mine, ref in _pairs(engine, models):
        err = float((mine.detach() - ref.detach()).abs().max())
        rel = err / max(float(ref.detach().abs().max()), 1e-12)
        assert torch.isfinite(mine).all(), name
        if rel > worst:
            worst, where = rel, name
    return worst, where


@pytest.mark.parametrize(("arch", "n_cost_critics"), [([64, 64], 1), ([8], 2)])
@pytest.mark.parametrize(("n_updates", "tol"), [(1, 1e-5), (50, 1e-4)])
def test_stacked_updates_match_sb3(arch, n_cost_critics, n_updates, tol):
    n_seeds = 3
    models = _models(n_seeds, arch, n_cost_critics)
    engine = _engine(n_seeds, arch, n_cost_critics)
    copy_from_sb3(engine, models)
    assert _worst(engine, models)[0] == 0.0  # the copy itself is exact
    assert engine.cost_budget == pytest.approx(models[0].cost_budget, rel=1e-12)
    batches = _batches(n_seeds, n_updates, seed=5)
    sb3_estimates = _run_sb3(models, batches)
    estimates = []
    for t, (b, c) in enumerate(batches):
        engine.update_lagrangian(b, *_noise(n_seeds, t), c)
        estimates.append(engine.cost_q.clone())
    worst, where = _worst(engine, models)
    assert worst <= tol, f"largest relative difference {worst:.3g} > {tol} at {where}"
    torch.testing.assert_close(torch.stack(estimates), sb3_estimates.float(), rtol=tol, atol=1e-6)
    multipliers = torch.tensor([m.lagrange.value for m in models])
    torch.testing.assert_close(engine.lagrange.value, multipliers, rtol=tol, atol=0.0)
    # the multipliers moved (an engine that never steps them would fail above)
    assert not torch.allclose(multipliers, torch.ones(n_seeds))


def test_a_seed_whose_costs_change_leaves_the_others_bit_unchanged():
    n_seeds, arch = 3, [16, 16]
    models = _models(n_seeds, arch)
    batches = _batches(n_seeds, 5, seed=6)
    runs = []
    for perturb in (False, True):
        engine = _engine(n_seeds, arch)
        copy_from_sb3(engine, models)
        for t, (b, c) in enumerate(batches):
            if perturb:
                c = c.clone()
                c[0] = 1.0 - c[0]
            engine.update_lagrangian(b, *_noise(n_seeds, t), c)
        state = {k: v.clone() for k, v in engine.state_dict().items()}
        state["lagrange"] = engine.lagrange.raw.clone()
        runs.append(state)
    changed = [k for k in runs[0] if not torch.equal(runs[0][k][0], runs[1][k][0])]
    assert "lagrange" in changed and any(k.startswith("cost_critic.") for k in changed)
    for key, value in runs[0].items():
        for s in range(1, n_seeds):
            member = slice(2 * s, 2 * s + 2) if value.shape[0] == 2 * n_seeds else s
            assert torch.equal(value[member], runs[1][key][member]), (key, s)


def test_a_non_finite_estimate_skips_that_seeds_multiplier_and_is_counted():
    lag = StackedLagrange(3, init=1.0, lr=0.1)
    lag.update(torch.tensor([2.0, 2.0, 2.0]), budget=1.0)
    before = lag.state_dict()
    lag.update(torch.tensor([2.0, float("nan"), 0.0]), budget=1.0, active=torch.tensor([1, 1, 0]))
    after = lag.state_dict()
    assert after["steps"] == [2, 1, 1]
    assert (
        after["raw"][1:] == before["raw"][1:]
        and after["exp_avg_sq"][1:] == before["exp_avg_sq"][1:]
    )
    assert after["raw"][0] > before["raw"][0]  # estimate above budget: the multiplier rises

    engine = _engine(2, [8])
    b, c = _batches(2, 1, seed=0)[0]
    c = c.clone()
    c[1, 0] = float("inf")  # seed 1's cost target, its cost critic and estimate turn non-finite
    engine.update_lagrangian(b, *_noise(2, 0), c)
    assert engine.numerical_fallbacks.tolist() == [0, 1]
    assert engine.lagrange.steps.tolist() == [1, 0]


def test_multiplier_matches_the_sb3_multiplier_over_many_steps_with_sign_changes():
    from gdc_wrappers.baselines.sac_lagrangian import LagrangeMultiplier

    g = torch.Generator().manual_seed(0)
    estimates = torch.randn(200, 4, generator=g) + torch.linspace(-1, 1, 200)[:, None]
    ref = [LagrangeMultiplier(init=0.5, lr=0.05) for _ in range(4)]
    lag = StackedLagrange(4, init=0.5, lr=0.05)
    for row in estimates:
        lag.update(row, budget=0.25)
        for s, r in enumerate(ref):
            r.update(float(row[s]), 0.25)
    torch.testing.assert_close(
        lag.raw, torch.stack([r.raw.detach() for r in ref]), rtol=1e-6, atol=1e-7
    )


def test_the_engine_refuses_plain_updates_and_bad_costs():
    engine = _engine(2, [8])
    b, c = _batches(2, 1, seed=0)[0]
    noise = _noise(2, 0)
    with pytest.raises(TypeError, match="update_lagrangian"):
        engine.update(b, *noise)
    with pytest.raises(ValueError, match=r"costs must have shape \(2, 64\)"):
        engine.update_lagrangian(b, *noise, c[:, :10])
    with pytest.raises(ValueError, match="n_cost_critics must be an int >= 1"):
        _engine(2, [8], n_cost_critics=0)


def test_copies_refuse_a_model_of_the_other_kind_and_round_trip_one_seed():
    lag_models = _models(2, [8])
    with pytest.raises(ValueError, match="cost critics must match"):
        copy_from_sb3(StackedSAC(2, OBS, ACT, [8], ent_coef="auto_0.2"), lag_models)
    engine = _engine(2, [8])
    b, c = _batches(2, 3, seed=1)[0]
    engine.update_lagrangian(b, *_noise(2, 0), c)
    target = _models(1, [8])[0]
    copy_to_sb3(engine, 1, target)
    worst = max(
        float((mine.detach() - ref.detach()).abs().max())
        for name, mine, ref in _pairs(engine, [target, target])
        if name.startswith("seed 1 ")
    )
    assert worst == 0.0
