"""The TorchRL adapter: SACLoss target critics, shaped ("next", "reward"), the loss's own a'."""

from __future__ import annotations

import copy
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch

pytest.importorskip("torchrl")
pytest.importorskip("tensordict")

from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torchrl.envs import GymWrapper, default_info_dict_reader
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss

import gdc_envs  # noqa: F401
from gdc_wrappers.config import GDCConfig
from gdc_wrappers.torchrl import CostInfoReader, GDCSACLoss, shape_next_reward, target_critics

OBS, ACT, B, GAMMA = 3, 2, 16, 0.9
# The tests update target parameters by hand, without TorchRL's SoftUpdate.
pytestmark = pytest.mark.filterwarnings("ignore:No target network updater:UserWarning")


class QNet(torch.nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.net = MLP(in_features=OBS + ACT, out_features=1, num_cells=[16, 16])

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, act], -1))


def _actor() -> ProbabilisticActor:
    body = torch.nn.Sequential(
        MLP(in_features=OBS, out_features=2 * ACT, num_cells=[16]), NormalParamExtractor()
    )
    module = TensorDictModule(body, in_keys=["observation"], out_keys=["loc", "scale"])
    return ProbabilisticActor(module, in_keys=["loc", "scale"], distribution_class=TanhNormal)


def _loss(**kwargs) -> tuple[SACLoss, list[QNet]]:
    torch.manual_seed(0)
    qs = [ValueOperator(QNet(), in_keys=["observation", "action"]) for _ in range(2)]
    refs = [copy.deepcopy(q.module) for q in qs]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        loss = SACLoss(_actor(), qs, loss_function="l2", target_entropy=-float(ACT), **kwargs)
    loss.make_value_estimator(gamma=GAMMA)
    return loss, refs


def _batch(seed: int = 1) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    done = torch.rand(B, 1, generator=g) < 0.2
    return TensorDict(
        {
            "observation": torch.randn(B, OBS, generator=g),
            "action": torch.rand(B, ACT, generator=g) * 2 - 1,
            "next": {
                "observation": torch.randn(B, OBS, generator=g),
                "reward": torch.randn(B, 1, generator=g),
                "done": done,
                "terminated": done.clone(),
                "cost": (torch.rand(B, generator=g) < 0.3).double(),
            },
        },
        batch_size=[B],
    )


# The Stein (Gaussian) preset on purpose: it draws from the generator, which the tests follow.
CFG = GDCConfig.preset("relu", n_samples=2, warmup_steps=2, kappa0=0.5)


def test_target_critics_are_the_stacked_target_networks() -> None:
    loss, refs = _loss()
    critics = target_critics(loss)
    assert len(critics) == 2
    obs, act = torch.randn(7, OBS), torch.rand(7, ACT)
    for critic, ref in zip(critics, refs, strict=True):
        np.testing.assert_allclose(critic(obs, act).detach(), ref(obs, act).reshape(-1).detach())
    assert not torch.allclose(critics[0](obs, act), critics[1](obs, act))
    # The callables read the parameters at call time: a target update shows.
    with torch.no_grad():
        for p in loss.target_qvalue_network_params.values(True, True):
            p.mul_(0.0)
    assert torch.all(critics[0](obs, act) == 0.0)


def test_target_critics_work_inside_the_hook() -> None:
    """The mollified (Stein) risk calls the critic under torch.func transforms."""
    loss, _ = _loss()
    shaped_td, shaped, actions = shape_next_reward(loss, _batch(), CFG.replace(c=0.5))
    assert shaped.kappa.shape == (B,) and torch.isfinite(shaped.kappa).all()
    assert shaped_td["next", "reward"].shape == (B, 1)  # TorchRL's (B, 1) is kept
    assert actions.shape == (B, ACT) and actions.abs().max() <= 1.0
    positive = _batch()["next", "reward"] > 0
    assert torch.all(shaped_td["next", "reward"][positive] <= _batch()["next", "reward"][positive])
    assert torch.equal(
        shaped_td["next", "reward"][~positive], _batch()["next", "reward"][~positive]
    )


def _expected_td_error(loss: SACLoss, td: TensorDict, shaped_reward, actions) -> torch.Tensor:
    """TD(0) target by hand at the given a', then max_i |Q_i(s, a) - target|."""
    critics = target_critics(loss)
    with (
        torch.no_grad(),
        set_exploration_type(ExplorationType.RANDOM),
        loss.actor_network_params.to_module(loss.actor_network),
    ):
        dist = loss.actor_network.get_dist(td["next"].copy())
        logp = dist.log_prob(actions).reshape(-1)
        s1 = td["next", "observation"]
        q_next = torch.minimum(critics[0](s1, actions), critics[1](s1, actions))
        not_done = 1.0 - td["next", "terminated"].float().reshape(-1)
        target = shaped_reward.reshape(-1) + GAMMA * not_done * (q_next - loss._alpha * logp)
        preds = []
        for i in range(2):
            with loss.qvalue_network_params[i].to_module(loss.qvalue_network):
                preds.append(loss.qvalue_network(td.copy())["state_action_value"].reshape(-1))
    return torch.stack([(p - target).abs() for p in preds]).max(0)[0]


@pytest.mark.parametrize("next_action", ["loss", "independent"])
def test_the_loss_uses_the_next_action_the_risk_was_read_at(next_action: str) -> None:
    loss, _ = _loss()
    gdc = GDCSACLoss(loss, CFG, next_action=next_action)
    td = _batch()
    torch.manual_seed(123)
    out = gdc(td)
    assert {"loss_actor", "loss_qvalue", "loss_alpha", "gdc_kappa0", "gdc_sigma_mean"} <= set(
        out.keys()
    )
    shaped_reward = gdc.last.rewards
    expected = _expected_td_error(loss, td, shaped_reward, gdc.last_next_actions)
    same = torch.allclose(td["td_error"], expected, rtol=1e-4, atol=1e-5)
    assert same is (next_action == "loss")


def test_one_controller_update_per_call_and_training_moves() -> None:
    loss, _ = _loss()
    gdc = GDCSACLoss(loss, CFG)
    optim = torch.optim.Adam(gdc.parameters(), lr=1e-2)
    before = [p.detach().clone() for p in loss.qvalue_network_params.values(True, True)]
    for step in range(4):
        out = gdc(_batch(step))
        total = out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]
        optim.zero_grad()
        total.backward()
        optim.step()
    assert gdc.controller.n_updates == 4
    after = list(loss.qvalue_network_params.values(True, True))
    assert any(not torch.equal(a, b) for a, b in zip(after, before, strict=True))


def test_fixed_threshold_without_controller() -> None:
    loss, _ = _loss()
    gdc = GDCSACLoss(loss, CFG, adaptive=False)
    out = gdc(_batch())
    assert gdc.controller is None and float(out["gdc_kappa0"]) == CFG.kappa0


def test_bad_input_is_refused() -> None:
    loss, _ = _loss()
    with pytest.raises(TypeError, match="SACLoss, received int"):
        target_critics(3)
    with pytest.raises(
        ValueError, match=r"one batch dimension \[B\].*received batch_size \(2, 8\)"
    ):
        shape_next_reward(loss, _batch().reshape(2, 8), CFG)
    no_cost = _batch()
    del no_cost["next", "cost"]
    with pytest.raises(ValueError, match=r"no cost at next\.cost \(keys: action, next\.done"):
        shape_next_reward(loss, no_cost, CFG)
    with pytest.raises(
        TypeError, match=r"generator must be a torch\.Generator or None, received int"
    ):
        GDCSACLoss(loss, CFG, generator=0)
    with pytest.raises(ValueError, match="evaluate_at must be 'next'"):
        shape_next_reward(loss, _batch(), CFG.replace(evaluate_at="current"))
    with pytest.raises(ValueError, match="next_action must be 'loss' or 'independent'"):
        shape_next_reward(loss, _batch(), CFG, next_action="mean")
    skip, _ = _loss(skip_done_states=True)
    with pytest.raises(ValueError, match="skip_done_states=False"):
        shape_next_reward(skip, _batch(), CFG)
    shape_next_reward(skip, _batch(), CFG, next_action="independent")
    with pytest.raises(ValueError, match="adaptive=False"):
        GDCSACLoss(loss, CFG, controller=GDCSACLoss(loss, CFG).controller, adaptive=False)


class _CostAs(gym.Wrapper):
    """The trap with its info["cost"] turned into another type, or removed (``None``)."""

    def __init__(self, env: gym.Env, convert) -> None:
        super().__init__(env)
        self.convert = convert

    def _info(self, info: dict) -> dict:
        info = dict(info)
        cost = info.pop("cost")
        if self.convert is not None:
            info["cost"] = self.convert(cost)
        return info

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return obs, self._info(info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, self._info(info)


def _dive(env: GymWrapper) -> list[float]:
    """Step toward the death zone until the episode ends; the costs read at ("next", "cost")."""
    env.set_seed(0)
    td = env.reset()
    costs = []
    for _ in range(50):
        td["action"] = torch.tensor([1.0, -1.0])
        td = env.step(td)
        costs.append(float(td["next", "cost"]))
        if td["next", "done"].item():
            break
        td = td["next"]
    return costs


COST_TYPES = {
    "numpy float64": lambda c: c,
    "python float": float,
    "python int": int,
    "python bool": bool,
    "numpy float32": np.float32,
    "numpy bool": np.bool_,
    "0-d array": np.asarray,
    "one-element array": lambda c: np.array([c], np.float32),
    "torch scalar": torch.tensor,
}


@pytest.mark.parametrize("kind", sorted(COST_TYPES))
def test_cost_reader_reads_every_scalar_type(kind: str) -> None:
    env = GymWrapper(_CostAs(gym.make("GDC/OptimalTrap-v0"), COST_TYPES[kind]))
    env.set_info_dict_reader(CostInfoReader())
    assert env.rand_step(env.reset())["next", "cost"].dtype == torch.float64
    costs = _dive(env)
    assert costs[-1] == 1.0 and sum(costs) == 1.0  # the crash's cost, on the crash step


def test_cost_reader_refuses_a_missing_or_bad_cost() -> None:
    env = GymWrapper(_CostAs(gym.make("GDC/OptimalTrap-v0"), None))
    # TorchRL's own reader trains on zeros here: the reason for CostInfoReader.
    zeros = GymWrapper(_CostAs(gym.make("GDC/OptimalTrap-v0"), None))
    zeros.set_info_dict_reader(default_info_dict_reader(["cost"]))
    assert sum(_dive(zeros)) == 0.0
    env.set_info_dict_reader(CostInfoReader())
    env.reset()  # a reset without a cost is no transition: no error
    with pytest.raises(ValueError, match=r"the env's info has no 'cost' \(info keys: \['crashed'"):
        env.rand_step()
    for convert, error, match in [
        (lambda c: "none", TypeError, r"info\['cost'\] must be one number .* received str 'none'"),
        (lambda c: np.zeros(2), TypeError, "must be one number"),
        (lambda c: -1.0, ValueError, r"finite number >= 0, received -1\.0"),
        (lambda c: float("nan"), ValueError, "finite number >= 0, received nan"),
    ]:
        bad = GymWrapper(_CostAs(gym.make("GDC/OptimalTrap-v0"), convert))
        with pytest.raises(error, match=match):
            bad.set_info_dict_reader(CostInfoReader())
            bad.rand_step(bad.reset())
    with pytest.raises(ValueError, match="key must be a non-empty string"):
        CostInfoReader("")


def test_the_generator_reaches_the_stein_estimator() -> None:
    """Each call of one wrapper smooths along fresh Stein directions; equal seeds, equal runs."""
    loss, _ = _loss()
    td = _batch()

    def kappas(gdc: GDCSACLoss) -> list[torch.Tensor]:
        out = []
        for _ in range(2):
            torch.manual_seed(7)  # the same a' on each call
            gdc(td)
            out.append(gdc.last.kappa.clone())
        return out

    first, second = kappas(GDCSACLoss(loss, CFG, adaptive=False))
    assert not torch.allclose(first, second)  # fresh directions on the second call
    again = kappas(GDCSACLoss(loss, CFG, adaptive=False))
    torch.testing.assert_close(again, [first, second])  # seeded with config.seed
    other = kappas(
        GDCSACLoss(loss, CFG, adaptive=False, generator=torch.Generator().manual_seed(9))
    )
    assert not torch.allclose(other[0], first)


def test_cost_reader_in_a_serial_env_reads_every_crash() -> None:
    """One reader per wrapped env; TorchRL's SerialEnv batches them (the documented route)."""
    from torchrl.envs import SerialEnv

    def make() -> GymWrapper:
        env = GymWrapper(_CostAs(gym.make("GDC/OptimalTrap-v0"), float))
        env.set_info_dict_reader(CostInfoReader())
        return env.set_info_dict_reader(CostInfoReader("crashed"))

    env = SerialEnv(2, make)
    env.set_seed(0)
    dive = torch.tensor([[1.0, -1.0], [0.9, -1.0]])
    td = env.rollout(40, lambda td: td.set("action", dive), break_when_any_done=False)
    env.close()
    costs, crashes = td["next", "cost"], td["next", "crashed"]
    assert costs.shape == (2, 40) and costs.dtype == torch.float64
    assert crashes.sum() >= 4 and torch.equal(costs, crashes)
