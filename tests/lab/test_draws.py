"""Pooling the draws of a Table 3 row: which records count as the same training, once each."""

from __future__ import annotations

import json

import pytest

from gdc_wrappers.lab.experiments import BUDGETS, trap_setting
from gdc_wrappers.lab.reports.draws import (
    draws_markdown,
    pooled_draws,
    reach_and_finish,
    reach_markdown,
    training_signature,
    trap_records,
)


def _job(variant="agdc", seed=0, **extra):
    setting = trap_setting(BUDGETS["small"], **extra).to_dict()
    return {"experiment": "trap", "variant": variant, "seed": seed, "setting": setting}


def _record(draw, variant, seed, success, ret=None, **extra):
    ret = 10.0 * success + seed if ret is None else ret
    return {
        "draw": draw,
        "job": _job(variant, seed, **extra),
        "key": f"{variant}-s{seed}",
        "result": {"success_rate": success, "violation_rate": 0.0, "mean_return": ret},
    }


def test_the_signature_ignores_what_only_changes_the_measurement():
    base = training_signature(_job())
    # Evaluation extras and a label do not change the training ...
    assert training_signature(_job(label="x1", keep_paths=5, kappa_risk=2.0)) == base
    # ... nor does naming a config value at its default.
    assert training_signature(_job(config={"eta": 0.05})) == base
    # A config value, the step budget or the variant does.
    assert training_signature(_job(config={"eta": 0.1})) != base
    assert training_signature(_job(steps=48_000)) != base
    assert training_signature(_job("gdc-fixed")) != base


def test_pooling_counts_a_run_stored_twice_once_and_independent_draws_apart():
    records = [_record("table3", "sac", s, 1.0) for s in range(3)]
    records += [_record("table3", "agdc", s, 0.0) for s in range(3)]
    # The same agdc seed 0 run, stored again by another experiment: one run.
    records.append({**_record("sensitivity", "agdc", 0, 0.0), "draw": "sensitivity"})
    records[-1]["job"]["setting"]["config"] = {"eta": 0.05}
    records[-1]["job"]["setting"]["label"] = "eta=0.05"
    # Seed 0 drawn again (another commit): other numbers, so an independent draw.
    records.append(_record("warmstart", "agdc", 0, 1.0, label="agdc"))
    # Another training (eta = 0.1) is not agdc's Table 3 row.
    records.append(_record("sensitivity", "agdc", 1, 1.0, config={"eta": 0.1}))
    pooled = pooled_draws(records)
    assert set(pooled) == {"sac", "agdc"}
    assert pooled["agdc"]["draws"] == {"table3": 3, "warmstart": 1}
    assert (pooled["agdc"]["n"], pooled["agdc"]["finished"]) == (4, 1)
    assert pooled["agdc"]["success"]["mean"] == pytest.approx(25.0)
    assert pooled["sac"]["p_vs_sac"] is None
    assert 0.0 < pooled["agdc"]["p_vs_sac"] < 1.0


def test_one_run_evaluated_on_two_risk_grids_counts_once():
    table3 = _record("table3", "gdc-fixed", 0, 1.0)
    table3["result"]["by_risk"] = {r: {"success_rate": 1.0} for r in ("0", "0.25", "2")}
    horizon = _record("horizon", "gdc-fixed", 0, 1.0, label="x1", eval_risks=[0.25])
    horizon["result"]["by_risk"] = {"0.25": {"success_rate": 1.0}}
    other = _record("horizon", "gdc-fixed", 1, 1.0, label="x1", eval_risks=[0.25])
    pooled = pooled_draws([table3, horizon, other, _record("table3", "gdc-fixed", 1, 0.0)])
    assert pooled["gdc-fixed"]["draws"] == {"table3": 2, "horizon": 1}
    assert pooled["gdc-fixed"]["n"] == 3
    # Stored by two other experiments, a run counts under the one that stored it first.
    early = _record("warmstart", "gdc-fixed", 1, 1.0)
    early["finished_at"], other["finished_at"] = (
        "2026-12-20T10:00:00+0000",
        "2026-12-21T10:00:00+0000",
    )
    for order in ([other, early], [early, other]):
        pooled = pooled_draws([table3, *order, _record("table3", "gdc-fixed", 1, 0.0)])
        assert pooled["gdc-fixed"]["draws"] == {"table3": 2, "warmstart": 1}


def test_fisher_p_is_one_when_a_row_finishes_as_often_as_sac():
    records = [_record("table3", "sac", s, float(s % 2)) for s in range(4)]
    records += [_record("table3", "gdc-fixed", s, float(s % 2)) for s in range(4)]
    assert pooled_draws(records)["gdc-fixed"]["p_vs_sac"] == pytest.approx(1.0)


def test_markdown_needs_table3_and_a_row_drawn_twice(tmp_path):
    def write(draw, rec):
        folder = tmp_path / "cache" / "small" / draw / "trap"
        folder.mkdir(parents=True, exist_ok=True)
        rec = {k: v for k, v in rec.items() if k != "draw"}
        (folder / f"{rec['key']}-{draw}.json").write_text(json.dumps(rec))

    assert draws_markdown(tmp_path) == []  # no cache at all
    for s in range(2):
        write("table3", _record("table3", "sac", s, 1.0))
    assert {r["draw"] for r in trap_records(tmp_path / "cache" / "small")} == {"table3"}
    assert draws_markdown(tmp_path) == []  # one draw only: Table 3 says it all
    write("fig2c", _record("fig2c", "sac", 0, 0.0, kappa_risk=2.0))
    md = "\n".join(draws_markdown(tmp_path))
    assert "| sac | fig2c 1, table3 2 | 3 | 66.7 [" in md and "| 2/3 | - |" in md


def _counted(draw, variant, seed, success, train_successes, **extra):
    r = _record(draw, variant, seed, success, **extra)
    r["result"]["training_episodes"] = {
        "episodes": 50,
        "successes": train_successes,
        "crashes": 0,
        "first_success_step": None if train_successes == 0 else 1000,
    }
    return r


def test_reaching_the_goal_in_training_is_crossed_with_finishing():
    records = [
        _counted("horizon", "agdc", 0, 1.0, 30),  # reached, finishes
        _counted("horizon", "agdc", 1, 0.2, 4),  # reached, fails
        _counted("horizon", "agdc", 2, 0.0, 0),  # never, fails
        _counted("sensitivity", "agdc", 2, 0.0, 0),  # the same run stored twice
        _counted("horizon", "agdc", 3, 0.0, 0, steps=48_000),  # another training
        _counted("sensitivity", "agdc", 3, 0.0, 0, steps=48_000, label="m=5"),  # same bits
        _counted("horizon", "sac", 0, 0.6, 0),  # never reached, finishes anyway
        _record("table3", "sac", 1, 1.0),  # no training counts: left out
    ]
    table = reach_and_finish(records)
    assert table["agdc"] == {
        "n": 4,
        "reached_finished": 1,
        "reached_failed": 1,
        "never_finished": 0,
        "never_failed": 2,
    }
    assert table["sac"]["n"] == 1 and table["sac"]["never_finished"] == 1
    assert reach_and_finish([_record("table3", "sac", 1, 1.0)]) == {}


def test_reach_markdown_reads_the_cache(tmp_path):
    folder = tmp_path / "cache" / "small" / "horizon" / "trap"
    folder.mkdir(parents=True)
    for i, r in enumerate(
        [_counted("horizon", "agdc", 0, 1.0, 30), _counted("horizon", "agdc", 1, 0.0, 0)]
    ):
        r.pop("draw")
        (folder / f"r{i}.json").write_text(json.dumps(r))
    md = "\n".join(reach_markdown(tmp_path))
    assert "| agdc | 2 | 1 | 1 | 1 | 0 |" in md
    assert reach_markdown(tmp_path / "nothing") == []
