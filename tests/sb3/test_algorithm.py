"""AGDCSAC: the A-GDC buffer is attached by the algorithm itself, also after load."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.buffers import ReplayBuffer

import gdc_envs  # noqa: F401
from gdc_wrappers.config import GDCConfig
from gdc_wrappers.sb3 import AGDCSAC, GDCReplayBuffer

ENV_ID = "GDC/OptimalTrap-v0"
CFG = GDCConfig(c=0.0, warmup_steps=5)
DATA = Path(__file__).resolve().parent / "data"


def _model(**kw):
    return AGDCSAC(
        "MlpPolicy",
        gym.make(ENV_ID),
        gdc_config=CFG,
        seed=0,
        learning_starts=40,
        buffer_size=500,
        policy_kwargs={"net_arch": [16, 16]},
        **kw,
    )


def test_trains_with_gdc_without_any_callback():
    model = _model()
    assert model.replay_buffer.attached
    model.learn(80)
    assert model.gdc_state.controller.n_updates == model._n_updates > 0


def test_load_gives_an_attached_buffer_and_the_saved_controller(tmp_path):
    model = _model()
    model.learn(80)
    model.save(tmp_path / "m.zip")
    loaded = AGDCSAC.load(tmp_path / "m.zip", env=gym.make(ENV_ID))
    assert isinstance(loaded, AGDCSAC) and isinstance(loaded.replay_buffer, GDCReplayBuffer)
    assert loaded.replay_buffer.attached  # before any learn() or callback
    assert loaded.gdc_state.controller.state_dict() == model.gdc_state.controller.state_dict()
    assert loaded.replay_buffer.gdc_state is loaded.gdc_state


def test_load_replay_buffer_attaches_the_loaded_buffer(tmp_path):
    model = _model()
    model.learn(80)
    model.save_replay_buffer(tmp_path / "rb.pkl")
    fresh = _model()
    fresh.load_replay_buffer(tmp_path / "rb.pkl")
    assert fresh.replay_buffer.attached
    np.testing.assert_array_equal(fresh.replay_buffer.costs, model.replay_buffer.costs)
    fresh.replay_buffer.sample(8)  # an unattached buffer refuses to sample


def test_a_0_1_0_sac_zip_loads_as_agdcsac_when_trusted():
    # Its gdc_state is a pickle: the safe default refuses it, trusted=True loads it.
    with pytest.raises(ValueError, match=r"gdc_state.*trusted=True"):
        AGDCSAC.load(DATA / "agdc_sac_0.1.0.zip", env=gym.make(ENV_ID))
    loaded = AGDCSAC.load(DATA / "agdc_sac_0.1.0.zip", env=gym.make(ENV_ID), trusted=True)
    assert loaded.replay_buffer.attached and loaded.gdc_state.controller.n_updates == 100
    assert loaded.gdc_config == loaded.gdc_state.config  # 0.1.0 did not save gdc_config


def test_other_buffers_are_refused():
    with pytest.raises(ValueError, match="replay_buffer_class"):
        _model(replay_buffer_class=ReplayBuffer)


@pytest.mark.parametrize("bad", ["softplus", 3, [("k", 1.0)]])
def test_a_config_that_is_not_one_is_refused_naming_what_was_given(bad):
    with pytest.raises(
        TypeError, match=rf"GDCConfig, a dict of its fields or None, received {type(bad).__name__}"
    ):
        _model_with_config(bad)


def test_a_config_dict_is_a_config():
    model = _model_with_config(CFG.to_dict())
    assert model.gdc_config == CFG and model.replay_buffer.config == CFG


def _model_with_config(config):
    return AGDCSAC(
        "MlpPolicy",
        gym.make(ENV_ID),
        gdc_config=config,
        buffer_size=100,
        policy_kwargs={"net_arch": [8]},
    )
