"""``gdc verify`` as a user meets it: malformed model files, the table's readings and critics."""

from __future__ import annotations

import io
import zipfile

import gymnasium as gym
import pytest
import torch
from stable_baselines3 import PPO, SAC

import gdc_envs  # noqa: F401 - registers the GDC/... ids
from gdc_theory.report import verify
from gdc_wrappers.cli.main import main
from gdc_wrappers.cli.verify import failed_checks


def _one_line_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert info.value.code == 2 and len(err) == 1, err
    return err[0]


@pytest.fixture(scope="module")
def sac_zip(tmp_path_factory):
    path = tmp_path_factory.mktemp("m") / "sac.zip"
    SAC("MlpPolicy", gym.make("GDC/OptimalTrap-v0"), policy_kwargs={"net_arch": [8]}, seed=0).save(
        path
    )
    return path


def _rewrite(src, dst, drop=(), replace=None):
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            if item.filename in drop:
                continue
            data = zin.read(item.filename)
            if replace and item.filename in replace:
                data = replace[item.filename]
            zout.writestr(item, data)
    return dst


def test_verify_malformed_model_files_are_one_line_and_exit_2(sac_zip, tmp_path, capsys):
    not_zip = tmp_path / "not_a_zip.zip"
    not_zip.write_bytes(b"this is not a zip file")
    empty = tmp_path / "empty.zip"
    with zipfile.ZipFile(empty, "w"):
        pass
    cases = {
        "no policy.pth": _rewrite(sac_zip, tmp_path / "nopolicy.zip", drop=("policy.pth",)),
        "no data": _rewrite(sac_zip, tmp_path / "nodata.zip", drop=("data",)),
        "broken data": _rewrite(sac_zip, tmp_path / "bad.zip", replace={"data": b"{not json"}),
        "broken weights": _rewrite(
            sac_zip, tmp_path / "badw.zip", replace={"policy.pth": io.BytesIO(b"xx").getvalue()}
        ),
        "not a zip": not_zip,
        "empty zip": empty,
    }
    for why, path in cases.items():
        line = _one_line_exit_2(["verify", "--quick", "--model", str(path)], capsys)
        assert str(path) in line and "Traceback" not in line, (why, line)


def test_verify_refuses_a_model_of_another_environment_or_algorithm(tmp_path, capsys):
    ppo = tmp_path / "ppo.zip"
    PPO("MlpPolicy", gym.make("GDC/OptimalTrap-v0"), n_steps=8, batch_size=8, seed=0).save(ppo)
    line = _one_line_exit_2(["verify", "--quick", "--model", str(ppo)], capsys)
    assert str(ppo) in line
    pend = tmp_path / "dynamic.zip"
    env = gym.make("GDC/DynamicOptimalTrap-v0")
    SAC("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, seed=0).save(pend)
    argv = ["verify", "--quick", "--model", str(pend), "--trust-model"]  # made here
    line = _one_line_exit_2(argv, capsys)
    # the loader names both observation spaces: the model's 4-D, the Optimal Trap's 2-D
    assert str(pend) in line and "(4,)" in line and "(2,)" in line, line


def test_verify_table_names_reading_hypotheses_and_critic_of_each_row(sac_zip, capsys):
    assert main(["verify", "--quick", "--model", str(sac_zip)]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    report = verify(quick=True, seed=0, checks=("lemma32", "theorem33", "prop41"))
    for c in report.claims:
        (row,) = [r for r in lines if r.startswith(c.claim + "  ")]
        assert row.split()[-1] in ("model", "-") or "instead:" in row, row
        i = lines.index(row)
        block = " ".join(x.strip() for x in lines[i + 1 : i + 8])
        assert "hypotheses: " in block and "reading: " in block and "tests: " in block, c.claim
    (rollouts,) = [r for r in lines if r.startswith("Proposition 4.1 (corrected, rollouts)  ")]
    assert "instead: fresh tanh MLP" in rollouts
    assert "The model given was not used everywhere:" in out
    (lemma,) = [r for r in lines if r.startswith("Lemma 3.2 (gradient)  ")]
    assert lemma.rstrip().endswith("model")
    (thm,) = [r for r in lines if r.startswith("Theorem 3.3 (eq. 2.4)  ")]
    assert thm.rstrip().endswith("-")


def test_verify_table_wraps_to_the_width(sac_zip):
    report = verify(quick=True, seed=0, checks=("theorem33",))
    for width in (60, 100):
        text = report.to_table(width=width)
        body = [ln for ln in text.splitlines() if ln.startswith("    ")]
        assert body and max(len(ln) for ln in body) <= width
    fresh = report.to_table(width=100)
    assert "The model given" not in fresh  # no model given: nothing to report


class _Broken(torch.nn.Module):
    """A critic whose every call fails (the checks that call it report an error)."""

    def __init__(self):
        super().__init__()
        self.layer = torch.nn.Linear(4, 1)

    def forward(self, obs, actions):
        raise RuntimeError("broken critic")


class _NaNCritic(torch.nn.Module):
    """A critic of finite weights whose values are NaN."""

    def __init__(self):
        super().__init__()
        self.layer = torch.nn.Linear(4, 1)

    def forward(self, obs, actions):
        return self.layer(torch.cat([obs, actions], -1)).squeeze(-1) * float("nan")


def test_a_check_that_raises_is_named_as_failed():
    report = verify(_Broken(), quick=True, seed=0, checks=("lemma32",))
    assert failed_checks(report) == ["Lemma 3.2"]
    assert failed_checks(verify(quick=True, seed=0, checks=("lemma32",))) == []


def test_a_critic_with_non_finite_values_is_refused_not_judged():
    with pytest.raises(ValueError, match="non-finite values"):
        verify(_NaNCritic(), quick=True, seed=0, checks=("lemma32",))
