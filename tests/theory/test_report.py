"""``verify`` and THEORY.md: verdicts computed, witnesses re-checked, the committed file current."""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from gdc_theory.contraction import pair_ratio
from gdc_theory.estimator_risk import SineBump, estimator_sine_probe, sample_set_constants
from gdc_theory.render import render_theory
from gdc_theory.report import ClaimResult, decide, make_critic, verify
from gdc_wrappers.cli import verify as verify_cmd
from gdc_wrappers.config import GDCConfig

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def report():
    return verify(quick=True, seed=0)


def test_theory_md_is_rendered_from_the_quick_report(report):
    data = json.loads(report.to_json())
    assert (ROOT / "THEORY.md").read_text(encoding="utf-8") == render_theory(data), (
        "THEORY.md is stale: gdc verify --quick --json r.json && "
        "python -m gdc_theory.render r.json > THEORY.md"
    )


def test_theory_every_false_verdict_carries_a_witness_and_met_hypotheses(report):
    for c in report.claims:
        assert c.verdict != "error", (c.claim, c.numbers)
        assert (c.witness is not None) == (c.verdict == "false"), c.claim
        assert c.statement and c.hypotheses, c.claim


def test_theory_witnesses_recomputed(report):
    cl = {c.claim: c for c in report.claims}
    # Algorithm 1: rho < 1 recomputed, and the pair's ratio above 1
    w = cl["Theorem 3.3 (Algorithm 1)"].witness
    if w is not None:
        L = w["rho_discrete"]
        assert L < 1 and w["rho_continuum"] < 1 and max(w["ratios"]) > 1
    # the lag map: rho + b < 1, no sign change of T(x) - x
    w = cl["Theorem 3.3 (additive lag)"]
    rho, b = w.numbers["rho"], w.numbers["b"]
    assert rho + b < 1
    xs = np.linspace(-10, 10, 200001)
    res = rho * xs - 0.5 * b * np.where(xs >= 0, 1.0, -1.0) - xs
    assert (w.verdict == "false") == bool(np.all(res != 0))
    # static boundary: eq. 4.1's denominator is zero, d finite
    w = cl["Proposition 4.1 (printed)"].witness
    assert w["d"] == pytest.approx(math.sqrt(2 * w["model"]["dQ"] / w["model"]["lam"]))


def test_theory_first_order_stein_has_no_sup_norm_constant():
    # on a ReLU critic: the sup-norm ratio grows with omega, the C^1 ratio stays below the
    # sample-set constant (recomputed here from the directions the seed draws)
    critic = make_critic(2, 2, (16, 16), seed=1)
    rng = np.random.default_rng(1)
    obs = torch.as_tensor(rng.uniform(-1, 1, (32, 2)), dtype=torch.float32)
    act = torch.as_tensor(rng.uniform(-1, 1, (32, 2)), dtype=torch.float32)
    cfg = GDCConfig.preset("relu")
    p = estimator_sine_probe(critic, obs, act, cfg, [1e2, 1e3, 1e4], seed=2)
    assert p.sup_ratios[2] > 10 * p.sup_ratios[0]
    assert p.sup_ratios[2] > p.exact_constant
    u = torch.randn(
        32, cfg.n_samples, 2, generator=torch.Generator().manual_seed(2), dtype=torch.float64
    )
    c1 = float((1 + cfg.c * (u / cfg.eps).norm(dim=-1).mean(1)).max())
    assert sample_set_constants(cfg, 32, 2, seed=2)["C1_constant"] == pytest.approx(c1)
    assert max(p.C1_ratios) <= c1 * (1 + 1e-4)
    zo = GDCConfig.preset("relu", mollifier="gaussian_zero_order")
    pz = estimator_sine_probe(critic, obs, act, zo, [1e2, 1e3, 1e4], seed=2)
    assert max(pz.sup_ratios) <= sample_set_constants(zo, 32, 2, seed=2)["sup_constant"] * (
        1 + 1e-4
    )


def test_theory_sine_bump_changes_q_by_exactly_delta():
    base = make_critic(2, 2, (8,), seed=0)
    a = torch.linspace(-1, 1, 2001)[:, None].repeat(1, 2)
    o = torch.zeros(2001, 2)
    with torch.no_grad():
        diff = (SineBump(base, 1e-2, 50.0)(o, a) - base(o, a)).abs().max()
    assert float(diff) == pytest.approx(1e-2, rel=1e-3)


def test_theory_decide_and_bad_verdicts():
    assert decide(False, True) == "vacuous" and decide(True, False) == "false"
    with pytest.raises(ValueError, match="verdict"):
        ClaimResult("x", "y", "refuted")


def test_theory_failing_check_is_an_error_not_fatal():
    class Broken(torch.nn.Module):
        def forward(self, obs, actions):
            raise RuntimeError("critic exploded")

    rep = verify(Broken(), quick=True, checks=("margin", "theorem33"))
    by = {c.claim: c for c in rep.claims}
    assert (
        by["App. K margin"].verdict == "error"
        and "critic exploded" in by["App. K margin"].numbers["error"]
    )
    assert by["Theorem 3.3 (Algorithm 1)"].verdict == "false"


def test_theory_verify_command_writes_json(tmp_path, capsys):
    parser = argparse.ArgumentParser(prog="gdc")
    verify_cmd.add_parser(parser.add_subparsers(dest="command"))
    out = tmp_path / "r.json"
    args = parser.parse_args(["verify", "--quick", "--json", str(out)])
    assert verify_cmd.run(args) == 0
    data = json.loads(out.read_text())
    assert {c["verdict"] for c in data["claims"]} <= {"holds", "false", "vacuous", "not applicable"}
    assert "Theorem 3.3 (Algorithm 1)" in capsys.readouterr().out


def test_theory_package_imports_light_and_strategies_without_hypothesis():
    code = (
        "import sys; sys.modules['hypothesis'] = None\n"
        "import gdc_theory\n"
        "assert not any(m in sys.modules for m in ('torch', 'sympy', 'cvxpy'))\n"
        "f = gdc_theory.q_tables\n"
        "try:\n    f((2, 3))\nexcept ModuleNotFoundError as e:\n    print('needs', e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "needs" in out.stdout


def test_theory_package_exports_match_module_all():
    import importlib

    import gdc_theory

    for name, module in gdc_theory._LAZY.items():
        mod = importlib.import_module(module, "gdc_theory")
        assert name in mod.__all__ and getattr(gdc_theory, name) is getattr(mod, name)
    src = (ROOT / "gdc_theory" / "__init__.py").read_text()
    assert "gdc_wrappers._" not in src  # only public names of gdc_wrappers


def test_theory_tightness_pair_still_attains_certified_modulus():
    from gdc_theory.contraction import GDCOperator, tightness_pair

    grid = np.linspace(-1, 1, 41)
    P = np.zeros((2, 41, 2))
    P[0, :, 1] = P[1, :, 0] = 1.0
    op = GDCOperator(P, np.ones((2, 41)), 0.9, grid, k=1.0, c=1.0, eps=0.1)
    Q1, Q2, k0 = tightness_pair(op, 0, 20)
    op = GDCOperator(P, np.ones((2, 41)), 0.9, grid, k=1.0, c=1.0, eps=0.1, kappa0=k0)
    assert pair_ratio(op, Q1, Q2) == pytest.approx(op.certified_modulus(), rel=1e-6)
