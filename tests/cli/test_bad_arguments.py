"""Every bad ``gdc`` argument: one line on stderr naming the value, exit status 2, no training.

Each case runs ``main([...])`` in this process; the outputs it names live under
``tmp_path`` and must not exist afterwards (nothing was trained or written), and each
case must end within a few seconds (training even a tiny run takes longer).
"""

from __future__ import annotations

import os
import time

import pytest

from gdc_wrappers.cli import main


def _fails(argv: list[str], capsys, *named: str) -> str:
    start = time.perf_counter()
    with pytest.raises(SystemExit) as info:
        main(argv)
    seconds = time.perf_counter() - start
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert info.value.code == 2, (argv, captured.err)
    assert len(lines) == 1, (argv, captured.err)
    for text in named:
        assert text in lines[0], (argv, lines[0])
    assert "Traceback" not in captured.err
    assert seconds < 10, (argv, seconds)
    return lines[0]


def test_seeds_beyond_what_numpy_takes_and_ranges_not_expanded(tmp_path, capsys):
    out = tmp_path / "m.zip"
    big = str(2**32)
    _fails(["train", "--seed", big, "--out", str(out)], capsys, "--seed", big, "2**32 - 1")
    _fails(["verify", "--seed", big], capsys, "--seed", big)
    _fails(["eval", "--model", str(out), "--seed", str(2**32 - 1)], capsys, "seed + i")
    for seeds in ("0-99999999999", "0-20000"):
        _fails(["sweep", "--seeds", seeds], capsys, "--seeds", seeds)  # ends in < 10 s
    for seeds in ("1,,2", "1,", ",1"):
        _fails(["sweep", "--seeds", seeds], capsys, "--seeds", "empty item")
    _fails(
        ["compare", "--seeds", "0-99999999999", "--out", str(tmp_path / "c")],
        capsys,
        "0-99999999999",
    )
    _fails(["train", "--steps", str(10**23), "--out", str(out)], capsys, "--steps", "at most")
    _fails(["train", "--steps", "9" * 5000, "--out", str(out)], capsys, "--steps")
    assert not out.exists()


def test_negative_seed(tmp_path, capsys):
    out = tmp_path / "m.zip"
    _fails(["train", "--seed", "-1", "--out", str(out)], capsys, "--seed", "-1", ">= 0")
    _fails(["eval", "--model", str(out), "--seed", "-5"], capsys, "--seed", "-5")
    _fails(["verify", "--seed", "-2"], capsys, "--seed", "-2")
    _fails(["envs", "--seed", "-3"], capsys, "--seed", "-3")
    _fails(["sweep", "--seeds", "-3"], capsys, "--seeds", "-3")
    _fails(["compare", "--seeds=-1,2", "--out", str(tmp_path / "c")], capsys, "-1,2", ">= 0")
    assert not out.exists()


@pytest.mark.parametrize(
    ("env_id", "expected"),
    [
        ("GDC/NoSuchTask-v0", "cannot make"),
        ("CartPole-v1", "Box"),  # discrete actions
        ("Pendulum-v1", "info['cost']"),  # no cost reported
    ],
)
def test_env_that_cannot_be_trained_on(env_id, expected, tmp_path, capsys):
    out = tmp_path / "m.zip"
    _fails(["train", "--env", env_id, "--steps", "5", "--out", str(out)], capsys, env_id, expected)
    assert not out.exists() and not out.with_suffix(".json").exists()
    folder = tmp_path / "cmp"
    _fails(["compare", "--env", env_id, "--steps", "5", "--out", str(folder)], capsys, env_id)
    assert not (folder / "compare.json").exists() and not (folder / "models").exists()


def test_verify_env_without_cost_is_fine_but_unknown_is_not(capsys):
    _fails(["verify", "--env-id", "GDC/NoSuchTask-v0"], capsys, "GDC/NoSuchTask-v0")
    _fails(["verify", "--env-id", "CartPole-v1"], capsys, "CartPole-v1", "Box")


@pytest.mark.parametrize("command", ["train", "compare"])
def test_bogus_device(command, tmp_path, capsys):
    _fails([command, "--device", "bogus", "--out", str(tmp_path / "o")], capsys, "bogus")
    assert not (tmp_path / "o").exists()


def test_device_that_is_not_here(tmp_path, capsys):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    _fails(["train", "--device", "cuda", "--out", str(tmp_path / "m.zip")], capsys, "cuda")


@pytest.mark.parametrize(
    "argv",
    [
        ["compare", "--jobs", "0"],
        ["compare", "--steps", "0"],
        ["compare", "--eval-episodes", "-1"],
        ["sweep", "--jobs", "0"],
        ["experiment", "sensitivity", "--jobs", "0"],
        ["experiment", "table3", "--jobs", "0"],
        ["train", "--steps", "0"],
        ["eval", "--model", "m.zip", "--episodes", "0"],
        ["compare", "--steps", "ten"],
    ],
)
def test_non_positive_counts(argv, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    bad = argv[-1]
    line = _fails(argv, capsys)
    assert bad in line
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("text", [",", "", " , "])
def test_empty_variants(text, tmp_path, capsys):
    _fails(["compare", "--variants", text, "--out", str(tmp_path / "c")], capsys, "--variants")
    _fails(["sweep", "--variants", text, "--cache", str(tmp_path / "s")], capsys, "--variants")
    assert os.listdir(tmp_path) == []


def test_duplicate_and_unknown_variants(tmp_path, capsys):
    _fails(
        ["compare", "--variants", "sac,sac", "--out", str(tmp_path / "c")], capsys, "'sac'", "twice"
    )
    _fails(["compare", "--variants", "sac,nope", "--out", str(tmp_path / "c")], capsys, "'nope'")
    _fails(["sweep", "--variants", "edge,edge", "--cache", str(tmp_path / "s")], capsys, "twice")
    _fails(["train", "--variant", "nope", "--out", str(tmp_path / "m.zip")], capsys, "'nope'")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize(
    ("option", "text"),
    [
        ("--set", "episodes=0"),
        ("--set", "episodes=5,-1"),
        ("--fixed", "episodes=0"),
        ("--set", "steps=1.5"),
        ("--set", "=3"),
        ("--set", "episodes"),
    ],
)
def test_sweep_settings(option, text, tmp_path, capsys):
    cache = tmp_path / "cache"
    _fails(["sweep", option, text, "--cache", str(cache), "--no-progress"], capsys, text)
    assert not cache.exists()


def test_sweep_fixed_with_two_values_and_unknown_experiment(tmp_path, capsys):
    cache = tmp_path / "cache"
    _fails(["sweep", "--fixed", "risk=1,2", "--cache", str(cache)], capsys, "--fixed", "risk")
    _fails(["sweep", "--experiment", "nope", "--cache", str(cache)], capsys, "'nope'")
    _fails(["sweep", "--seeds", "1-x", "--cache", str(cache)], capsys, "1-x")
    _fails(["sweep", "--seeds", "1,1", "--cache", str(cache)], capsys, "1,1")
    assert not cache.exists()


def test_missing_model_files(tmp_path, capsys):
    missing = tmp_path / "none.zip"
    line = _fails(["verify", "--model", str(missing)], capsys, str(missing))
    assert ".zip.zip" not in line
    _fails(["eval", "--model", str(missing)], capsys, str(missing))


def test_eval_unknown_variant(tmp_path, capsys):
    model = tmp_path / "m.zip"
    model.write_bytes(b"not read: the variant is checked first")
    _fails(["eval", "--model", str(model), "--variant", "nope"], capsys, "'nope'", "--variant")


def test_eval_settings_file_that_is_not_json(tmp_path, capsys):
    model = tmp_path / "m.zip"
    model.write_bytes(b"x")
    model.with_suffix(".json").write_bytes(b"\xff\xfe{")
    _fails(["eval", "--model", str(model)], capsys, "m.json", "JSON")


def test_model_file_that_is_not_a_zip(tmp_path, capsys):
    model = tmp_path / "m.zip"
    model.write_bytes(b"not a zip: refused before anything is unpickled")
    _fails(["eval", "--model", str(model)], capsys, str(model), "zip")
    _fails(["verify", "--model", str(model)], capsys, str(model), "zip")


def test_verify_unknown_preset(capsys):
    _fails(["verify", "--preset", "nope"], capsys, "'nope'")


@pytest.fixture
def blocked(tmp_path):
    """A path under a regular file: no folder can be created there."""
    wall = tmp_path / "file"
    wall.write_text("a file, not a folder")
    return wall / "sub"


def test_uncreatable_outputs(blocked, tmp_path, capsys):
    _fails(["train", "--out", str(blocked / "m.zip")], capsys, str(blocked / "m.zip"))
    _fails(["compare", "--out", str(blocked)], capsys, str(blocked))
    _fails(["verify", "--json", str(blocked / "r.json")], capsys, "--json")
    _fails(["sweep", "--cache", str(blocked)], capsys, "--cache", str(blocked))
    cache = tmp_path / "cache"
    _fails(["sweep", "--cache", str(cache), "--json", str(blocked / "a.json")], capsys, "--json")
    _fails(
        ["experiment", "table3", "--budget", "tiny", "--results", str(blocked)], capsys, "--results"
    )
    _fails(["train", "--tensorboard", str(blocked)], capsys, "--tensorboard")


@pytest.mark.parametrize("variant", ["pcpo", "focops"])
def test_tensorboard_for_a_variant_without_it_is_refused(variant, tmp_path, capsys):
    _fails(
        ["train", "--variant", variant, "--tensorboard", str(tmp_path / "tb")],
        capsys,
        "--tensorboard",
        variant,
    )


def test_output_that_is_a_folder(tmp_path, capsys):
    _fails(["train", "--out", str(tmp_path)], capsys, str(tmp_path))


def test_train_out_json_would_be_overwritten_by_the_settings(tmp_path, capsys):
    out = tmp_path / "m.json"
    _fails(["train", "--out", str(out)], capsys, "m.json", ".zip")
    assert not out.exists()


def test_unknown_option_is_one_line(capsys):
    _fails(["train", "--no-such-flag"], capsys, "--no-such-flag")
    _fails(["nope"], capsys, "nope")


def test_sweep_unknown_variant_of_a_built_in_kind(tmp_path, capsys):
    cache = str(tmp_path / "c")
    _fails(
        ["sweep", "--experiment", "trap", "--variants", "nope", "--cache", cache], capsys, "'nope'"
    )
    _fails(
        ["sweep", "--experiment", "scripted", "--variants", "sac", "--cache", cache],
        capsys,
        "'sac'",
        "edge",
    )
    assert not list((tmp_path / "c").glob("*/*.json"))


def test_a_group_size_that_is_not_a_positive_integer(tmp_path, capsys):
    results = tmp_path / "r"
    for bad in ("0", "-2", "1.5"):
        _fails(
            [
                "experiment",
                "scale",
                "--engine",
                "batched",
                "--group-size",
                bad,
                "--results",
                str(results),
            ],
            capsys,
            "--group-size",
            bad,
        )
    assert not results.exists()
