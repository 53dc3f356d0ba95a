"""GDCConfig refuses values that would be misread later (one clear message each)."""

from __future__ import annotations

import pytest

from gdc_wrappers.config import PRESETS, GDCConfig


@pytest.mark.parametrize("value", ["no", 0, 1, None])
def test_flags_must_be_booleans(value):
    with pytest.raises(TypeError, match="use_gradient must be True or False"):
        GDCConfig(use_gradient=value)
    with pytest.raises(TypeError, match="horizontal must be True or False"):
        GDCConfig(horizontal=value)


@pytest.mark.parametrize("seed", [-5, "1", None, 1.0, True])
def test_seed_must_be_a_non_negative_integer(seed):
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        GDCConfig(seed=seed)


def test_every_preset_and_the_default_are_valid_and_round_trip():
    for name in PRESETS:
        cfg = GDCConfig.preset(name)
        assert GDCConfig.from_dict(cfg.to_dict()) == cfg
    assert GDCConfig(seed=3, use_gradient=False, c=1.0).seed == 3
    import json

    import numpy as np

    cfg = GDCConfig(seed=np.int64(7))
    assert type(cfg.seed) is int and json.loads(json.dumps(cfg.to_dict()))["seed"] == 7
