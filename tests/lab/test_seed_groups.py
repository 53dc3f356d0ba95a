"""Seed groups: the batched engine's jobs in the sweep, the experiments and the CLI.

The jobs of one variant and setting with ``engine="batched"`` train together (one call
of the kind's group function), each stays its own record, a resumed sweep keeps every
finished group, a failing seed is named while the others are cached, and a seed's run
does not depend on which seeds share its group.
"""

from __future__ import annotations

import gymnasium as gym
import pytest
import torch

import gdc_envs  # noqa: F401
from gdc_wrappers.batched import BatchedTrainer
from gdc_wrappers.config import GDCConfig
from gdc_wrappers.lab.experiments import jobs_for_seeds, on_engine, trap_setting
from gdc_wrappers.lab.runner import sweep
from gdc_wrappers.lab.runner.engine import engine_problem
from gdc_wrappers.lab.runner.jobs import trap_spec
from gdc_wrappers.lab.runner.sweep import GroupFailure, Job, run_sweep
from gdc_wrappers.lab.settings import BUDGETS, SettingError, TrapSetting

TINY = BUDGETS["tiny"]


def _setting(**extra):
    return trap_setting(
        TINY,
        steps=150,
        learning_starts=50,
        warmup_steps=20,
        eval_episodes=2,
        engine="batched",
        **extra,
    )


def test_a_group_trains_together_and_a_resumed_sweep_keeps_finished_groups(tmp_path):
    setting = _setting()
    first = run_sweep(
        [Job("trap", "agdc", s, setting) for s in (0, 1)],
        tmp_path,
        backend="serial",
        progress=False,
    )
    assert [r["result"]["engine_group"]["seeds"] for r in first] == [[0, 1], [0, 1]]
    assert all(r["result"]["engine"] == "batched" for r in first)
    jobs = [Job("trap", "agdc", s, setting) for s in (0, 1, 2, 3)]
    again = run_sweep(jobs, tmp_path, backend="process", max_workers=2, progress=False)
    assert [r["cached"] for r in again] == [True, True, False, False]
    assert [r["result"]["engine_group"]["seeds"] for r in again[2:]] == [[2, 3], [2, 3]]
    for r in again:
        assert r["result"]["gdc_final"]["timesteps"] == 150.0
        assert r["result"]["training_episodes"]["episodes"] >= 0


def test_an_sb3_setting_is_not_grouped_and_its_record_is_unchanged_by_the_option(tmp_path):
    plain = dict(_setting().to_dict())
    plain.pop("engine")
    jobs = [Job("trap", "sac", s, plain) for s in (0, 1)]
    assert sweep._units(jobs, [0, 1]) == [[0], [1]]
    batched = [Job("trap", "sac", s, _setting()) for s in (0, 1)]
    assert sweep._units(batched, [0, 1]) == [[0, 1]]
    assert batched[0].key != jobs[0].key  # cached beside, never instead of, the SB3 record


def test_group_size_cuts_a_seed_group_into_consecutive_groups(tmp_path):
    jobs = [Job("trap", "sac", s, _setting()) for s in range(5)]
    assert sweep._units(jobs, range(5)) == [[0, 1, 2, 3, 4]]
    assert sweep._units(jobs, range(5), group_size=2) == [[0, 1], [2, 3], [4]]
    assert sweep._units(jobs, [4, 1, 3], group_size=2) == [[4, 1], [3]]
    records = run_sweep(jobs[:2], tmp_path, backend="serial", progress=False, group_size=1)
    assert [r["result"]["engine_group"]["seeds"] for r in records] == [[0], [1]]
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="group_size must be a positive integer"):
            run_sweep(jobs, tmp_path, backend="serial", progress=False, group_size=bad)


def test_a_seed_runs_the_same_whatever_seeds_share_its_group():
    config = GDCConfig.preset("softplus", warmup_steps=20)
    kw = {
        "net_arch": [16, 16],
        "batch_size": 32,
        "learning_starts": 50,
        "algorithm": "gdc",
        "gdc_config": config,
    }
    pair = BatchedTrainer(gym.make_vec("GDC/OptimalTrap-v0", num_envs=2, risk=1.0), [7, 4], **kw)
    alone = BatchedTrainer(gym.make_vec("GDC/OptimalTrap-v0", num_envs=1, risk=1.0), [4], **kw)
    a, b = pair.learn(200), alone.learn(200)
    assert a.episode_returns[1] == pytest.approx(b.episode_returns[0], abs=1e-4)
    for wp, wa in zip(pair.engine.actor_mu.weights, alone.engine.actor_mu.weights, strict=True):
        torch.testing.assert_close(wp[1], wa[0], rtol=1e-4, atol=1e-5)
    assert pair.engine.controllers[1].kappa0 == pytest.approx(
        alone.engine.controllers[0].kappa0, rel=1e-4
    )


def _flaky_group(jobs):
    return [
        RuntimeError(f"seed {j.seed} broke") if j.seed == 1 else {"seed": j.seed, "value": 1.0}
        for j in jobs
    ]


def _flaky_job(job):
    return _flaky_group([job])[0]


def test_a_failing_seed_is_named_and_the_others_are_cached(tmp_path, monkeypatch):
    monkeypatch.setitem(sweep.GROUP_JOBS, "flaky", f"{__name__}:_flaky_group")
    monkeypatch.setitem(sweep.JOB_FUNCTIONS, "flaky", _flaky_job)
    jobs = [Job("flaky", "v", s, {"engine": "batched"}) for s in range(3)]
    with pytest.raises(GroupFailure, match="seed 1 broke") as err:
        run_sweep(jobs, tmp_path, backend="process", max_workers=1, progress=False)
    assert [key for key, _ in err.value.failures] == [jobs[1].key]
    cached = sorted(p.name for p in (tmp_path / "flaky").glob("*.json"))
    assert cached == sorted(f"{jobs[i].key}.json" for i in (0, 2))
    assert not list((tmp_path / "flaky").glob("*.claim"))


def test_what_the_engine_does_not_train_is_refused_before_any_work():
    base = TrapSetting.from_dict(_setting().to_dict())
    assert engine_problem([trap_spec("agdc", 0, base), trap_spec("agdc", 1, base)]) is None
    assert "ppo-lag" in engine_problem([trap_spec("ppo-lag", 0, base)])
    assert "use_sde" in engine_problem([trap_spec("sac", 0, TrapSetting(sac={"use_sde": True}))])
    assert "distinct" in engine_problem([trap_spec("sac", 0, base)] * 2)
    mean = TrapSetting.from_dict({**base.to_dict(), "sac": {"next_action": "mean"}})
    assert engine_problem([trap_spec("agdc", 0, mean)]) is None
    assert "not of 'sac'" in engine_problem([trap_spec("sac", 0, mean)])
    other = TrapSetting.from_dict({**base.to_dict(), "steps": 999})
    assert "only in seed" in engine_problem([trap_spec("sac", 0, base), trap_spec("sac", 1, other)])
    with pytest.raises(SettingError, match="engine"):
        TrapSetting(engine="fast")
    with pytest.raises(SettingError, match="does not run on the batched engine"):
        run_sweep([Job("trap", "pcpo", 0, _setting())], None, backend="serial", progress=False)


def test_on_engine_moves_what_it_can_and_names_the_rest():
    jobs = jobs_for_seeds("table3", TINY, [0])
    moved, kept = on_engine(jobs, "batched")
    assert kept == ["focops", "pcpo"]
    for job in moved:
        assert (job.setting.get("engine") == "batched") == (job.variant not in ("focops", "pcpo"))
    assert on_engine(jobs, "sb3") == (jobs, [])
    with pytest.raises(ValueError, match="engine must be one of"):
        on_engine(jobs, "gpu")


def test_jobs_for_seeds_adds_seeds_past_the_budget_and_keeps_the_others():
    base = {j.key for j in jobs_for_seeds("table3", TINY)}
    wide = jobs_for_seeds("table3", TINY, [1, 5])
    assert {j.seed for j in wide} == {1, 5}
    assert {j.key for j in wide if j.seed == 1} <= base
    with pytest.raises(ValueError, match="unknown experiment"):
        jobs_for_seeds("table9", TINY, [0])


@pytest.mark.ray
def test_a_group_runs_as_one_unit_on_ray(tmp_path):
    ray = pytest.importorskip("ray", reason="the ray extra is part of .[test]")
    jobs = [Job("trap", "sac", s, _setting()) for s in (0, 1)]
    records = run_sweep(jobs, tmp_path, backend="ray", max_workers=1, progress=False)
    assert not ray.is_initialized()
    assert [r["result"]["engine_group"]["seeds"] for r in records] == [[0, 1], [0, 1]]
    assert [r["job"]["seed"] for r in records] == [0, 1]


def test_a_group_with_compile_risk_compiles_the_risk_and_says_so(tmp_path):
    setting = _setting(compile_risk=True)
    jobs = [Job("trap", "agdc", s, setting) for s in (0, 1)]
    assert jobs[0].key != Job("trap", "agdc", 0, _setting()).key  # a record of its own
    records = run_sweep(jobs, tmp_path, backend="serial", progress=False)
    for r in records:
        group = r["result"]["engine_group"]
        assert group["seeds"] == [0, 1] and group["risk_compiled"] is True
        assert "compile_fallback" not in group
        assert r["result"]["gdc_final"]["timesteps"] == 150.0
    with pytest.raises(SettingError, match="'compile_risk' is an option of engine 'batched'"):
        trap_setting(TINY, compile_risk=True)


def test_a_group_left_by_a_sweep_that_died_trains_together_in_the_waiting_sweep(tmp_path):
    import subprocess
    import sys

    from gdc_wrappers.lab.runner import claims

    jobs = [Job("trap", "agdc", s, _setting()) for s in (0, 1)]
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(2)"])
    try:
        for job in jobs:  # another sweep holds both seeds, then dies without running them
            path = claims.claim_path(job, str(tmp_path))
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(f"{holder.pid}\n")
        records = run_sweep(
            jobs, tmp_path, backend="serial", progress=False, wait_timeout=120, poll_interval=0.1
        )
    finally:
        holder.kill()
        holder.wait()
    assert [r["result"]["engine_group"]["seeds"] for r in records] == [[0, 1], [0, 1]]
    assert [r["cached"] for r in records] == [False, False]
    assert not list((tmp_path / "trap").glob("*.claim"))


def test_sac_lagrangian_groups_train_the_settings_the_sb3_path_builds(tmp_path):
    from gdc_wrappers.lab.runner.engine import _lagrangian_settings, train_batched
    from gdc_wrappers.lab.runner.train import build_spec_agent

    setting = TrapSetting.from_dict(_setting().to_dict())
    specs = [trap_spec("sac-lag", s, setting) for s in (0, 1)]
    sac, net_arch, lagrangian = _lagrangian_settings(specs[0])
    ref = build_spec_agent(specs[0])  # what the SB3 path trains
    assert (sac["ent_coef"], sac["learning_starts"], net_arch) == (
        ref.ent_coef,
        ref.learning_starts,
        list(ref.policy_kwargs["net_arch"]),
    )
    assert lagrangian["cost_limit"] == ref.cost_limit == 0.05  # the trap preset's limit
    assert lagrangian["episode_length"] == ref.episode_length == 200
    trained = train_batched(specs)
    for i, t in enumerate(trained):
        assert type(t.agent).__name__ == "SACLagrangian"
        # the agent holds the engine's seed i (its multiplier moved off the initial 1.0)
        assert t.agent.lagrange.value != pytest.approx(1.0)
        assert t.extra["engine_group"]["seeds"] == [0, 1], i
    records = run_sweep(
        [Job("trap", "sac-lag", s, setting) for s in (0, 1)],
        tmp_path,
        backend="serial",
        progress=False,
    )
    assert [r["result"]["engine"] for r in records] == ["batched", "batched"]
    final = records[0]["result"]["lagrangian_final"]
    assert final["cost_limit"] == 0.05 and final["numerical_fallbacks"] == 0.0
    assert final["lambda"] == pytest.approx(trained[0].agent.lagrange.value, rel=1e-6)


def test_gdc_dynamic_groups_fit_each_seeds_predictor_and_schedule_its_curvature():
    from gdc_envs import NOMINAL_RISK
    from gdc_wrappers.lab.runner.engine import train_batched
    from gdc_wrappers.lab.runner.train import dynamic_schedule

    setting = TrapSetting.from_dict(
        {
            **_setting().to_dict(),
            "env_id": "GDC/DynamicOptimalTrap-v0",
            "env_kwargs": {"risk": NOMINAL_RISK, "pattern": "random"},
            "predictor": {"episodes": 3, "epochs": 2},
        }
    )
    specs = [trap_spec("gdc-dynamic", s, setting) for s in (0, 1)]
    assert engine_problem(specs) is None
    trained = train_batched(specs)
    for spec, t in zip(specs, trained, strict=True):
        # the seed's own predictor, fitted as the SB3 path fits it
        _, extra = dynamic_schedule(spec)
        assert t.extra["predictor_calibration"] == extra["predictor_calibration"]
        assert t.agent.replay_buffer.curvature_schedule is not None
        assert t.gdc.history[-1]["timesteps"] == 150.0
    # the two seeds' schedules are their own: different weights on the same histories
    histories = torch.rand(8, 2, 4)
    c0, c1 = (t.agent.replay_buffer.curvature_schedule(histories) for t in trained)
    assert not torch.allclose(c0, c1)


def test_hard_target_copies_train_on_the_engine_and_are_counted_in_the_record(tmp_path):
    setting = _setting(target_period=40)
    records = run_sweep(
        [Job("trap", "agdc", s, setting) for s in (0, 1)],
        tmp_path,
        backend="serial",
        progress=False,
    )
    # 150 steps, 50 random: 100 updates; the copy at the start and after 40 and 80 updates
    assert [r["result"]["target_syncs"] for r in records] == [3, 3]
    assert all(r["result"]["engine"] == "batched" for r in records)
