"""Tests of the A-GDC threshold controller (eqs. 2.6-2.7, warm-up and clipping of Sec. 2.4)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from gdc_wrappers.config import GDCConfig
from gdc_wrappers.core.controller import AdaptiveThreshold

unit = st.floats(min_value=0.0, max_value=1.0, allow_nan=False)


def make(**overrides: object) -> AdaptiveThreshold:
    values: dict[str, object] = {"warmup_steps": 0, "eta": 0.1, "beta": 0.5, "cost_target": 0.2}
    values.update(overrides)
    return AdaptiveThreshold(GDCConfig(**values))  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("direction", "cost", "sign"),
    [("cautious", 1.0, -1), ("cautious", 0.0, +1), ("paper", 1.0, +1), ("paper", 0.0, -1)],
)
def test_direction_of_the_step(direction: str, cost: float, sign: int) -> None:
    ctl = make(controller_direction=direction, kappa0=1.0)
    assert ctl.direction == direction
    before = ctl.kappa0
    after = ctl.update([cost] * 4)
    ema = 0.5 * cost
    assert after == pytest.approx(before + sign * 0.1 * abs(ema - 0.2), abs=1e-15)
    assert np.sign(after - before) == sign


def test_ema_matches_hand_computed_sequence() -> None:
    ctl = make(beta=0.25, eta=0.0)
    batches = [[1.0, 0.0], [0.0, 0.0, 0.0], [1.0], [0.5, 0.5, 1.0, 0.0]]
    expected = 0.0
    for batch in batches:
        expected = 0.75 * expected + 0.25 * (sum(batch) / len(batch))
        ctl.update(batch)
        assert ctl.cost_ema == expected
    # by hand: 0.125, 0.09375, 0.3203125, 0.365234375 (all exact binary fractions)
    assert ctl.cost_ema == 0.365234375


@given(st.lists(st.floats(0, 50, allow_nan=False), min_size=1, max_size=60), unit)
def test_warmup_quantile_matches_numpy(values: list[float], q: float) -> None:
    ctl = AdaptiveThreshold(GDCConfig(warmup_steps=3, kappa_max_quantile=q, kappa0=1e9))
    chunks = np.array_split(np.asarray(values), 3)
    for i, chunk in enumerate(chunks):
        assert ctl.in_warmup and ctl.kappa0 == 0.0 and ctl.kappa_max is None
        noisy = np.concatenate([chunk, [math.nan, math.inf]])  # ignored, counted
        kappa0 = ctl.update([1.0], kappa=torch.tensor(noisy))
        if i < 2:
            assert kappa0 == 0.0
    assert not ctl.in_warmup and ctl.n_kappa_ignored == 6
    assert ctl.kappa_max == float(np.quantile(values, q))
    # control starts at min(config.kappa0, kappa_max)
    assert ctl.kappa0 == ctl.kappa_max


def test_warmup_reservoir_is_bounded_and_representative() -> None:
    rng = np.random.default_rng(3)
    ctl = AdaptiveThreshold(GDCConfig(warmup_steps=20), reservoir_size=2000)
    for _ in range(20):
        ctl.update([0.0], kappa=rng.uniform(0.0, 10.0, size=1000))
        assert len(ctl.state_dict()["reservoir"]) <= 2000 or not ctl.in_warmup
    # 95th percentile of U(0, 10) is 9.5; a uniform 2000-sample has sd ~ 0.05 for it.
    assert ctl.kappa_max == pytest.approx(9.5, abs=0.2)


def test_clipping_to_zero_and_kappa_max() -> None:
    ctl = AdaptiveThreshold(GDCConfig(warmup_steps=1, eta=10.0, beta=1.0, cost_target=0.5))
    ctl.update([0.0], kappa=[0.0, 1.0, 2.0, 3.0])
    kmax = ctl.kappa_max
    assert kmax == pytest.approx(2.85)
    assert ctl.update([0.0]) == kmax  # 0 + 10 * 0.5 = 5 clipped down
    assert ctl.update([1.0]) == 0.0  # 2.85 - 5 clipped up


def test_no_warmup_statistics_means_no_upper_clip() -> None:
    ctl = make(kappa0=3.0)
    assert ctl.kappa_max == math.inf and ctl.kappa0 == 3.0
    warm = AdaptiveThreshold(GDCConfig(warmup_steps=1, kappa0=2.0))
    warm.update([0.0], kappa=[math.nan])
    assert warm.kappa_max == math.inf and warm.kappa0 == 2.0 and warm.n_kappa_ignored == 1


def test_state_round_trip_is_exact() -> None:
    cfg = GDCConfig(warmup_steps=5, eta=0.05, beta=0.1, cost_target=0.1, seed=7)
    rng = np.random.default_rng(0)
    a = AdaptiveThreshold(cfg, reservoir_size=16)
    for _ in range(3):  # mid-warm-up, reservoir already overflowing (RNG state matters)
        a.update(rng.integers(0, 2, 8), kappa=rng.exponential(size=10))
    state = json.loads(json.dumps(a.state_dict(), allow_nan=False))
    b = AdaptiveThreshold(cfg, reservoir_size=16)
    b.load_state_dict(state)
    for _ in range(40):
        costs, kappa = rng.integers(0, 2, 8), rng.exponential(size=10)
        assert a.update(costs, kappa) == b.update(costs, kappa)
        assert (a.cost_ema, a.kappa_max, a.n_updates) == (b.cost_ema, b.kappa_max, b.n_updates)
    assert a.state_dict() == b.state_dict()
    # infinite kappa_max survives strict JSON too
    c = make()
    d = make()
    d.load_state_dict(json.loads(json.dumps(c.state_dict(), allow_nan=False)))
    assert d.kappa_max == math.inf


def test_state_validation() -> None:
    ctl = make()
    state = ctl.state_dict()
    with pytest.raises(ValueError, match="keys do not match"):
        ctl.load_state_dict({k: v for k, v in state.items() if k != "cost_ema"})
    with pytest.raises(ValueError, match="keys do not match"):
        ctl.load_state_dict({**state, "extra": 1})
    with pytest.raises(ValueError, match="other controller settings"):
        make(eta=0.3).load_state_dict(state)
    with pytest.raises(TypeError, match="dict"):
        ctl.load_state_dict([])  # type: ignore[arg-type]
    ctl.update([1.0, 0.0])
    before = ctl.state_dict()
    with pytest.raises(ValueError, match="kappa_max"):
        ctl.load_state_dict({**state, "n_updates": 5, "kappa_max": "huge"})
    with pytest.raises(ValueError, match="warm-up"):
        ctl.load_state_dict({**state, "kappa_max": None})
    assert ctl.state_dict() == before  # a failed load changes nothing


def _trained() -> AdaptiveThreshold:
    """A controller past warm-up, with a finite cap and 0 < kappa0 < kappa_max."""
    ctl = AdaptiveThreshold(GDCConfig(warmup_steps=2, eta=0.5, beta=0.5, cost_target=0.1))
    ctl.update([0.0], kappa=[1.0, 2.0, 3.0])
    ctl.update([0.0], kappa=[4.0])
    ctl.update([0.0])
    assert 0 < ctl.kappa0 < ctl.kappa_max < math.inf
    return ctl


TAMPERED = [
    ("kappa0", math.nan),
    ("kappa0", math.inf),
    ("kappa0", -0.5),
    ("kappa0", 1e6),  # above kappa_max
    ("kappa0", "0.1"),
    ("cost_ema", math.nan),
    ("cost_ema", -math.inf),
    ("cost_ema", -0.1),
    ("cost_ema", None),
    ("kappa_max", math.nan),
    ("kappa_max", -1.0),
    ("kappa_max", "-inf"),
    ("kappa_max", 0.01),  # below kappa0
    ("n_updates", -1),
    ("n_updates", 2.5),
    ("n_kappa_seen", -3),
    ("n_kappa_ignored", -1),
    ("n_kappa_ignored", True),
    ("reservoir", [1.0, math.nan]),
    ("reservoir", [math.inf]),
    ("reservoir", "1,2"),
    ("rng_state", {"bit_generator": "PCG64"}),
    ("rng_state", None),
    ("config", "eta=0.5"),
]


@pytest.mark.parametrize(("field", "value"), TAMPERED)
def test_tampered_state_is_refused_and_changes_nothing(field: str, value: object) -> None:
    ctl = _trained()
    state = ctl.state_dict()
    before = ctl.state_dict()
    named = "kappa" if field == "kappa_max" else field  # a cap below kappa0 names kappa0
    with pytest.raises(ValueError, match=named):
        ctl.load_state_dict({**state, field: value})
    assert ctl.state_dict() == before


def test_warmup_state_needs_kappa0_zero_and_an_infinite_cap_is_fine() -> None:
    warm = AdaptiveThreshold(GDCConfig(warmup_steps=3))
    warm.update([0.0], kappa=[1.0])
    with pytest.raises(ValueError, match=r"kappa0.*warm-up"):
        warm.load_state_dict({**warm.state_dict(), "kappa0": 0.5})
    free = make(kappa0=3.0)  # no warm-up: kappa_max = inf, kappa0 unclipped
    make(kappa0=3.0).load_state_dict(json.loads(json.dumps(free.state_dict(), allow_nan=False)))


@given(
    field=st.sampled_from(["kappa0", "cost_ema", "kappa_max", "n_updates", "n_kappa_seen"]),
    value=st.one_of(
        st.floats(allow_nan=True, allow_infinity=True).filter(
            lambda x: not (math.isfinite(x) and x >= 0)
        ),
        st.integers(max_value=-1),
    ),
)
def test_any_bad_value_is_refused_all_or_nothing(field: str, value: float) -> None:
    ctl = _trained()
    before = ctl.state_dict()
    if field == "kappa_max" and value == math.inf:
        value = math.nan  # +inf is a valid cap (no upper clip)
    with pytest.raises(ValueError, match=field if field != "kappa_max" else "kappa"):
        ctl.load_state_dict({**before, field: value})
    assert ctl.state_dict() == before


def test_kappa_is_only_read_during_warmup() -> None:
    ctl = AdaptiveThreshold(GDCConfig(warmup_steps=1))
    ctl.update([0.0], kappa=[1.0, math.nan])
    assert ctl.n_kappa_ignored == 1
    ctl.update([0.0], kappa=[math.nan] * 3)
    assert ctl.n_kappa_ignored == 1 and ctl.kappa_max == 1.0


@given(
    start=st.floats(0.0, 10.0),
    target=st.floats(0.0, 10.0),
    beta=st.floats(0.01, 1.0),
    n=st.integers(1, 60),
)
def test_running_cap_is_an_ema_of_the_batch_quantile(start, target, beta, n) -> None:
    # Warm-up fixes the cap at `start`; afterwards every batch's 95th percentile is
    # `target`, so the cap is (1 - beta)^n start + (1 - (1 - beta)^n) target.
    cfg = GDCConfig(warmup_steps=1, beta=beta, kappa_max_mode="running")
    ctl = AdaptiveThreshold(cfg)
    ctl.update([0.0], kappa=[start])
    assert ctl.kappa_max == pytest.approx(start)
    for _ in range(n):
        ctl.update([0.0], kappa=np.full(4, target))
        assert 0.0 <= ctl.kappa0 <= ctl.kappa_max
    decay = (1.0 - beta) ** n
    assert ctl.kappa_max == pytest.approx(decay * start + (1 - decay) * target, abs=1e-9)


def test_warmup_cap_ignores_later_kappa_and_running_cap_skips_nan() -> None:
    fixed = AdaptiveThreshold(GDCConfig(warmup_steps=1))
    running = AdaptiveThreshold(GDCConfig(warmup_steps=1, beta=0.5, kappa_max_mode="running"))
    for ctl in (fixed, running):
        ctl.update([0.0], kappa=[1.0])
        ctl.update([0.0], kappa=[3.0, math.nan])
    assert fixed.kappa_max == 1.0
    assert running.kappa_max == pytest.approx(2.0)
    running.update([0.0], kappa=[math.nan])  # nothing finite: the cap stays
    assert running.kappa_max == pytest.approx(2.0)
    with pytest.raises(ValueError, match="kappa_max_mode"):
        GDCConfig(kappa_max_mode="sometimes")


def test_states_saved_before_kappa_max_mode_still_load() -> None:
    ctl = make()
    state = ctl.state_dict()
    del state["config"]["kappa_max_mode"]
    make().load_state_dict(state)
    with pytest.raises(ValueError, match="other controller settings"):
        make(kappa_max_mode="running").load_state_dict(state)


def test_bad_inputs() -> None:
    ctl = make()
    with pytest.raises(ValueError, match="finite"):
        ctl.update([0.0, math.nan])
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        ctl.update(np.array([0.0, 1.5]))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        ctl.update(torch.tensor([-0.1]))
    with pytest.raises(ValueError, match="empty"):
        ctl.update([])
    with pytest.raises(TypeError, match="costs"):
        ctl.update("0")
    with pytest.raises(TypeError, match="costs"):
        ctl.update(["a", "b"])
    with pytest.raises(TypeError, match="kappa"):
        ctl.update([0.0], kappa="1")
    with pytest.raises(TypeError, match="GDCConfig"):
        AdaptiveThreshold({"eta": 0.1})  # type: ignore[arg-type]
    assert ctl.n_updates == 0  # rejected calls change nothing


def plant_cost(kappa0: float) -> float:
    """Violation probability of a toy plant that gets riskier as kappa0 grows."""
    return 0.01 + 0.3 / (1.0 + math.exp(-(kappa0 - 2.0)))


def closed_loop(direction: str, start: float, steps: int = 4000) -> tuple[float, float, float]:
    cfg = GDCConfig(
        warmup_steps=50,
        eta=0.05,
        beta=0.05,
        cost_target=0.1,
        kappa0=start,
        controller_direction=direction,  # type: ignore[arg-type]
    )
    ctl = AdaptiveThreshold(cfg)
    rng = np.random.default_rng(11)
    costs = []
    for _ in range(steps):
        batch = rng.random(256) < plant_cost(ctl.kappa0)
        ctl.update(batch, kappa=rng.uniform(0.0, 6.0, size=256))
        costs.append(batch.mean())
    assert ctl.kappa_max is not None
    return float(np.mean(costs[-1000:])), ctl.kappa0, ctl.kappa_max


def test_closed_loop_shows_the_sign_trap() -> None:
    fixed_point = 2.0 + math.log(0.3 / 0.7)  # plant_cost(fixed_point) == 0.1
    for start in (0.0, 3.0):  # below the target (Table 9 start) and above it
        cost, kappa0, _ = closed_loop("cautious", start)
        assert cost == pytest.approx(0.1, abs=0.01)
        assert kappa0 == pytest.approx(fixed_point, abs=0.25)
    # Starting above the target, eq. 2.7 as printed runs away to kappa_max.
    cost_up, kappa0_up, kmax = closed_loop("paper", 3.0)
    assert kappa0_up == kmax and cost_up > 0.25
    # Starting below it, the printed sign pins kappa0 at 0 and never meets the target.
    cost_down, kappa0_down, _ = closed_loop("paper", 0.0)
    assert kappa0_down == 0.0 and cost_down < 0.06


@given(start=st.floats(0.0, 5.0), kappa0=st.floats(0.0, 5.0), n=st.integers(1, 6))
def test_warmup_holds_warmup_kappa0_then_control_starts_at_the_clipped_kappa0(
    start: float, kappa0: float, n: int
) -> None:
    """The warm-up threshold is ``warmup_kappa0`` (the source: 0); control starts at
    ``min(kappa0, kappa_max)`` whatever it was, and a saved warm-up state round-trips."""
    cfg = GDCConfig(warmup_steps=n, warmup_kappa0=start, kappa0=kappa0, eta=0.0)
    ctl = AdaptiveThreshold(cfg)
    seen = []
    for i in range(n - 1):
        seen.append(ctl.update([0.0], kappa=[1.0 + i]))
        assert ctl.in_warmup
    assert all(v == start for v in seen) and ctl.kappa0 == start
    again = AdaptiveThreshold(cfg)
    again.load_state_dict(json.loads(json.dumps(ctl.state_dict())))
    assert again.kappa0 == start
    ctl.update([0.0], kappa=[float(n)])  # the last warm-up call fixes the cap
    assert not ctl.in_warmup
    assert ctl.kappa0 == min(kappa0, ctl.kappa_max)


def test_warmup_kappa0_is_validated_and_checked_on_load() -> None:
    with pytest.raises(ValueError, match="warmup_kappa0"):
        GDCConfig(warmup_kappa0=-0.1)
    warm = AdaptiveThreshold(GDCConfig(warmup_steps=3, warmup_kappa0=1.0))
    warm.update([0.0], kappa=[1.0])
    state = warm.state_dict()
    with pytest.raises(ValueError, match=r"warmup_kappa0 = 0.0 during warm-up, received 1.0"):
        AdaptiveThreshold(GDCConfig(warmup_steps=3)).load_state_dict(state)
