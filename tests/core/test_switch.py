"""Tests of the risk switch (eq. 2.2 with slope k) and the reward shaping (eq. 2.4)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from gdc_wrappers.core.switch import risk_switch, shape_reward

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
kappas = st.floats(min_value=0.0, max_value=1e6, allow_nan=False, allow_infinity=False)
slopes = st.floats(min_value=1e-3, max_value=1e3, allow_nan=False, allow_infinity=False)
unit = st.floats(min_value=0.0, max_value=1.0, allow_nan=False)
vectors = st.lists(finite, min_size=1, max_size=20)


@given(st.lists(kappas, min_size=2, max_size=30), kappas, slopes)
def test_monotone_sigma_in_kappa(values: list[float], kappa0: float, k: float) -> None:
    kappa = np.sort(np.asarray([*values, math.inf]))
    for sigma in (
        risk_switch(kappa, kappa0, k),
        risk_switch(torch.tensor(kappa, dtype=torch.float64), kappa0, k).numpy(),
        risk_switch(torch.tensor(kappa, dtype=torch.float32), kappa0, k).numpy(),
    ):
        assert np.all(np.diff(sigma) >= 0), (kappa, sigma)
        assert np.all((sigma >= 0) & (sigma <= 1))


@given(kappas, slopes)
def test_sigma_half_at_threshold(kappa0: float, k: float) -> None:
    assert risk_switch(kappa0, kappa0, k) == 0.5
    assert risk_switch(torch.tensor([kappa0]), torch.tensor([kappa0]), k).item() == 0.5


def test_sigma_closed_form() -> None:
    kappa = np.array([0.0, 0.3, 2.0, 7.0])
    expected = 1.0 / (1.0 + np.exp(-5.0 * (kappa - 1.2)))
    np.testing.assert_allclose(risk_switch(kappa, 1.2, 5.0), expected, rtol=1e-15)
    torch_out = risk_switch(torch.tensor(kappa), 1.2, 5.0)
    assert isinstance(torch_out, torch.Tensor) and torch_out.dtype == torch.float64
    np.testing.assert_allclose(torch_out.numpy(), expected, rtol=1e-15)


def test_failed_kappa_is_fully_cautious() -> None:
    bad = [math.nan, math.inf, -math.inf]
    assert np.all(risk_switch(np.array(bad), 0.5, 5.0) == 1.0)
    assert torch.equal(risk_switch(torch.tensor(bad), 0.5, 5.0), torch.ones(3))
    assert risk_switch(math.nan, 0.0, 1.0) == 1.0
    # Large but finite kappa overflows the product yet is still a finite risk.
    assert risk_switch(np.array([1e308, -1e308]), 0.0, 10.0).tolist() == [1.0, 0.0]


def test_tensor_threshold_broadcasts() -> None:
    kappa = torch.tensor([1.0, 2.0, 3.0])
    kappa0 = torch.tensor([1.0, 3.0, 0.0])
    expected = torch.sigmoid(2.0 * (kappa - kappa0))
    assert torch.equal(risk_switch(kappa, kappa0, 2.0), expected)


@pytest.mark.parametrize("k", [0.0, -1.0, math.nan, math.inf])
def test_bad_slope_is_rejected(k: float) -> None:
    with pytest.raises(ValueError, match="k must be"):
        risk_switch(1.0, 0.0, k)


def test_bad_threshold_and_types_are_rejected() -> None:
    with pytest.raises(ValueError, match="kappa0 must be finite"):
        risk_switch(1.0, math.nan, 1.0)
    with pytest.raises(TypeError, match="kappa"):
        risk_switch("1.0", 0.0, 1.0)
    with pytest.raises(TypeError, match="k must be"):
        risk_switch(1.0, 0.0, "5")


@given(vectors, st.data())
def test_shaping_keeps_penalties_exactly(rewards: list[float], data: st.DataObject) -> None:
    r = np.asarray(rewards)
    s = np.asarray(data.draw(st.lists(unit, min_size=len(r), max_size=len(r))))
    for out, ref in (
        (shape_reward(r, s), r),
        (shape_reward(torch.tensor(r), torch.tensor(s)).numpy(), r),
        (
            shape_reward(torch.tensor(r, dtype=torch.float32), torch.tensor(s)).numpy(),
            r.astype(np.float32),
        ),
    ):
        nonpos = ref <= 0
        assert np.array_equal(out[nonpos], ref[nonpos])
        pos = ref > 0
        assert np.all((out[pos] >= 0) & (out[pos] <= ref[pos]))


@given(vectors)
def test_shaping_extremes(rewards: list[float]) -> None:
    r = np.asarray(rewards)
    assert np.array_equal(shape_reward(r, np.ones_like(r)), np.minimum(r, 0.0))
    assert np.array_equal(shape_reward(r, np.zeros_like(r)), r)


def test_shaping_closed_form_and_types() -> None:
    r = torch.tensor([[2.0], [-1.0], [0.0]])
    s = torch.tensor([[0.25], [0.9], [0.5]])
    expected = (1 - s) * r + s * torch.clamp(r, max=0.0)
    assert torch.allclose(shape_reward(r, s), expected)
    assert shape_reward(4.0, 0.25) == 3.0
    mixed = shape_reward(torch.tensor([1.0]), np.array([0.5]))
    assert isinstance(mixed, torch.Tensor) and mixed.item() == 0.5


def test_shaping_errors() -> None:
    with pytest.raises(ValueError, match="same shape"):
        shape_reward(torch.zeros(4), torch.zeros(4, 1))
    with pytest.raises(ValueError, match=r"sigma must lie in \[0, 1\]"):
        shape_reward(np.ones(2), np.array([0.5, 1.5]))
    with pytest.raises(ValueError, match=r"sigma must lie in \[0, 1\]"):
        shape_reward(torch.ones(2), torch.tensor([math.nan, 0.5]))
    with pytest.raises(TypeError, match="reward"):
        shape_reward(["a"], [0.5])
