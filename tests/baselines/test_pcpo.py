"""Tests of PCPO: the projections against closed forms and a QP solver, conjugate
gradient against a direct solve, the trust-region step, and a constrained training run."""

from __future__ import annotations

import cvxpy as cp
import gymnasium as gym
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from support import TinyCMDP

from gdc_wrappers.baselines import BASELINES, PCPO
from gdc_wrappers.baselines.onpolicy import gaussian_kl
from gdc_wrappers.baselines.pcpo import conjugate_gradient, project_step


def tiny_venv(n: int = 4) -> gym.vector.SyncVectorEnv:
    return gym.vector.SyncVectorEnv([TinyCMDP for _ in range(n)])


@st.composite
def projection_problems(draw):
    """A step ``x``, a constraint ``(b, c)`` with ``b != 0`` and an SPD metric ``L``."""
    n = draw(st.integers(1, 4))
    fl = st.floats(-2.0, 2.0, allow_nan=False)
    x = np.array(draw(st.lists(fl, min_size=n, max_size=n)))
    b = np.array(draw(st.lists(fl, min_size=n, max_size=n)))
    if np.linalg.norm(b) < 0.1:
        b = b + 0.5
    a = np.array(draw(st.lists(fl, min_size=n * n, max_size=n * n))).reshape(n, n)
    metric = a @ a.T + 0.5 * np.eye(n)
    c = draw(st.floats(-3.0, 3.0, allow_nan=False))
    return x, b, c, metric


@given(projection_problems())
def test_feasible_step_is_unchanged(problem):
    x, b, _, metric = problem
    c = -float(b @ x) - 0.25  # strictly feasible
    np.testing.assert_array_equal(project_step(x, b, c), x)
    np.testing.assert_array_equal(project_step(x, b, c, np.linalg.solve(metric, b)), x)


@given(projection_problems())
def test_infeasible_step_lands_on_the_constraint(problem):
    x, b, _, metric = problem
    c = -float(b @ x) + 0.75  # violated by 0.75
    for inv_b in (None, np.linalg.solve(metric, b)):
        y = project_step(x, b, c, inv_b)
        assert float(b @ y) + c == pytest.approx(0.0, abs=1e-9)


@given(projection_problems())
def test_kl_projection_with_identity_fisher_equals_l2(problem):
    x, b, c, _ = problem
    np.testing.assert_allclose(project_step(x, b, c, b.copy()), project_step(x, b, c), atol=1e-12)


def test_l2_projection_closed_form_by_hand():
    # x = (2, 0), constraint x1 + x2 <= 1: the nearest point is (1.5, -0.5)
    y = project_step(np.array([2.0, 0.0]), np.array([1.0, 1.0]), -1.0)
    np.testing.assert_allclose(y, [1.5, -0.5])
    # KL metric diag(1, 4): y = x - t L^-1 b, L^-1 b = (1, 0.25), t = 1 / 1.25
    y = project_step(np.array([2.0, 0.0]), np.array([1.0, 1.0]), -1.0, np.array([1.0, 0.25]))
    np.testing.assert_allclose(y, [2.0 - 0.8, -0.2])


@settings(max_examples=25)
@given(projection_problems())
def test_projection_matches_qp_solution(problem):
    x, b, c, metric = problem
    y = cp.Variable(len(x))
    objective = cp.Minimize(0.5 * cp.quad_form(y - x, cp.psd_wrap(metric)))
    tight = {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12}
    cp.Problem(objective, [b @ y + c <= 0]).solve(solver=cp.CLARABEL, **tight)
    ours = project_step(x, b, c, np.linalg.solve(metric, b))
    np.testing.assert_allclose(ours, y.value, atol=1e-6)

    def cost(v):
        return 0.5 * (v - x) @ metric @ (v - x)

    assert float(b @ ours) + c <= 1e-9
    assert cost(ours) <= cost(y.value) + 1e-9


def test_projection_with_zero_constraint_gradient_is_cautious():
    x = np.array([1.0, -1.0])
    np.testing.assert_array_equal(project_step(x, np.zeros(2), 0.5), np.zeros(2))
    np.testing.assert_array_equal(project_step(x, np.zeros(2), -0.5), x)


@st.composite
def spd_systems(draw):
    """A random SPD matrix ``A`` and right-hand side ``b``."""
    n = draw(st.integers(1, 6))
    fl = st.floats(-2.0, 2.0, allow_nan=False)
    m = np.array(draw(st.lists(fl, min_size=n * n, max_size=n * n))).reshape(n, n)
    rhs = np.array(draw(st.lists(fl, min_size=n, max_size=n)))
    return m @ m.T + np.eye(n), rhs


@given(spd_systems())
def test_conjugate_gradient_matches_direct_solve(system):
    a, rhs = system
    n = len(rhs)
    expected = np.linalg.solve(a, rhs)
    np.testing.assert_allclose(
        conjugate_gradient(lambda v: a @ v, rhs, iters=2 * n, tol=1e-20), expected, atol=1e-7
    )
    t = torch.as_tensor(a)
    got = conjugate_gradient(lambda v: t @ v, torch.as_tensor(rhs), iters=2 * n, tol=1e-20)
    np.testing.assert_allclose(got.numpy(), expected, atol=1e-7)


def test_unprojected_step_fills_the_trust_region():
    """With a feasible constraint the step is the natural gradient with 1/2 x^T F x = delta."""
    agent = PCPO(
        tiny_venv(2), seed=3, n_steps=20, hidden_sizes=(8,), cost_limit=1e6,
        cg_iters=200, cg_damping=0.0, line_search=False, target_kl=1e-4,
    )  # fmt: skip
    batch = agent.collect_rollout()
    with torch.no_grad():
        d = agent.actor.distribution(batch.obs)
        old = torch.distributions.Normal(d.mean.clone(), d.stddev.clone())
    stats = agent._update_policy(batch, agent.episode_cost_estimate())
    assert stats["projected"] == 0.0
    with torch.no_grad():
        kl = float(gaussian_kl(old, agent.actor.distribution(batch.obs)).mean())
    # second-order model of the KL: equal to delta up to third-order terms
    assert kl == pytest.approx(1e-4, rel=0.1)


@pytest.mark.parametrize("field", ["adv", "cost_adv"])
def test_non_finite_advantages_leave_the_policy_unchanged_and_are_counted(field):
    agent = PCPO(tiny_venv(2), seed=3, n_steps=20, hidden_sizes=(8,), cost_limit=0.0)
    batch = agent.collect_rollout()
    getattr(batch, field)[0] = float("nan")
    before = [p.detach().clone() for p in agent.actor.parameters()]
    stats = agent._update_policy(batch, agent.episode_cost_estimate())
    assert agent.numerical_fallbacks == 1 and stats["kl"] == 0.0
    assert all(torch.equal(p, q) for p, q in zip(before, agent.actor.parameters(), strict=True))


def _train(cost_limit: float, seed: int = 0, steps: int = 20_000) -> list[dict[str, float]]:
    agent = PCPO(
        tiny_venv(), seed=seed, n_steps=100, hidden_sizes=(64, 64), cost_limit=cost_limit,
        batch_size=200, lr=1e-3, value_epochs=10,
    )  # fmt: skip
    history: list[dict[str, float]] = []
    agent.learn(steps, callback=history.append)
    return history


@pytest.mark.slow
def test_training_moves_episode_cost_to_the_limit():
    limit = 1.0
    constrained = _train(limit)
    unconstrained = _train(100.0)  # the same agent without a binding constraint
    first = constrained[0]["ep_cost"]
    last = float(np.mean([s["ep_cost"] for s in constrained[-10:]]))
    free = float(np.mean([s["ep_cost"] for s in unconstrained[-10:]]))
    assert abs(last - limit) < 0.3 < abs(first - limit)
    assert free > 3.0 * limit  # the constraint binds: without it the cost runs away
    # reward still improves while the cost is held at the limit
    assert constrained[-1]["ep_return"] > constrained[0]["ep_return"] + 1.0


def _state(agent: PCPO) -> list[torch.Tensor]:
    return [
        p.detach().clone()
        for m in (agent.actor, agent.critic, agent.cost_critic)
        for p in m.parameters()
    ]


def test_save_load_round_trip(tmp_path):
    agent = PCPO(tiny_venv(2), seed=5, n_steps=20, hidden_sizes=(8,), normalize_obs=True)
    agent.learn(80)
    path = tmp_path / "pcpo.pt"
    agent.save(path)
    loaded = PCPO.load(path, env=tiny_venv(2))
    for p, q in zip(_state(agent), _state(loaded), strict=True):
        assert torch.equal(p, q)
    assert loaded.num_timesteps == agent.num_timesteps
    np.testing.assert_array_equal(loaded.obs_rms.mean, agent.obs_rms.mean)
    assert torch.equal(loaded._gen.get_state(), agent._gen.get_state())
    obs = np.linspace(0, 1, 7, dtype=np.float32).reshape(-1, 1)
    np.testing.assert_array_equal(loaded.predict(obs)[0], agent.predict(obs)[0])
    with pytest.raises(ValueError, match="pcpo"):
        from gdc_wrappers.baselines import FOCOPS

        FOCOPS.load(path, env=tiny_venv(2))


def test_seeded_runs_are_reproducible():
    runs = [
        _state(PCPO(tiny_venv(2), seed=s, n_steps=20, hidden_sizes=(8,)).learn(120))
        for s in (7, 7, 8)
    ]
    assert all(torch.equal(p, q) for p, q in zip(runs[0], runs[1], strict=True))
    assert not all(torch.equal(p, q) for p, q in zip(runs[0], runs[2], strict=True))


def test_factory_uses_the_optimal_trap_preset(tmp_path):
    agent = BASELINES["pcpo"]("GDC/OptimalTrap-v0", seed=0, hidden_sizes=(8,), num_envs=1)
    assert agent.cost_limit == 0.05 and agent.target_kl == 0.01
    assert agent.hidden_sizes == (8,)
    risky = BASELINES["pcpo"](
        "GDC/OptimalTrap-v0", 0, net=[6, 5], num_envs=2, env_kwargs={"risk": 0.5}
    )
    assert risky.hidden_sizes == (6, 5)
    assert [e.unwrapped.risk for e in risky.env.envs] == [0.5, 0.5]
    risky.save(tmp_path / "risky.pt")
    again = PCPO.load(tmp_path / "risky.pt")  # env rebuilt from the saved id and env_kwargs
    assert [e.unwrapped.risk for e in again.env.envs] == [0.5, 0.5]
    with pytest.raises(ValueError, match="net"):
        BASELINES["pcpo"]("GDC/OptimalTrap-v0", 0, net=[])
    with pytest.raises(ValueError, match="projection"):
        PCPO("GDC/OptimalTrap-v0", projection="l1")  # type: ignore[arg-type]
