"""``verify``, ``gdc verify`` and THEORY.md: verdicts computed, witnesses re-checked, the file current."""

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
from hypothesis import given, settings
from hypothesis import strategies as st
from torch.func import grad, hessian, vmap

from gdc_theory.claims import theorem33
from gdc_theory.claims.base import CheckInputs
from gdc_theory.claims.estimator import first_order_sup_verdict
from gdc_theory.claims.lemma31 import no_mollifier_verdict
from gdc_theory.claims.lemma32 import hessian_verdict
from gdc_theory.claims.margin import margin_verdict
from gdc_theory.claims.prop41 import calibrated_margin_verdict, printed_verdict, rollouts_verdict
from gdc_theory.claims.theorem33 import (
    additive_lag_verdict,
    algorithm1_verdict,
    eq24_verdict,
    fixed_sigma_verdict,
    source_settings_verdict,
)
from gdc_theory.estimator_risk import SineBump, estimator_sine_probe, sample_set_constants
from gdc_theory.margin import contraction_margin
from gdc_theory.render import render_theory
from gdc_theory.report import ClaimResult, decide, make_critic, verify
from gdc_wrappers.cli import verify as verify_cmd
from gdc_wrappers.config import GDCConfig

ROOT = Path(__file__).resolve().parents[2]
MUTATION = "results/benchmarks/mutate_theory.json"  # python benchmarks/mutate_theory.py --json


def _continuum_L_by_quadrature(eps, c):
    """int |phi_eps' + c phi_eps''| = int |c x^2 - eps x - c| phi(x) dx / eps^2, by quadrature."""
    from scipy.integrate import quad

    def phi(x):
        return math.exp(-0.5 * x * x) / math.sqrt(2 * math.pi)

    roots = sorted(np.roots([c, -eps, -c]).real)
    val = quad(lambda x: abs(c * x * x - eps * x - c) * phi(x), -14, 14, points=roots, limit=400)
    return val[0] / eps**2


@pytest.fixture(scope="module")
def report():
    return verify(quick=True, seed=0)


def test_theory_md_is_rendered_from_the_quick_report(report):
    data = json.loads(report.to_json())
    mutation = json.loads((ROOT / MUTATION).read_text(encoding="utf-8"))
    assert (ROOT / "THEORY.md").read_text(encoding="utf-8") == render_theory(data, mutation), (
        "THEORY.md is stale: gdc verify --quick --json r.json && "
        f"python -m gdc_theory.render r.json {MUTATION} > THEORY.md"
    )


def test_theory_every_false_verdict_carries_a_witness_and_met_hypotheses(report):
    for c in report.claims:
        assert c.verdict != "error", (c.claim, c.numbers)
        assert (c.witness is not None) == (c.verdict == "false"), c.claim
        assert c.statement and c.hypotheses, c.claim


def test_theory_witnesses_recomputed(report):
    cl = {c.claim: c for c in report.claims}
    # Algorithm 1: (3.2) recomputed with the continuum constant by quadrature, ratio above 1
    a1 = cl["Theorem 3.3 (Algorithm 1)"]
    w = a1.witness
    assert (a1.verdict == "false") == (w is not None)
    if w is not None:
        L_quad = _continuum_L_by_quadrature(w["eps"], w["c"])
        rho = w["gamma"] + w["k"] / 4 * L_quad * w["R_inf"]
        assert w["rho_continuum"] == pytest.approx(rho, rel=1e-6)
        assert rho < 1 and w["rho_discrete"] < 1 and max(w["ratios"]) > 1
        assert w["sup_norms"] == pytest.approx(w["deltas"], rel=1e-12)
        # the verdict, by the report's own rule, from the recomputed hypothesis
        hypothesis = rho < 1 and w["rho_discrete"] < 1
        assert algorithm1_verdict(hypothesis, w["sup_norms"], w["deltas"], max(w["ratios"])) == (
            a1.verdict
        )
    # the lag map: rho + b < 1, |T x - T y| <= rho |x - y| + b, no sign change of T(x) - x
    w = cl["Theorem 3.3 proof, E.3 (additive lag)"]
    rho, b = w.numbers["rho"], w.numbers["b"]
    assert rho + b < 1
    xs = np.linspace(-10, 10, 200001)
    T = rho * xs - 0.5 * b * np.where(xs >= 0, 1.0, -1.0)
    res = T - xs
    bounded = bool(np.all(np.abs(np.diff(T)) <= rho * np.diff(xs) + b))
    assert w.verdict == additive_lag_verdict(
        rho + b < 1 and bounded, has_fixed_point=not np.all(res != 0)
    )
    assert w.verdict == "false"
    # static boundary: eq. 4.1's denominator is zero, d finite
    w = cl["Proposition 4.1 (printed)"].witness
    m = w["model"]
    assert m["V_max"] == 0 and m["eps_p"] == 0 and m["dQ"] > 0  # every term has a zero factor
    assert w["d"] == pytest.approx(math.sqrt(2 * m["dQ"] / m["lam"]))
    assert all(math.isinf(r["printed_rhs"]) for r in w["rows"])
    violated = all(w["d"] ** 2 < r["printed_rhs"] for r in w["rows"])
    assert printed_verdict(True, violated) == cl["Proposition 4.1 (printed)"].verdict == "false"
    # Lemma 3.1 without a mollifier: kappa(delta sin(omega a)) / delta against its closed form
    # omega sqrt(1 + c^2 omega^2) (the max of omega |cos| + c omega^2 max(0, sin))
    c = report.settings["config"]["c"]
    nm = cl["Theorem 3.3 premise (no mollifier)"]
    closed = [w_ * math.sqrt(1 + c * c * w_ * w_) for w_ in nm.numbers["omegas"]]
    for ratio, exact in zip(nm.numbers["ratios"], closed, strict=True):
        assert 0.99 * exact <= ratio <= exact * (1 + 1e-12)
    assert (nm.verdict == "false") == (c > 0)  # c omega^2 is unbounded in omega
    assert nm.verdict == no_mollifier_verdict(c, nm.numbers["omegas"], closed)


def test_theory_lemma32_hessian_witness_against_recomputed_norms(report):
    # the printed form C (prod ||W(t)||_2)^2, with the spectral norms of the critic verify
    # builds (quick: [4, 32, 32, 1], seed 0; first layer on the action columns) from torch
    c = report["Lemma 3.2 (Hessian)"]
    net = make_critic(2, 2, (32, 32), seed=0).net
    linears = [m for m in net if isinstance(m, torch.nn.Linear)]
    norms = [float(torch.linalg.matrix_norm(m.weight.detach().double(), ord=2)) for m in linears]
    norms[0] = float(torch.linalg.matrix_norm(linears[0].weight.detach().double()[:, 2:], ord=2))
    P2 = math.prod(norms) ** 2
    rows = c.witness["rows"] if c.witness is not None else []
    assert (c.verdict == "false") == bool(rows)
    for r in rows:
        assert r["printed_bound_at_t"] == pytest.approx(r["C"] * r["t"] ** 2 * P2, rel=1e-6)
        assert r["sampled_at_t"] > r["C"] * r["t"] ** 2 * P2
    # the verdict from rows whose violation is decided here, against the recomputed bound
    recomputed = [{"violated": r["sampled_at_t"] > r["C"] * r["t"] ** 2 * P2} for r in rows]
    lip_at_1 = c.numbers["sampled_hessian_lipschitz_at_t1"]
    assert hessian_verdict(lip_at_1, recomputed) == c.verdict


def test_theory_estimator_sup_norm_verdict_follows_from_its_numbers(report):
    # first-order Stein, sup norm: "false" exactly when the sine-bump ratio, taken in
    # increasing omega, keeps growing and ends above the exact mollifier's constant
    c = report["Lemma 3.1 (first-order Stein, sup norm)"]
    n = c.numbers
    # the constant recomputed: sqrt(2/pi)/eps + c 4 phi(1)/eps^2 at the run's bandwidth
    cc = report.settings["config"]["c"]
    phi1 = math.exp(-0.5) / math.sqrt(2 * math.pi)
    exact = math.sqrt(2 / math.pi) / n["eps_abs"] + cc * 4 * phi1 / n["eps_abs"] ** 2
    assert n["exact_mollifier_constant"] == pytest.approx(exact, rel=1e-12)
    assert n["omegas"][0] == pytest.approx(math.sqrt(2) / n["eps_abs"])
    in_scope = n["scope"] == "exact smallest eigenvalue of the sampled Hessian, l2 gradient norm"
    verdict = first_order_sup_verdict(in_scope, n["omegas"], n["sup_ratios"], exact)
    assert c.verdict == verdict, (n["omegas"], n["sup_ratios"], c.verdict)
    assert first_order_sup_verdict(True, [1.0, 2.0, 3.0], [5.0, 6.0, 4.0], 1.0) == "holds"
    assert first_order_sup_verdict(True, [3.0, 1.0, 2.0], [7.0, 5.0, 6.0], 1.0) == "false"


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


def test_theory_zero_order_constant_rederived_from_the_samples():
    # mean_i ||u~_i|| + 2 c mean_i ||u~_i u~_i^T - diag(1/sigma^2)||_2, u~ = u / sigma, from the
    # directions the seed draws, recomputed here with numpy (eigenvalues, not matrix_norm)
    for seed, eps, c in ((2, 0.05, 0.5), (5, 0.2, 1.0)):
        cfg = GDCConfig.preset(
            "relu", mollifier="gaussian_zero_order", eps=eps, eps_scale="absolute", c=c
        )
        u = torch.randn(
            16, cfg.n_samples, 3, generator=torch.Generator().manual_seed(seed), dtype=torch.float64
        ).numpy()
        ut = u / eps
        grad_part = np.linalg.norm(ut, axis=-1).mean(axis=1)
        mats = ut[..., :, None] * ut[..., None, :] - np.eye(3) / eps**2
        op = np.abs(np.linalg.eigvalsh(mats)).max(axis=-1)
        expect = float((grad_part + 2 * c * op.mean(axis=1)).max())
        got = sample_set_constants(cfg, 16, 3, seed=seed)["sup_constant"]
        assert got == pytest.approx(expect, rel=1e-12)


def test_theory_sine_bump_changes_q_by_exactly_delta():
    base = make_critic(2, 2, (8,), seed=0)
    a = torch.linspace(-1, 1, 2001)[:, None].repeat(1, 2)
    o = torch.zeros(2001, 2)
    with torch.no_grad():
        diff = (SineBump(base, 1e-2, 50.0)(o, a) - base(o, a)).abs().max()
    assert float(diff) == pytest.approx(1e-2, rel=1e-3)


def test_theory_report_json_and_table(report):
    def no_constants(token):
        raise AssertionError(f"non-standard JSON constant {token}")

    data = json.loads(report.to_json(), parse_constant=no_constants)
    assert [c["claim"] for c in data["claims"]] == [c.claim for c in report.claims]
    assert [c["verdict"] for c in data["claims"]] == [c.verdict for c in report.claims]
    # a non-finite number becomes a string (eq. 4.1 on a static boundary is +inf)
    printed = report["Proposition 4.1 (printed)"]
    assert math.isinf(printed.numbers["static_boundary_printed_rhs"])
    by = {c["claim"]: c for c in data["claims"]}
    assert by["Proposition 4.1 (printed)"]["numbers"]["static_boundary_printed_rhs"] == "inf"
    rows = report.to_table().splitlines()
    for c in report.claims:
        (row,) = [r for r in rows if r.startswith(c.claim + "  ")]
        assert row[len(c.claim) :].strip().startswith(c.verdict + "  ")
    with pytest.raises(KeyError, match=r"Lemma 9\.9"):
        report["Lemma 9.9"]


def test_theory_the_discount_is_an_input_of_the_checks(report):
    # App. K's logged margin, recomputed: 1 - (gamma + k/4 L ||R||_inf + C_tau tau), gamma = 0.99
    m = report["App. K margin"].numbers
    k = report.settings["config"]["k"]
    assert m["perturbation_margin"] == pytest.approx(
        1.0 - (0.99 + k / 4 * m["perturbation_L"] * m["R_inf"]), rel=1e-12
    )
    assert report["Theorem 3.3 (source settings)"].numbers["gamma"] == 0.99
    # another discount reaches the operator, the verdict and the statement
    inputs = CheckInputs(
        critic=None,
        config=GDCConfig.preset("table10"),
        obs=None,
        actions=None,
        seed=0,
        quick=True,
        R_inf=1.0,
        dynamic_critic=None,
        dynamic_critic_kind="",
        dQ_min=1.0,
        gamma=0.95,
    )
    by = {c.claim: c for c in theorem33.check(inputs)}
    source, fixed = by["Theorem 3.3 (source settings)"], by["Theorem 3.3 (fixed sigma)"]
    assert "At gamma = 0.95, eps = 1e-3" in source.statement and source.numbers["gamma"] == 0.95
    assert fixed.numbers["constant_shift_ratio"] == pytest.approx(0.95, abs=1e-9)
    assert fixed.verdict == "holds" and fixed.numbers["gamma"] == 0.95


def test_theory_verdict_rules_at_their_edges():
    # a ratio above its bound by no more than its rounding refutes nothing; beyond it, it does
    assert source_settings_verdict(True, 1.0 + 5e-7, 1e-6) == "holds"
    assert source_settings_verdict(True, 1.0 + 2e-6, 1e-6) == "false"
    assert source_settings_verdict(False, 2.0, 0.0) == "vacuous"
    assert eq24_verdict(0.9, 0.9 + 5e-7, 1e-6) == "holds"
    assert eq24_verdict(0.9, 0.91, 1e-6) == "false" and eq24_verdict(1.0, 0.5, 0.0) == "vacuous"
    assert fixed_sigma_verdict(0.99, 0.99 + 5e-7, 1e-6, 0.99) == "holds"
    assert fixed_sigma_verdict(0.99, 0.99, 0.0, 0.98) == "false"  # gamma not attained
    assert algorithm1_verdict(True, [1e-3], [1e-3], 5.0) == "false"
    assert algorithm1_verdict(False, [1e-3], [1e-3], 5.0) == "vacuous"
    assert algorithm1_verdict(True, [1e-3], [1e-3], 0.5) == "holds"
    # a witness whose pair is not at its stated distance decides nothing: an error, not "holds"
    with pytest.raises(ValueError, match="witness is broken"):
        algorithm1_verdict(True, [1e-3, 2.5e-3], [1e-3, 2e-3], 5.0)
    assert rollouts_verdict(0, 0.0) == "not applicable" and rollouts_verdict(3, 1.0) == "holds"
    # coverage within two binomial standard errors (0.06 at alpha = 0.1, 100 episodes)
    assert calibrated_margin_verdict(0.1, 0.85, 0.1, 100) == "holds"
    assert calibrated_margin_verdict(0.1, 0.83, 0.1, 100) == "false"
    assert calibrated_margin_verdict(math.inf, 1.0, 0.1, 100) == "vacuous"
    assert margin_verdict(10.0, 10.0) == "holds" and margin_verdict(10.0, 10.1) == "false"


def test_theory_decide_and_bad_arguments():
    assert decide(False, True) == "vacuous" and decide(True, False) == "false"
    assert decide(True, True) == "holds" and decide(False, False) == "vacuous"
    with pytest.raises(ValueError, match="verdict"):
        ClaimResult("x", "y", "refuted")
    with pytest.raises(ValueError, match="unknown checks"):
        verify(checks=("lemma99",))
    with pytest.raises(TypeError, match="GDCConfig"):
        verify(config={"k": 1.0})


def test_theory_failing_check_is_an_error_not_fatal():
    class Broken(torch.nn.Module):
        def forward(self, obs, actions):
            raise RuntimeError("critic exploded")

    rep = verify(Broken(), quick=True, checks=("lemma32", "margin", "theorem33"))
    by = {c.claim: c for c in rep.claims}
    assert by["Lemma 3.2"].verdict == "error" and "error" in by["Lemma 3.2"].numbers
    assert (
        by["App. K margin"].verdict == "error"
        and "critic exploded" in by["App. K margin"].numbers["error"]
    )
    # the checks that do not use the critic still run
    assert by["Theorem 3.3 (Algorithm 1)"].verdict == "false"


def test_theory_app_k_witness_recomputed_by_autodiff():
    # without a mollifier kappa has exact derivatives: recompute the sine bump's change here
    cfg = GDCConfig.preset("table10", mollifier="none")
    c = verify(config=cfg, quick=True, seed=0, checks=("margin",))["App. K margin"]
    assert math.isinf(c.numbers["certified_L"])
    # the critic and batch of verify(quick=True, seed=0) on GDC/OptimalTrap-v0 (Box(-1, 1)^2)
    critic = make_critic(2, 2, (32, 32), seed=0)
    rng = np.random.default_rng(0)
    obs = torch.as_tensor(rng.uniform(-1, 1, size=(64, 2)), dtype=torch.float32)
    act = torch.as_tensor(rng.uniform(-1, 1, size=(64, 2)), dtype=torch.float32)

    def kappa(q):
        def one(a, o):
            return q(o[None], a[None]).reshape(())

        g = vmap(grad(one))(act, obs)
        lam = torch.linalg.eigvalsh(vmap(hessian(one))(act, obs))[:, 0]
        return g.norm(dim=-1) + cfg.c * torch.clamp(-(lam - cfg.delta), min=0)

    delta = 1e-4
    change = (kappa(SineBump(critic, delta, 100.0)) - kappa(critic)).detach().abs().max()
    ratio = float(change) / delta
    assert c.verdict == margin_verdict(c.numbers["perturbation_L"], ratio)
    assert c.witness is not None
    assert ratio == pytest.approx(c.witness["kappa_change_over_sup_norm"], rel=1e-3)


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
    assert m.certified_margin == pytest.approx(1 - (0.99 + cfg.k / 4 * m.certified_L))
    if mollifier == "none":
        assert math.isinf(m.certified_L) and math.isinf(m.exact_mollifier_L)
        return
    # the exact mollifier's constant, sqrt(2/pi)/eps + c 4 phi(1)/eps^2, reported beside
    phi1 = math.exp(-0.5) / math.sqrt(2 * math.pi)
    exact = math.sqrt(2 / math.pi) / eps + cfg.c * 4 * phi1 / eps**2
    assert m.exact_mollifier_L == pytest.approx(exact, rel=1e-9)
    if mollifier == "gaussian":  # no sup-norm constant exists: nothing is certified
        assert math.isinf(m.certified_L)
    else:  # the zero-order sample-set constant of the same samples, and a sine bump obeys it
        sup = sample_set_constants(cfg, 16, 2, seed=seed)["sup_constant"]
        assert m.certified_L == pytest.approx(sup, rel=1e-12)
        p = estimator_sine_probe(critic, obs, act, cfg, [math.sqrt(2) / eps, 1e3], seed=seed)
        assert max(p.sup_ratios) <= m.certified_L * (1 + 1e-4)


def test_theory_margin_never_certifies_the_exact_constant_for_first_order_stein():
    # the toolkit's own sine bump exceeds the exact mollifier's constant for the first-order
    # estimator, so the margin must not call that constant certified
    critic = make_critic(2, 2, (16, 16), seed=1)
    rng = np.random.default_rng(1)
    obs = torch.as_tensor(rng.uniform(-1, 1, (32, 2)), dtype=torch.float32)
    act = torch.as_tensor(rng.uniform(-1, 1, (32, 2)), dtype=torch.float32)
    cfg = GDCConfig.preset("relu")
    p = estimator_sine_probe(critic, obs, act, cfg, [1e4], seed=2)
    m = contraction_margin(critic, cfg, obs, act, 0.99, 1.0, n_perturbations=2, seed=2)
    assert p.sup_ratios[0] > m.exact_mollifier_L == pytest.approx(p.exact_constant)
    assert math.isinf(m.certified_L) and m.certified_margin == -math.inf


def _run_verify_command(argv):
    parser = argparse.ArgumentParser(prog="gdc")
    verify_cmd.add_parser(parser.add_subparsers(dest="command"))
    return verify_cmd.run(parser.parse_args(["verify", *argv]))


def test_theory_verify_command_writes_json(tmp_path, capsys, report):
    out = tmp_path / "r.json"
    assert _run_verify_command(["--quick", "--seed", "0", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["settings"]["quick"] is True and data["settings"]["seed"] == 0
    # the command runs the same report as verify(quick=True, seed=0)
    assert [(c["claim"], c["verdict"]) for c in data["claims"]] == [
        (c.claim, c.verdict) for c in report.claims
    ]
    assert {c["verdict"] for c in data["claims"]} <= {"holds", "false", "vacuous", "not applicable"}
    printed = capsys.readouterr().out
    for c in data["claims"]:
        assert any(line.startswith(c["claim"] + "  ") for line in printed.splitlines())


def test_theory_verify_command_loads_sb3_model(tmp_path, capsys):
    import gymnasium as gym
    from stable_baselines3 import SAC

    import gdc_envs  # noqa: F401

    model = SAC(
        "MlpPolicy", gym.make("GDC/OptimalTrap-v0"), policy_kwargs={"net_arch": [16, 16]}, seed=0
    )
    path = tmp_path / "sac.zip"
    model.save(path)
    out = tmp_path / "r.json"
    assert _run_verify_command(["--quick", "--model", str(path), "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["settings"]["critic"] == "the given MinCritic"
    assert data["settings"]["critic_given"] is True
    by = {c["claim"]: c for c in data["claims"]}
    # the critic-based rows name the model; the rollouts could not use it (2-D observations)
    for name in ("Lemma 3.2 (gradient)", "App. K margin", "Lemma 3.1 (softplus surrogate)"):
        assert by[name]["critic"] == "the given MinCritic", name
    assert by["Proposition 4.1 (corrected, rollouts)"]["critic"].startswith("fresh tanh MLP")
    assert by["Theorem 3.3 (eq. 2.4)"]["critic"] == ""
    # Lemma 3.2 (gradient) ran on the loaded twin critic's first head: its spectral-norm
    # product (first layer on the action columns, ReLU slopes 1) recomputed from the zip
    head = SAC.load(path, device="cpu").critic.q_networks[0]
    linears = [m for m in head if isinstance(m, torch.nn.Linear)]
    norms = [float(torch.linalg.matrix_norm(m.weight.detach().double(), ord=2)) for m in linears]
    norms[0] = float(torch.linalg.matrix_norm(linears[0].weight.detach().double()[:, 2:], ord=2))
    lemma = by["Lemma 3.2 (gradient)"]
    assert lemma["numbers"]["spectral_norm_product"] == pytest.approx(math.prod(norms), rel=1e-5)
    # sampled lower bound <= LipSDP certificate <= product: a theorem, so "holds"
    assert lemma["verdict"] == "holds"
    printed = capsys.readouterr().out
    assert any(line.startswith("Lemma 3.2 (gradient)  ") for line in printed.splitlines())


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
    for module in set(gdc_theory._LAZY.values()):  # and every public name is exported
        mod = importlib.import_module(module, "gdc_theory")
        assert set(mod.__all__) <= set(gdc_theory._LAZY), module
    src = (ROOT / "gdc_theory" / "__init__.py").read_text()
    assert "gdc_wrappers._" not in src  # only public names of gdc_wrappers


def test_theory_every_row_states_what_it_tests_and_its_reading(report):
    from gdc_theory.claims.base import KINDS

    for c in report.claims:
        assert c.kind in KINDS and c.reading, c.claim
    kinds = {c.claim: c.kind for c in report.claims}
    # a premise the source never states, a proof step, and the project's own estimators
    assert kinds["Theorem 3.3 premise (no mollifier)"] == "premise"
    assert kinds["Theorem 3.3 proof, E.3 (additive lag)"] == "proof step"
    for name in kinds:
        if "Stein" in name or "softplus" in name or "calibrated" in name:
            assert kinds[name] == "project", name
    # where two readings are natural, each has its row and names the other
    assert "Lemma 3.2 (Hessian, prod >= 1)" in report["Lemma 3.2 (Hessian)"].reading
    assert "Theorem 3.3 (Algorithm 1, literal)" in report["Theorem 3.3 (Algorithm 1)"].reading
    assert "not Theorem 3.3" in report["Theorem 3.3 proof, E.3 (additive lag)"].notes


def test_theory_algorithm1_read_literally_is_vacuous(report):
    # the literal reading needs L_kappa of the unmollified kappa; the sine ratios reach the
    # closed form omega sqrt(1 + c^2 omega^2), unbounded, so (3.2) cannot be met
    from gdc_theory.claims.theorem33 import algorithm1_literal_verdict

    c = report["Theorem 3.3 (Algorithm 1, literal)"]
    cc = c.numbers["c"]
    for w, ratio in zip(c.numbers["omegas"], c.numbers["kappa_change_over_sup_norm"], strict=True):
        exact = w * math.sqrt(1 + cc * cc * w * w)
        assert 0.99 * exact <= ratio <= exact * (1 + 1e-12)
    premise = no_mollifier_verdict(cc, c.numbers["omegas"], c.numbers["kappa_change_over_sup_norm"])
    assert c.verdict == algorithm1_literal_verdict(premise) == "vacuous"
    assert premise == report["Theorem 3.3 premise (no mollifier)"].verdict == "false"
    assert c.witness is None  # nothing is refuted


def test_theory_lemma32_hessian_holds_for_large_weights(report):
    # rows at t >= 1: the product scales with t, the proven bound is 4/sqrt(2 pi e) prod/eps^2,
    # the sampled value scales with t too (fixed samples) and stays under it
    from gdc_theory.claims.lemma32 import hessian_scale_verdict

    c = report["Lemma 3.2 (Hessian, prod >= 1)"]
    rows, eps = c.numbers["rows"], c.numbers["eps"]
    sharp = 4 / math.sqrt(2 * math.pi * math.e)
    p1, s1 = rows[0]["prod"], rows[0]["sampled"]
    assert rows[0]["t"] == 1.0 and p1 >= 1.0
    assert s1 == pytest.approx(
        report["Lemma 3.2 (Hessian)"].numbers["sampled_hessian_lipschitz_at_t1"]
    )
    for r in rows:
        assert r["prod"] == pytest.approx(r["t"] * p1, rel=1e-9)
        assert r["sampled"] == pytest.approx(r["t"] * s1, rel=1e-6)
        assert r["proven_bound"] == pytest.approx(sharp * r["prod"] / eps**2, rel=1e-9)
        assert r["sampled"] <= r["proven_bound"] <= r["bound"] * (1 + 1e-12)
        assert r["bound"] == pytest.approx(sharp * r["prod"] ** 2 / eps**2, rel=1e-9)
    assert c.verdict == hessian_scale_verdict(True, rows) == "holds"
    small = [{**r, "prod": 0.5} for r in rows]
    assert hessian_scale_verdict(True, small) == "vacuous"
    assert hessian_scale_verdict(False, rows) == "not applicable"
    assert hessian_scale_verdict(True, [{"prod": 2.0, "sampled": 5.0, "bound": 4.0}]) == "false"


def test_theory_softplus_surrogate_is_not_sup_norm_lipschitz(report):
    # |kappa(Q + delta sin(omega a_0)) - kappa(Q)| / delta lies in [c omega^2 / 2, omega + c omega^2]
    # (Weyl and the triangle inequality give the upper end; the lower end is the verdict's rule)
    from gdc_theory.claims.estimator import softplus_surrogate_verdict

    c = report["Lemma 3.1 (softplus surrogate)"]
    cc, ws, rs = c.numbers["c"], c.numbers["omegas"], c.numbers["sup_ratios"]
    assert rs[-1] >= 0.5 * cc * ws[-1] ** 2
    for w, r in zip(ws, rs, strict=True):
        assert r <= (w + cc * w * w) * (1 + 1e-4)
    assert c.verdict == softplus_surrogate_verdict(True, cc, ws, rs) == "false"
    assert c.witness["kappa_change_over_sup_norm"] == rs
    assert softplus_surrogate_verdict(False, cc, ws, rs) == "not applicable"
