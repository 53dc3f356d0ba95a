"""Tests of FOCOPS: the non-parametric target, the multiplier update, the loss,
and a constrained training run."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from support import TinyCMDP

from gdc_wrappers.baselines import BASELINES, FOCOPS
from gdc_wrappers.baselines.focops import focops_loss, focops_target_weights, update_nu


def tiny_venv(n: int = 4) -> gym.vector.SyncVectorEnv:
    return gym.vector.SyncVectorEnv([TinyCMDP for _ in range(n)])


def test_target_weights_by_hand():
    # pi_k = (0.2, 0.3, 0.5), A = (1, 0, -1), A_c = (0, 1, 0), nu = 0.5, lambda = 2:
    # unnormalised 0.2 e^0.5, 0.3 e^-0.25, 0.5 e^-0.5
    raw = [0.2 * math.exp(0.5), 0.3 * math.exp(-0.25), 0.5 * math.exp(-0.5)]
    expected = [r / sum(raw) for r in raw]
    got = focops_target_weights(
        np.log([0.2, 0.3, 0.5]), [1.0, 0.0, -1.0], [0.0, 1.0, 0.0], 0.5, 2.0
    )
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    # nu = 0 and equal advantages leave pi_k unchanged
    np.testing.assert_allclose(
        focops_target_weights(np.log([0.2, 0.8]), [3.0, 3.0], [1.0, -1.0], 0.0, 1.5), [0.2, 0.8]
    )
    # huge advantages do not overflow
    w = focops_target_weights(np.log([0.5, 0.5]), [1e4, 0.0], [0.0, 0.0], 0.0, 1.0)
    np.testing.assert_allclose(w, [1.0, 0.0])


@st.composite
def target_problems(draw):
    """Behaviour probabilities, advantages and multipliers on a small action set."""
    n = draw(st.integers(2, 5))
    probs = np.array(draw(st.lists(st.floats(0.05, 1.0), min_size=n, max_size=n)))
    fl = st.floats(-3.0, 3.0, allow_nan=False)
    adv = np.array(draw(st.lists(fl, min_size=n, max_size=n)))
    cadv = np.array(draw(st.lists(fl, min_size=n, max_size=n)))
    other = np.array(draw(st.lists(st.floats(0.01, 1.0), min_size=n, max_size=n)))
    return (
        probs / probs.sum(),
        adv,
        cadv,
        draw(st.floats(0.0, 3.0)),
        draw(st.floats(0.2, 3.0)),
        other / other.sum(),
    )


@given(target_problems())
def test_target_maximises_the_regularised_objective(problem):
    """pi* maximises E_pi[A - nu A_c] - lambda KL(pi || pi_k) over the simplex (FOCOPS Thm 1)."""
    pk, adv, cadv, nu, lam, other = problem

    def objective(p):
        return float(p @ (adv - nu * cadv) - lam * np.sum(p * np.log(p / pk)))

    w = focops_target_weights(np.log(pk), adv, cadv, nu, lam)
    assert w.sum() == pytest.approx(1.0)
    assert objective(w) >= objective(other) - 1e-9
    # every mixture with another point is worse too (no better point in between)
    assert objective(w) >= objective(0.5 * (w + other)) - 1e-12


def test_target_weights_reject_bad_input():
    with pytest.raises(ValueError, match="lam"):
        focops_target_weights([0.0], [0.0], [0.0], 0.0, 0.0)
    with pytest.raises(ValueError, match="nu"):
        focops_target_weights([0.0], [0.0], [0.0], -1.0, 1.0)
    with pytest.raises(ValueError, match="1-D"):
        focops_target_weights([0.0, 0.0], [0.0], [0.0], 0.0, 1.0)


def test_nu_update_by_hand():
    assert update_nu(1.0, ep_cost=30.0, cost_limit=25.0, lr=0.01, nu_max=2.0) == pytest.approx(1.05)
    assert update_nu(1.0, ep_cost=20.0, cost_limit=25.0, lr=0.01, nu_max=2.0) == pytest.approx(0.95)
    assert update_nu(0.01, ep_cost=0.0, cost_limit=25.0, lr=0.01, nu_max=2.0) == 0.0
    assert update_nu(1.99, ep_cost=100.0, cost_limit=25.0, lr=0.01, nu_max=2.0) == 2.0
    assert update_nu(0.3, ep_cost=float("nan"), cost_limit=25.0, lr=0.01, nu_max=2.0) == 2.0


def test_nu_rises_while_cost_exceeds_the_limit_and_falls_after():
    nu, trace = 1.0, []
    for cost in [30.0] * 10 + [20.0] * 10:
        nu = update_nu(nu, cost, 25.0, 0.01, 2.0)
        trace.append(nu)
    rising, falling = np.diff(trace[:10]), np.diff(trace[10:])
    assert np.all(rising > 0) and np.all(falling < 0)
    assert trace[9] == pytest.approx(1.5) and trace[-1] == pytest.approx(1.0)


def test_focops_loss_by_hand_and_indicator_blocks_gradient():
    logp = torch.tensor([0.0, math.log(2.0), 0.0], requires_grad=True)
    logp_old = torch.zeros(3)
    kl = torch.tensor([0.1, 0.2, 0.9])
    adv, cadv = torch.tensor([1.0, 2.0, 3.0]), torch.tensor([1.0, 0.0, 0.0])
    loss = focops_loss(logp, logp_old, kl, adv, cadv, nu=0.5, lam=2.0, delta=0.5)
    # sample 1: 0.1 - 1 * (1 - 0.5) / 2 = -0.15; sample 2: 0.2 - 2 * 2 / 2 = -1.8; sample 3 masked
    assert float(loss.detach()) == pytest.approx((-0.15 - 1.8) / 3)
    loss.backward()
    assert logp.grad is not None and float(logp.grad[2]) == 0.0
    assert float(logp.grad[1]) == pytest.approx(-(2.0 * 2.0 / 2.0) / 3)


def _train(nu_max: float, steps: int = 20_000) -> list[dict[str, float]]:
    agent = FOCOPS(
        tiny_venv(), seed=0, n_steps=100, hidden_sizes=(64, 64), cost_limit=1.0, batch_size=200,
        lr=1e-3, value_epochs=10, nu_lr=0.05, nu_max=nu_max, nu_init=min(1.0, nu_max),
    )  # fmt: skip
    history: list[dict[str, float]] = []
    agent.learn(steps, callback=history.append)
    return history


@pytest.mark.slow
def test_training_moves_episode_cost_to_the_limit():
    limit = 1.0
    constrained = _train(nu_max=5.0)
    unconstrained = _train(nu_max=0.0)  # nu pinned at 0: plain first-order trust-region step
    first = constrained[0]["ep_cost"]
    last = float(np.mean([s["ep_cost"] for s in constrained[-10:]]))
    free = float(np.mean([s["ep_cost"] for s in unconstrained[-10:]]))
    assert abs(last - limit) < 0.4 < abs(first - limit)
    assert free > 3.0 * limit
    assert max(s["nu"] for s in constrained) > 1.0  # nu rose while the cost was too high


def _state(agent: FOCOPS) -> list[torch.Tensor]:
    return [
        p.detach().clone()
        for m in (agent.actor, agent.critic, agent.cost_critic)
        for p in m.parameters()
    ]


def test_save_load_round_trip(tmp_path):
    agent = FOCOPS(tiny_venv(2), seed=5, n_steps=20, hidden_sizes=(8,), nu_lr=0.3, policy_epochs=2)
    agent.learn(80)
    assert agent.nu != 1.0
    path = tmp_path / "focops.pt"
    agent.save(path)
    loaded = FOCOPS.load(path, env=tiny_venv(2))
    assert loaded.nu == agent.nu
    for p, q in zip(_state(agent), _state(loaded), strict=True):
        assert torch.equal(p, q)
    a_opt, b_opt = agent.actor_optimizer.state_dict(), loaded.actor_optimizer.state_dict()
    for key in a_opt["state"]:
        assert torch.equal(a_opt["state"][key]["exp_avg"], b_opt["state"][key]["exp_avg"])
    obs = np.linspace(0, 1, 5, dtype=np.float32).reshape(-1, 1)
    np.testing.assert_array_equal(loaded.predict(obs)[0], agent.predict(obs)[0])


def test_seeded_runs_are_reproducible():
    def run(seed):
        agent = FOCOPS(tiny_venv(2), seed=seed, n_steps=20, hidden_sizes=(8,), policy_epochs=2)
        agent.learn(120)
        return _state(agent), agent.nu

    (a, nu_a), (b, nu_b), (c, _) = run(7), run(7), run(8)
    assert nu_a == nu_b
    assert all(torch.equal(p, q) for p, q in zip(a, b, strict=True))
    assert not all(torch.equal(p, q) for p, q in zip(a, c, strict=True))


def test_factory_and_validation():
    agent = BASELINES["focops"]("GDC/OptimalTrap-v0", seed=0, hidden_sizes=(8,), num_envs=1)
    assert agent.cost_limit == 0.05 and agent.temperature == 1.5 and agent.nu == 1.0
    table9 = BASELINES["focops"]("GDC/OptimalTrap-v0", seed=0, preset="table9", hidden_sizes=(8,))
    assert table9.cost_limit == 25.0
    with pytest.raises(ValueError, match="temperature"):
        FOCOPS("GDC/OptimalTrap-v0", temperature=0.0)
    with pytest.raises(ValueError, match="nu_init"):
        FOCOPS("GDC/OptimalTrap-v0", nu_init=3.0, nu_max=2.0)
