"""A model saved by gdc 0.1.0 loads and resumes.

Its controller state is a pickle (0.1.0 wrote no plain copies), so it loads only with
``trusted=True``; the safe default refuses it and says so.
"""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import pytest

import gdc_envs  # noqa: F401
from gdc_wrappers.config import GDCConfig
from gdc_wrappers.sb3 import GDCReplayBuffer, load_agdc_sac

DATA = Path(__file__).resolve().parent / "data"


def test_a_0_1_0_zip_loads_trusted_with_its_controller_and_trains_on():
    saved = json.loads((DATA / "agdc_sac_0.1.0.json").read_text())
    model = load_agdc_sac(
        DATA / "agdc_sac_0.1.0.zip", env=gym.make("GDC/OptimalTrap-v0"), trusted=True
    )
    assert isinstance(model.replay_buffer, GDCReplayBuffer)
    assert model.num_timesteps == saved["num_timesteps"]
    state = model.gdc_state.controller.state_dict()
    for key in ("kappa0", "kappa_max", "cost_ema", "n_updates", "n_kappa_seen"):
        assert state[key] == saved["controller"][key], key
    loaded = model.gdc_state.config.to_dict()
    assert {k: loaded[k] for k in saved["config"]} == saved["config"]
    # Fields newer than the saved file take their defaults.
    defaults = GDCConfig().to_dict()
    assert {k: loaded[k] for k in set(loaded) - set(saved["config"])} == {
        k: defaults[k] for k in set(loaded) - set(saved["config"])
    }
    before = model.gdc_state.controller.n_updates
    model.learn(60, reset_num_timesteps=False)
    assert model.gdc_state.controller.n_updates > before  # the buffer is attached and shaping


def test_a_0_1_0_zip_is_refused_by_the_safe_default():
    with pytest.raises(ValueError) as err:
        load_agdc_sac(DATA / "agdc_sac_0.1.0.zip", env=gym.make("GDC/OptimalTrap-v0"))
    message = str(err.value)
    assert "gdc_state" in message and "trusted=True" in message and "--trust-model" in message
