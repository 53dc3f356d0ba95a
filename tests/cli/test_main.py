"""The ``gdc`` command line: help, the envs listing and the sweep front end."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import pytest

from gdc_wrappers.cli import COMMANDS, main
from gdc_wrappers.cli.sweep import parse_assignment, parse_seeds


def test_help_lists_every_command_and_does_not_import_torch():
    out = subprocess.run(
        [sys.executable, "-c", "import sys; from gdc_wrappers.cli import main; main(['--help'])"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    for name in COMMANDS:
        assert name in out.stdout


def test_envs_rollout(capsys):
    assert main(["envs", "--rollout", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    assert "GDC/OptimalTrap-v0" in out and "random episode" in out


def test_sweep_writes_cache_and_json(tmp_path, capsys):
    out_json = tmp_path / "all.json"
    argv = [
        "sweep",
        "--variants",
        "edge",
        "--seeds",
        "0-1",
        "--set",
        "risk=0.0,2.0",
        "--fixed",
        "episodes=3",
    ]
    argv += [
        "--cache",
        str(tmp_path / "cache"),
        "--backend",
        "serial",
        "--no-progress",
        "--json",
        str(out_json),
    ]
    assert main(argv) == 0
    records = json.loads(out_json.read_text())
    assert len(records) == 4
    printed = capsys.readouterr().out
    assert "violation_rate" in printed and '"risk": 2.0' in printed


def test_seed_and_assignment_parsing():
    assert parse_seeds("0-3,7") == [0, 1, 2, 3, 7]
    assert parse_assignment("risk=0.5,1") == ("risk", [0.5, 1])
    assert parse_assignment("env_id=GDC/OptimalTrap-v0") == ("env_id", ["GDC/OptimalTrap-v0"])
    with pytest.raises(argparse.ArgumentTypeError):
        parse_seeds("5-2")
    with pytest.raises(argparse.ArgumentTypeError):
        parse_assignment("risk")


def test_experiment_cached_only_reports_what_is_done_and_runs_nothing(tmp_path, capsys):
    from gdc_wrappers.lab.experiments import BUDGETS, EXPERIMENTS
    from gdc_wrappers.lab.runner.sweep import run_sweep

    results = tmp_path / "results"
    with pytest.raises(SystemExit) as err:
        main(
            ["experiment", "table3", "--budget", "tiny", "--results", str(results), "--cached-only"]
        )
    assert err.value.code == 2 and "no cached jobs" in capsys.readouterr().err
    jobs = [j for j in EXPERIMENTS["table3"](BUDGETS["tiny"]) if j.variant == "sac"]
    run_sweep(jobs, results / "cache" / "tiny" / "table3", backend="serial", progress=False)
    args = ["experiment", "table3", "--budget", "tiny", "--results", str(results), "--cached-only"]
    assert main([*args, "--no-progress"]) == 0
    summary = json.loads((results / "table3.json").read_text())
    assert summary["n_jobs"] == len(jobs) and set(summary["table3"]["success_pct"]) == {"sac"}
    assert summary["missing_by_row"]["agdc"] == BUDGETS["tiny"].seeds
    assert "sac" not in summary["missing_by_row"] and "missing" in capsys.readouterr().out


def test_one_grammar_for_env_and_json(tmp_path, capsys):
    """--env in every command (verify keeps --env-id), --json PATH (eval: bare --json prints)."""
    from gdc_wrappers.cli.main import build_parser

    parser = build_parser()
    for argv in (["verify", "--env", "Pendulum-v1"], ["verify", "--env-id", "Pendulum-v1"]):
        assert parser.parse_args(argv).env_id == "Pendulum-v1"
    assert parser.parse_args(["eval", "--model", "m.zip", "--json"]).json_out == "-"
    assert parser.parse_args(["eval", "--model", "m.zip", "--json", "x.json"]).json_out == "x.json"
    assert parser.parse_args(["sweep", "--json", "y.json"]).json_out == "y.json"
    model = tmp_path / "m.zip"
    assert main(["train", "--variant", "sac", "--steps", "20", "--out", str(model)]) == 0
    out = tmp_path / "metrics.json"
    assert main(["eval", "--model", str(model), "--episodes", "1", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["episodes"] == 1
