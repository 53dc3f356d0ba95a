"""docs/clients.md's preset table: which preset each kind of critic takes, and what it does."""

from __future__ import annotations

import pytest
import torch

from gdc_wrappers.config import GDCConfig
from gdc_wrappers.core.risk import geometric_risk
from gdc_wrappers.core.surrogate import UnsupportedCritic

pytest.importorskip("torchrl")
from torchrl.modules import MLP

OBS, ACT, B = 3, 2, 6


def _critic(**mlp_kwargs):
    torch.manual_seed(0)
    net = MLP(in_features=OBS + ACT, out_features=1, num_cells=[16, 16], **mlp_kwargs)
    return net, lambda s, a: net(torch.cat([s, a], -1))


def _risk(critic, preset: str, seed: int = 0):
    g = torch.Generator().manual_seed(1)
    obs, act = torch.randn(B, OBS, generator=g), torch.rand(B, ACT, generator=g) * 2 - 1
    return geometric_risk(
        critic, obs, act, GDCConfig.preset(preset), generator=torch.Generator().manual_seed(seed)
    )


def test_torchrl_mlp_defaults_to_tanh_and_takes_table10() -> None:
    net, critic = _critic()
    assert any(isinstance(m, torch.nn.Tanh) for m in net.modules())
    with pytest.raises(UnsupportedCritic, match="needs a critic with ReLU units"):
        _risk(critic, "softplus")
    est = _risk(critic, "table10")
    assert est.mollifier == "none" and torch.equal(est.kappa, _risk(critic, "table10", 5).kappa)


@pytest.mark.parametrize("activation", [torch.nn.ReLU, torch.nn.LeakyReLU])
def test_relu_mlp_takes_softplus_which_draws_nothing(activation) -> None:
    _, critic = _critic(activation_class=activation)
    est = _risk(critic, "softplus")
    assert est.mollifier == "softplus" and (est.kappa > 0).all()
    assert torch.equal(est.kappa, _risk(critic, "softplus", seed=5).kappa)  # no draws


def test_other_critics_take_relu_which_draws_from_the_generator() -> None:
    _, critic = _critic(activation_class=torch.nn.Hardtanh)
    with pytest.raises(UnsupportedCritic, match="hardtanh"):
        _risk(critic, "softplus")
    est = _risk(critic, "relu")
    assert est.mollifier == "gaussian"
    assert not torch.equal(est.kappa, _risk(critic, "relu", seed=5).kappa)  # generator draws
