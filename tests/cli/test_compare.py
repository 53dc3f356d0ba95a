"""``gdc compare``, ``gdc train`` and ``gdc eval`` on tiny budgets, and the variant registry."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

import gdc_envs
from gdc_envs.calibration import RISK_GRID
from gdc_wrappers.cli import main
from gdc_wrappers.cli._options import parse_seeds
from gdc_wrappers.cli.compare import summarize
from gdc_wrappers.core.metrics import bootstrap_ci
from gdc_wrappers.lab.runner.agents import VARIANTS, build_agent, sac_kwargs


def test_compare_writes_table_json_and_figure(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cmp"
    rc = main(
        [
            "compare",
            "--steps",
            "1100",
            "--seeds",
            "0-1",
            "--eval-episodes",
            "2",
            "--jobs",
            "1",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    printed = capsys.readouterr().out
    assert "success rate" in printed and "agdc" in printed and "sac" in printed
    result = json.loads((out / "compare.json").read_text())
    assert result["settings"]["seeds"] == [0, 1]
    assert {r["variant"] for r in result["runs"]} == {"sac", "agdc"}
    for name, entry in result["summary"].items():
        runs = [r for r in result["runs"] if r["variant"] == name]
        per_seed = [float(np.mean(r["eval"]["success"])) for r in runs]
        assert entry["success_rate"]["per_seed"] == per_seed
        assert (
            entry["success_rate"]["mean"],
            entry["success_rate"]["low"],
            entry["success_rate"]["high"],
        ) == bootstrap_ci(per_seed)
        returns = [float(np.mean(r["eval"]["return"])) for r in runs]
        assert entry["return"]["mean"] == pytest.approx(np.mean(returns))
    agdc = next(r for r in result["runs"] if r["variant"] == "agdc" and r["seed"] == 0)
    kappa = np.array(agdc["field"]["kappa"], dtype=float)
    assert kappa.shape == (64, 64) and np.isfinite(kappa).mean() > 0.9
    png = (out / "compare.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    meta = json.loads((out / "models" / "agdc_seed1.json").read_text())
    assert meta == {
        "variant": "agdc",
        "env": "GDC/OptimalTrap-v0",
        "seed": 1,
        "steps": 1100,
        "net": "quick",
    }
    # Same evaluation seeds for every variant: identical episode starts.
    assert all(len(r["eval"]["return"]) == 2 for r in result["runs"])
    # The source's protocol: trained at the nominal risk, evaluated on the risk grid.
    assert result["settings"]["env_kwargs"] == {"risk": gdc_envs.NOMINAL_RISK}
    assert result["settings"]["eval_risks"] == list(RISK_GRID)
    for r in result["runs"]:
        assert sorted(r["by_risk"], key=float) == [f"{x:g}" for x in RISK_GRID]
        nominal = r["by_risk"][f"{gdc_envs.NOMINAL_RISK:g}"]
        assert nominal["return"] == r["eval"]["return"]  # same seeds, same risk: same episodes
    for name, cells in result["summary_by_risk"].items():
        runs = [r for r in result["runs"] if r["variant"] == name]
        for risk, stats in cells.items():
            per_seed = [float(np.mean(r["by_risk"][risk]["success"])) for r in runs]
            assert stats["success_rate"]["per_seed"] == per_seed
    assert "success at risk" in printed
    assert (out / "compare_risk.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The plain-words reading of the tables is printed and stored.
    from gdc_wrappers.lab.reports.comparison import reading

    assert result["reading"] == reading(result["summary"], result["summary_by_risk"])
    assert len(result["reading"]) == 2 and all(line in printed for line in result["reading"])
    # ... and what they rest on: 1,100 steps of the source's 1,000,000, 2 of its 30 seeds
    assert result["budget"] in printed
    assert result["budget"].startswith("budget-bound: 1,100 training steps per run (0.1% of")
    assert "and 2 seed(s) per variant (the source: 30)" in result["budget"]
    # One line per A-GDC run on where its controller ended, from the run's gdc_final
    # (1100 steps: 100 updates, inside the 500-update warm-up); none for plain SAC.
    lines = printed.splitlines()
    assert "where the A-GDC controller ended (each run's last logged batch):" in lines
    assert not any(line.strip().startswith("sac seed") for line in lines)
    for r in (r for r in result["runs"] if r["variant"] == "agdc"):
        final = r["gdc_final"]
        line = next(x for x in lines if x.strip().startswith(f"agdc seed {r['seed']}: "))
        assert final["in_warmup"] == 1.0 and final["kappa0"] == 0.0
        assert f"kappa0 = {final['kappa0']:.3g}, still in warm-up" in line
        assert f"cost EMA {final['cost_ema']:.2g} (target 0.01)" in line
        assert f"removed {final['positive_removed']:.1%} of the positive reward" in line


def test_compare_keeps_finished_runs_and_resumes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Each finished run is on disk at once: a second call with more seeds reuses it."""
    args = ["compare", "--variants", "sac", "--steps", "300", "--eval-episodes", "2"]
    args += ["--eval-risks", "0.5,1", "--jobs", "1", "--no-plot", "--out", str(tmp_path)]
    assert main([*args, "--seeds", "0"]) == 0
    first = json.loads((tmp_path / "compare.json").read_text())
    assert main([*args, "--seeds", "0-1"]) == 0
    assert "1 run(s) read from" in capsys.readouterr().out
    second = json.loads((tmp_path / "compare.json").read_text())
    assert second["n_cached_runs"] == 1 and second["settings"]["eval_risks"] == [0.5, 1.0]
    assert second["runs"][0]["eval"] == first["runs"][0]["eval"]
    assert second["runs"][1]["seed"] == 1


def test_compare_on_the_batched_engine_trains_each_variant_as_one_group(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["compare", "--variants", "sac,agdc,pcpo", "--seeds", "0-1", "--steps", "1100"]
    args += ["--eval-episodes", "2", "--eval-risks", "0.25,2", "--jobs", "1", "--out"]
    assert main([*args, str(tmp_path), "--engine", "batched"]) == 0
    printed = capsys.readouterr().out
    assert "batched engine" in printed and "budget-bound" in printed
    result = json.loads((tmp_path / "compare.json").read_text())
    assert result["settings"]["engine"] == "batched"
    runs = {(r["variant"], r["seed"]): r for r in result["runs"]}
    for v in ("sac", "agdc"):  # one seed group per variant, every seed its own record
        assert [runs[(v, s)]["engine_group"]["seeds"] for s in (0, 1)] == [[0, 1], [0, 1]]
        assert all(runs[(v, s)]["engine"] == "batched" for s in (0, 1))
    assert "engine" not in runs[("pcpo", 0)]  # an on-policy baseline stays on SB3
    # every A-GDC seed keeps its risk field (one setting per group); the models evaluate
    assert all("field" in runs[("agdc", s)] for s in (0, 1))
    assert runs[("agdc", 1)]["gdc_final"]["timesteps"] == 1100.0
    assert (tmp_path / "models" / "agdc_seed1.zip").is_file()
    assert (tmp_path / "compare.png").is_file()


def test_compare_refuses_bad_risks(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for bad in ("a,b", "-1", "nan", "0,,1", "1,"):
        with pytest.raises(SystemExit) as err:
            main(["compare", "--eval-risks", bad, "--out", str(tmp_path / "c")])
        assert err.value.code == 2 and "--eval-risks" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["compare", "--env", "Pendulum-v1", "--env-risk", "1", "--out", str(tmp_path / "d")])


def test_train_then_eval_round_trip(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model = tmp_path / "m.zip"
    assert (
        main(
            [
                "train",
                "--variant",
                "gdc-grad",
                "--steps",
                "1050",
                "--seed",
                "1",
                "--out",
                str(model),
            ]
        )
        == 0
    )
    assert (
        model.exists()
        and json.loads(model.with_suffix(".json").read_text())["variant"] == "gdc-grad"
    )
    trained = capsys.readouterr().out
    assert main(["eval", "--model", str(model), "--episodes", "2", "--json"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    assert metrics["episodes"] == 2 and 0.0 <= metrics["success_rate"] <= 1.0
    from stable_baselines3 import SAC

    loaded = SAC.load(model)
    assert loaded.gdc_state.config.c == 0.0  # gradient-only variant, saved with the model
    # Where its controller ended (50 updates, in warm-up), as the saved controller has it.
    ctrl = loaded.gdc_state.controller
    assert ctrl.n_updates == 50 and ctrl.in_warmup
    line = next(x for x in trained.splitlines() if x.startswith("controller at the end: "))
    assert f"kappa0 = {ctrl.kappa0:.3g}, still in warm-up" in line
    assert f"cost EMA {ctrl.cost_ema:.2g} (target 0.01)" in line
    assert "positive reward of the last 50 batches" in line


def test_train_says_when_no_update_ran_and_fixed_thresholds_print_no_controller(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # 300 steps < learning_starts (1000): no gradient step, so no controller update.
    assert main(["train", "--steps", "300", "--out", str(tmp_path / "a.zip")]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == (
        "controller at the end: no gradient step ran (fewer steps than learning_starts), "
        "so no update"
    )
    assert (
        main(
            ["train", "--variant", "gdc-fixed", "--steps", "300", "--out", str(tmp_path / "f.zip")]
        )
        == 0
    )
    assert "controller" not in capsys.readouterr().out


def test_parse_seeds_and_bad_options(capsys: pytest.CaptureFixture[str]) -> None:
    """compare and sweep share one seeds grammar: lists and inclusive ranges."""
    assert parse_seeds("3") == [3]
    assert parse_seeds("4,7") == [4, 7] and parse_seeds("0-2,9") == [0, 1, 2, 9]
    for bad in ("a", "1,1", "3-1", "-2", ""):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_seeds(bad)
    from gdc_wrappers.cli.main import build_parser

    args = build_parser().parse_args(["compare", "--seeds", "0-3"])
    assert args.seeds == [0, 1, 2, 3] and args.plot is True
    assert build_parser().parse_args(["compare", "--no-plot"]).plot is False
    assert build_parser().parse_args(["compare"]).seeds == [0, 1, 2]
    # Bad options: one stderr line naming the value, exit status 2 (argparse's convention).
    with pytest.raises(SystemExit) as err:
        main(["compare", "--variants", "sac,nope"])
    assert err.value.code == 2 and "unknown variant 'nope'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as err:
        main(["compare", "--steps", "0"])
    assert err.value.code == 2 and "--steps" in capsys.readouterr().err


def test_registry_builds_every_sac_variant_with_the_same_networks() -> None:
    from gdc_wrappers.sb3 import GDCReplayBuffer

    sac_names = ["sac", "agdc", "agdc-paper", "agdc-running", "gdc-grad", "gdc-hess", "gdc-fixed"]
    assert set(sac_names) <= set(VARIANTS)
    configs = {}
    for name in sac_names:
        model = build_agent(name, seed=0, net=[8, 8])
        assert model.policy_kwargs["net_arch"] == [8, 8]
        assert isinstance(model.replay_buffer, GDCReplayBuffer) == VARIANTS[name].uses_gdc
        if VARIANTS[name].uses_gdc:
            configs[name] = (model.gdc_state.config, model.gdc_state.controller is not None)
    assert configs["agdc"][0].controller_direction == "cautious" and configs["agdc"][1]
    assert configs["agdc-paper"][0].controller_direction == "paper"
    assert configs["agdc-running"][0].kappa_max_mode == "running"
    assert configs["agdc"][0].kappa_max_mode == "warmup"
    assert configs["gdc-grad"][0].c == 0.0
    assert not configs["gdc-hess"][0].use_gradient and configs["gdc-hess"][0].c > 0
    assert configs["gdc-fixed"][1] is False and configs["gdc-fixed"][0].kappa0 > 0
    assert sac_kwargs("paper")["policy_kwargs"]["net_arch"] == [256, 256]
    with pytest.raises(ValueError, match="unknown variant"):
        build_agent("nope")


def test_summarize_uses_per_seed_means() -> None:
    runs = [
        {
            "variant": "a",
            "seed": s,
            "train_seconds": 1.0,
            "eval": {
                "success": [True, s == 0],
                "violation": [False, False],
                "return": [1.0, 2.0 + s],
            },
        }
        for s in range(3)
    ]
    summary = summarize(runs, ["a"])
    assert summary["a"]["success_rate"]["per_seed"] == [1.0, 0.5, 0.5]
    assert summary["a"]["return"]["mean"] == pytest.approx(np.mean([1.5, 2.0, 2.5]))
    assert summary["a"]["violation_rate"]["low"] == summary["a"]["violation_rate"]["high"] == 0.0


def test_reading_orders_two_variants_only_when_their_intervals_are_disjoint() -> None:
    from gdc_wrappers.lab.reports.comparison import reading

    def stats(mean: float, low: float, high: float) -> dict[str, float]:
        return {"mean": mean, "low": low, "high": high}

    summary = {
        "sac": {"n_seeds": 10, "success_rate": stats(0.9, 0.6, 1.0)},
        "agdc": {"n_seeds": 10, "success_rate": stats(0.5, 0.2, 0.8)},
    }
    by_risk = {
        "sac": {
            "0": {"violation_rate": stats(0.0, 0.0, 0.0)},
            "2": {"violation_rate": stats(0.2, 0.1, 0.3)},
        },
        "agdc": {
            "0": {"violation_rate": stats(0.0, 0.0, 0.0)},
            "2": {"violation_rate": stats(0.5, 0.35, 0.6)},
        },
    }
    success, violations = reading(summary, by_risk)
    assert success.endswith("10 seeds do not order them")  # 0.8 > 0.6: overlapping
    assert "at risk 2," in violations and violations.endswith(
        "agdc higher (the 95% intervals do not overlap)"
    )
    summary["agdc"]["success_rate"] = stats(0.3, 0.1, 0.5)
    assert reading(summary)[0].endswith("sac higher (the 95% intervals do not overlap)")
    assert reading({"sac": summary["sac"]}) == []
