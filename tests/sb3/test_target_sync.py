"""Hard target updates: SB3's ``target_update_interval`` quirk and :class:`HardTargetSync`."""

from __future__ import annotations

import gymnasium as gym
import pytest
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback

from gdc_wrappers.lab.runner.sweep import Job, resolve_job_function
from gdc_wrappers.lab.runner.train import sac_overrides
from gdc_wrappers.sb3 import HardTargetSync


def _fingerprint(module: torch.nn.Module) -> tuple[float, ...]:
    return tuple(float(p.detach().double().sum()) for p in module.parameters())


class _Watch(BaseCallback):
    """Record (n_updates, target fingerprint, target == critic) at every env step."""

    def __init__(self) -> None:
        super().__init__()
        self.rows: list[tuple[int, tuple[float, ...], bool]] = []

    def _on_step(self) -> bool:
        m = self.model
        same = all(
            torch.equal(a, b)
            for a, b in zip(m.critic.parameters(), m.critic_target.parameters(), strict=True)
        )
        self.rows.append((int(m._n_updates), _fingerprint(m.critic_target), same))
        return True


def _sac(**kw):
    return SAC(
        "MlpPolicy",
        gym.make("Pendulum-v1"),
        learning_starts=20,
        batch_size=32,
        policy_kwargs={"net_arch": [16]},
        seed=0,
        **kw,
    )


def test_sb3_target_update_interval_is_ignored_at_one_gradient_step():
    # The reason HardTargetSync exists: with tau=1 and an interval of 10, SB3 still
    # copies the critic after every gradient step (the index it tests is always 0).
    model = _sac(tau=1.0, target_update_interval=10)
    watch = _Watch()
    model.learn(80, callback=watch)
    trained = [row for row in watch.rows if row[0] > 0]
    assert trained and all(same for _, _, same in trained)


@pytest.mark.parametrize("period", [1, 7, 25])
def test_hard_sync_copies_exactly_every_period_updates(period):
    model = _sac(tau=0.0)
    sync, watch = HardTargetSync(period), _Watch()
    model.learn(120, callback=[sync, watch])
    n_updates = watch.rows[-1][0]
    assert n_updates > 2 * period
    assert sync.n_syncs == 1 + n_updates // period
    # The target changes only at the copies: one fingerprint per copy, and the
    # target equals the critic exactly when the last copy is zero updates old.
    assert len({fp for _, fp, _ in watch.rows}) == sync.n_syncs
    for updates, _, same in watch.rows:
        assert same == (updates % period == 0), (updates, same)


def test_hard_sync_refuses_polyak_models_and_bad_periods():
    with pytest.raises(ValueError, match="tau=0"):
        _sac(tau=0.005).learn(5, callback=HardTargetSync(10))
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="period"):
            HardTargetSync(bad)


def test_experiment_setting_target_period_reaches_the_trained_model():
    assert sac_overrides("agdc", target_period=10)["tau"] == 0.0
    with pytest.raises(ValueError, match="target_period"):
        sac_overrides("agdc", sac={"target_update_interval": 10}, target_period=10)
    with pytest.raises(ValueError, match="SAC-based variants only"):
        sac_overrides("pcpo", target_period=10)
    setting = {
        "steps": 160,
        "learning_starts": 60,
        "warmup_steps": 20,
        "eval_episodes": 1,
        "net": [8],
        "target_period": 30,
    }
    result = resolve_job_function("trap")(Job("trap", "agdc", 0, setting))
    # 100 gradient updates: the initial copy plus one after updates 30, 60 and 90.
    assert result["target_syncs"] == 4
