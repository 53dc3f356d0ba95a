"""The ``verify`` report and ``gdc verify``: verdicts, witnesses re-evaluated, robustness."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch.func import grad, hessian, vmap

from gdc_theory.contraction import contraction_margin
from gdc_theory.report import ClaimResult, SineBump, make_critic, verify
from gdc_wrappers.cli import verify as verify_cmd
from gdc_wrappers.config import GDCConfig


@pytest.fixture(scope="module")
def report():
    return verify(quick=True, seed=0)


def _claims(report):
    return {c.claim: c for c in report.claims}


def test_theory_verify_covers_every_claim_with_expected_verdicts(report):
    verdicts = {c.claim: c.verdict for c in report.claims}
    assert verdicts == {
        "Lemma 3.1 (no mollifier)": "refuted",
        "Lemma 3.1 (mollified)": "holds",
        "Lemma 3.2 (gradient)": "holds",
        "Lemma 3.2 (Hessian)": "refuted",
        "Theorem 3.3 (printed)": "refuted",
        "Theorem 3.3 (fixed sigma)": "holds",
        "Theorem 3.3 (additive lag)": "refuted",
        "Theorem 3.3 (inexact iteration)": "holds",
        "Proposition 4.1 (printed)": "refuted",
        "Proposition 4.1 (corrected)": "holds",
        "App. K margin": "refuted",
    }
    for c in report.claims:
        assert (c.witness is not None) == (c.verdict == "refuted"), c.claim


def test_theory_verify_witnesses_really_violate(report):
    cl = _claims(report)
    # Lemma 3.1: kappa(1e-6 sin(1000 a)) changes by >= c omega^2 times the sup-norm change
    w = cl["Lemma 3.1 (no mollifier)"].witness
    assert w["kappa_change_over_sup_norm"] >= 0.5 * 1000.0**2 * 0.999
    # Theorem 3.3: expansion, beyond floating-point uncertainty
    w = cl["Theorem 3.3 (printed)"].witness
    assert w["ratio"] - w["rounding"] > 1.0
    assert cl["Theorem 3.3 (printed)"].numbers["printed_rho_at_tau0"] > 1.0
    # Lemma 3.2: calibrated printed bound below the sampled constant at t = 0.1
    w = cl["Lemma 3.2 (Hessian)"].witness
    assert w["printed_bound_at_t"] < w["sampled_constant_at_t"]
    # Proposition 4.1: recompute d and eq. 4.1 from the witness model's parameters
    m = cl["Proposition 4.1 (printed)"].witness["model"]
    r = (-m["slope"] + math.sqrt(m["slope"] ** 2 + 2 * m["lam"] * m["dQ"])) / m["lam"]
    d = r - m["velocity"] * m["tau_a"] - m["pos_error"]
    rhs = (
        2
        * (m["dQ"] + m["dQ_error"] - m["eta"])
        / (
            m["gamma"] * abs(m["velocity"])
            + m["lam"] * m["eps_p"]
            + m["C_tau_a"] * m["V_max"] * m["tau_a"]
        )
    )
    assert d > 0 and d * d < rhs
    mono = cl["Proposition 4.1 (printed)"].numbers["monotonicity"]
    assert mono["printed_rhs_fast"] < mono["printed_rhs_slow"]


def test_theory_verify_app_k_witness_recomputed_by_autodiff(report):
    c = _claims(report)["App. K margin"]
    assert c.numbers["certified_le_perturbation"]
    # the default critic and batch of verify(quick=True, seed=0), rebuilt here
    critic = make_critic(2, 2, (32, 32), seed=0)
    rng = np.random.default_rng(0)
    obs = torch.as_tensor(rng.uniform(-1, 1, size=(64, 2)), dtype=torch.float32)
    act = torch.as_tensor(rng.uniform(-1, 1, size=(64, 2)), dtype=torch.float32)
    cfg = GDCConfig.preset("table10")

    def kappa(q):
        def one(a, o):
            return q(o[None], a[None]).reshape(())

        g = vmap(grad(one))(act, obs)
        lam = torch.linalg.eigvalsh(vmap(hessian(one))(act, obs))[:, 0]
        return g.norm(dim=-1) + cfg.c * torch.clamp(-(lam - cfg.delta), min=0)

    ratio = (
        float((kappa(SineBump(critic, 1e-4, 100.0)) - kappa(critic)).detach().abs().max()) / 1e-4
    )
    assert ratio > c.numbers["perturbation_L"]
    assert ratio == pytest.approx(c.witness["kappa_change_over_sup_norm"], rel=1e-3)


def test_theory_verify_json_and_table(report):
    data = json.loads(report.to_json())
    assert [c["claim"] for c in data["claims"]] == [c.claim for c in report.claims]
    assert "inf" in json.dumps(data)  # non-finite numbers are strings, the JSON stays standard
    table = report.to_table()
    for c in report.claims:
        assert c.claim in table
    assert report["Theorem 3.3 (printed)"].verdict == "refuted"
    with pytest.raises(KeyError):
        report["Lemma 9.9"]


def test_theory_verify_failing_check_is_inconclusive_not_fatal():
    class Broken(torch.nn.Module):
        def forward(self, obs, actions):
            raise RuntimeError("critic exploded")

    rep = verify(Broken(), quick=True, checks=("lemma32", "margin", "theorem33"))
    by = {c.claim: c for c in rep.claims}
    assert by["Lemma 3.2"].verdict == "inconclusive" and "error" in by["Lemma 3.2"].numbers
    assert by["App. K margin"].verdict == "inconclusive"
    assert "critic exploded" in by["App. K margin"].numbers["error"]
    assert by["Theorem 3.3 (printed)"].verdict == "refuted"


def test_theory_verify_rejects_bad_arguments():
    with pytest.raises(ValueError, match="unknown checks"):
        verify(checks=("lemma99",))
    with pytest.raises(ValueError, match="verdict"):
        ClaimResult("x", "y", "maybe")


@settings(max_examples=6)
@given(
    st.integers(0, 1000),
    st.sampled_from(["none", "gaussian", "gaussian_zero_order"]),
    st.floats(0.05, 0.3),
)
def test_theory_certified_margin_never_above_perturbation_margin(seed, mollifier, eps):
    critic = make_critic(2, 2, (16, 16), activation="tanh", seed=seed)
    cfg = GDCConfig.preset(
        "table10", mollifier=mollifier, eps=eps, eps_scale="absolute", n_samples=4
    )
    rng = np.random.default_rng(seed)
    obs = torch.as_tensor(rng.uniform(-1, 1, size=(16, 2)), dtype=torch.float32)
    act = torch.as_tensor(rng.uniform(-1, 1, size=(16, 2)), dtype=torch.float32)
    m = contraction_margin(critic, cfg, obs, act, 0.99, 1.0, n_perturbations=3, seed=seed)
    assert m.certified_L >= m.perturbation_L
    assert m.certified_margin <= m.perturbation_margin
    if mollifier == "none":
        assert math.isinf(m.certified_L)


def _parse(argv):
    parser = argparse.ArgumentParser(prog="gdc")
    sub = parser.add_subparsers(dest="command")
    verify_cmd.add_parser(sub)
    return parser.parse_args(argv)


def test_theory_verify_command_prints_table_and_writes_json(tmp_path, capsys):
    out = tmp_path / "report.json"
    assert verify_cmd.run(_parse(["verify", "--quick", "--seed", "0", "--json", str(out)])) == 0
    printed = capsys.readouterr().out
    assert "Theorem 3.3 (printed)" in printed and "refuted" in printed
    data = json.loads(out.read_text())
    assert len(data["claims"]) == 11


def test_theory_verify_command_loads_sb3_model(tmp_path, capsys):
    import gymnasium as gym
    from stable_baselines3 import SAC

    import gdc_envs  # noqa: F401

    model = SAC(
        "MlpPolicy", gym.make("GDC/OptimalTrap-v0"), policy_kwargs={"net_arch": [16, 16]}, seed=0
    )
    path = tmp_path / "sac.zip"
    model.save(path)
    assert verify_cmd.run(_parse(["verify", "--quick", "--model", str(path)])) == 0
    printed = capsys.readouterr().out
    row = next(line for line in printed.splitlines() if line.startswith("Lemma 3.2 (gradient)"))
    assert "holds" in row  # bounds ordering on the loaded twin critic's first head


def test_theory_package_exports_match_module_all():
    import importlib
    import subprocess
    import sys

    import gdc_theory

    for name, module in gdc_theory._LAZY.items():
        mod = importlib.import_module(module, "gdc_theory")
        assert name in mod.__all__, (name, module)
        assert getattr(gdc_theory, name) is getattr(mod, name)
    for module in set(gdc_theory._LAZY.values()):
        mod = importlib.import_module(module, "gdc_theory")
        assert set(mod.__all__) <= set(gdc_theory._LAZY), module
    code = (
        "import sys, gdc_theory; print(any(m in sys.modules for m in ('torch', 'sympy', 'cvxpy')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"  # the package import stays light
