"""Outputs: only regular files are replaced, the umask is honoured, failed writes are one line."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from gdc_wrappers._checks import OutputError, atomic_write_text
from gdc_wrappers.cli import main

ROOT = Path(__file__).resolve().parents[2]


def _links(tmp_path: Path) -> dict[str, Path]:
    target = tmp_path / "precious.txt"
    target.write_text("keep me")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    return {"symbolic link": link, "named pipe": fifo}


def test_a_link_or_pipe_is_not_replaced(tmp_path):
    for kind, path in _links(tmp_path).items():
        before = os.lstat(path).st_mode
        with pytest.raises(OutputError, match=kind):
            atomic_write_text(path, "new")
        assert os.lstat(path).st_mode == before
    assert (tmp_path / "precious.txt").read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.json", "pipe.json", "precious.txt"]


def test_a_device_is_not_replaced():
    with pytest.raises(OutputError, match="device"):
        atomic_write_text("/dev/null", "new")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


@pytest.mark.parametrize(("mask", "mode"), [(0o022, 0o644), (0o027, 0o640), (0o002, 0o664)])
def test_a_new_file_honours_the_umask_and_an_old_one_keeps_its_mode(tmp_path, mask, mode):
    old = os.umask(mask)
    try:
        atomic_write_text(tmp_path / "new.json", "{}")
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(tmp_path / "new.json").st_mode) == mode
    kept = tmp_path / "kept.json"
    kept.write_text("{}")
    kept.chmod(0o600)
    atomic_write_text(kept, "[]")
    assert stat.S_IMODE(kept.stat().st_mode) == 0o600 and kept.read_text() == "[]"


def test_a_file_too_large_is_one_line():
    """Under a 4 kB file-size limit, writing 64 kB fails with EFBIG: one line, no traceback."""
    code = (
        "import resource, signal, sys, tempfile;"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN);"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096));"
        "from gdc_wrappers.cli._checks import UsageError, atomic_write_text;"
        "d = tempfile.mkdtemp();\n"
        "try:\n    atomic_write_text(d + '/big.json', 'x' * 65536)\n"
        "except UsageError as e:\n    print(e)\n"
        "import os; print(sorted(os.listdir(d)))"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0 and not out.stderr, out.stderr
    lines = out.stdout.splitlines()
    assert "big.json" in lines[0] and "too large" in lines[0] and lines[1] == "[]"


def test_gdc_refuses_a_link_or_pipe_as_json_output_in_one_line(tmp_path, capsys):
    for path in _links(tmp_path).values():
        with pytest.raises(SystemExit) as info:
            main(["eval", "--model", "nothing.zip", "--json", str(path)])
        err = capsys.readouterr().err.strip().splitlines()
        assert info.value.code == 2 and len(err) == 1 and "not a regular file" in err[0]
    assert (tmp_path / "precious.txt").read_text() == "keep me"
