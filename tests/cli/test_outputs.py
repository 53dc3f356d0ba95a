"""``gdc`` outputs: written atomically, and ``gdc train`` keeps model and settings apart."""

from __future__ import annotations

import json
import zipfile

import pytest

from gdc_wrappers.cli import main
from gdc_wrappers.cli._checks import atomic_path, atomic_write_text


def test_atomic_write_replaces_whole_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "sub" / "report.json"
    atomic_write_text(target, "first")
    atomic_write_text(target, "second")
    assert target.read_text() == "second"
    assert sorted(p.name for p in target.parent.iterdir()) == ["report.json"]


def test_a_failed_write_keeps_the_old_file(tmp_path):
    target = tmp_path / "compare.json"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        assert tmp.parent == target.parent and tmp.suffix == ".json"
        tmp.write_text("half")
        raise RuntimeError("killed while writing")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["compare.json"]


@pytest.mark.parametrize("out", ["m", "m.zip"])
def test_train_writes_model_zip_and_settings_json_beside_it(out, tmp_path, capsys):
    assert main(["train", "--variant", "sac", "--steps", "20", "--out", str(tmp_path / out)]) == 0
    model, meta = tmp_path / "m.zip", tmp_path / "m.json"
    assert zipfile.is_zipfile(model)  # the model, not overwritten by the settings
    assert json.loads(meta.read_text())["variant"] == "sac"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json", "m.zip"]
    assert "saved" in capsys.readouterr().out


def test_train_writes_tensorboard_files_for_the_constrained_sac_baseline(tmp_path):
    pytest.importorskip("tensorboard")
    tb = tmp_path / "tb"
    argv = ["train", "--variant", "sac-lag", "--steps", "20", "--out", str(tmp_path / "m")]
    assert main([*argv, "--tensorboard", str(tb)]) == 0
    assert list(tb.rglob("events.out.tfevents.*")), sorted(tb.rglob("*"))
