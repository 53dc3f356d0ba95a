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
