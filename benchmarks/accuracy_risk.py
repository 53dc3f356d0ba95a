"""Accuracy of the curvature estimators against closed forms and a Monte-Carlo reference.

One hidden layer: ``Q(s, a) = w2 . relu(W [s; a] + b) + b2`` smoothed in the action with a
Gaussian of std ``eps`` has, per unit with ``u = W_i [s; a] + b_i`` and ``s_i = eps ||W_i,a||``,
the closed form ``grad = sum_i w2_i Phi(u/s_i) W_i,a`` and
``hess = sum_i w2_i phi(u/s_i)/s_i W_i,a W_i,a^T``. Every estimator of the risk core is
compared with it at the same ``eps``: the softplus surrogate (deterministic) and the
first-order Stein estimator at n = 4, 16, 64 antithetic pairs.

Two hidden layers: no closed form; the reference is first-order Stein with 4096 pairs.

Run: ``python benchmarks/accuracy_risk.py``. Prints markdown tables.
"""

from __future__ import annotations

import argparse

import torch
from torch import nn

from gdc_wrappers.config import GDCConfig
from gdc_wrappers.core.risk import geometric_risk

C = 0.5  # curvature weight of the kappa column (Table 10)


def one_layer(ds: int, da: int, hidden: int, seed: int) -> nn.Sequential:
    torch.manual_seed(seed)
    net = nn.Sequential(nn.Linear(ds + da, hidden), nn.ReLU(), nn.Linear(hidden, 1)).double()
    with torch.no_grad():
        net[0].bias.mul_(0.3)
    return net


def closed_form(net: nn.Sequential, s: torch.Tensor, a: torch.Tensor, eps: float):
    lin1, lin2 = net[0], net[2]
    ds = s.shape[1]
    W, b, w2 = lin1.weight, lin1.bias, lin2.weight[0]
    wa = W[:, ds:]
    scale = eps * wa.norm(dim=1)
    z = (torch.cat([s, a], 1) @ W.T + b) / scale
    normal = torch.distributions.Normal(0.0, 1.0)
    grad = (normal.cdf(z) * w2) @ wa
    dens = torch.exp(normal.log_prob(z)) / scale * w2
    hess = torch.einsum("hd,bh,he->bde", wa, dens, wa)
    lam = torch.linalg.eigvalsh(hess)[:, 0]
    return grad.norm(dim=1), lam


def estimate(net, s, a, cfg):
    q = lambda o, x: net(torch.cat([o, x], 1))  # noqa: E731
    est = geometric_risk(q, s, a, cfg, generator=torch.Generator().manual_seed(1))
    return est.grad_norm, est.lambda_min + cfg.delta


def kappa(g, lam):
    return g + C * torch.clamp(-lam, min=0.0)


def row(name, g, lam, g0, lam0):
    k, k0 = kappa(g, lam), kappa(g0, lam0)
    rel_g = ((g - g0) / g0.abs().clamp(min=1e-12)).abs()
    rel_k = ((k - k0) / k0.abs().clamp(min=1e-12)).abs()
    return (
        f"| {name} | {rel_g.median():.3f} | {(lam - lam0).mean():+.4f} | "
        f"{(lam - lam0).abs().median():.4f} | {rel_k.median():.3f} | {rel_k.quantile(0.9):.3f} | "
        f"{((k - k0) / k0).std():.3f} |"
    )


HEADER = (
    "| estimator | grad-norm rel. err. (median) | lambda_min bias (mean) | "
    "lambda_min abs. err. (median) | kappa rel. err. (median) | kappa rel. err. (p90) | "
    "kappa rel. std |\n|---|---|---|---|---|---|---|"
)


def estimators(eps: float):
    base = dict(c=C, eps=eps, eps_scale="absolute", delta=0.0, curvature_method="exact")
    yield "softplus surrogate", GDCConfig(mollifier="softplus", **base)
    for n in (4, 16, 64):
        yield f"Stein first order, n={n}", GDCConfig(mollifier="gaussian", n_samples=n, **base)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batch", type=int, default=2000)
    parser.add_argument("--eps", type=float, default=0.05)
    args = parser.parse_args()
    torch.set_num_threads(1)
    eps = args.eps
    for da in (2, 6):
        net = one_layer(8, da, 64, seed=da)
        gen = torch.Generator().manual_seed(0)
        s = torch.randn(args.batch, 8, generator=gen, dtype=torch.float64)
        a = torch.rand(args.batch, da, generator=gen, dtype=torch.float64) * 2 - 1
        with torch.no_grad():
            g0, lam0 = closed_form(net, s, a, eps)
        print(
            f"\n**One hidden layer (64 units), action dim {da}, eps = {eps}** "
            f"(median |lambda_min| {lam0.abs().median():.3f}; reference: closed form)\n"
        )
        print(HEADER)
        for name, cfg in estimators(eps):
            g, lam = estimate(net, s, a, cfg)
            print(row(name, g, lam, g0, lam0))
    for da in (2, 6):
        torch.manual_seed(10 + da)
        net = nn.Sequential(
            nn.Linear(8 + da, 64), nn.ReLU(), nn.Linear(64, 64), nn.ReLU(), nn.Linear(64, 1)
        ).double()
        gen = torch.Generator().manual_seed(0)
        b = max(200, args.batch // 10)
        s = torch.randn(b, 8, generator=gen, dtype=torch.float64)
        a = torch.rand(b, da, generator=gen, dtype=torch.float64) * 2 - 1
        ref = GDCConfig(
            mollifier="gaussian",
            n_samples=4096,
            c=C,
            eps=eps,
            eps_scale="absolute",
            delta=0.0,
            curvature_method="exact",
        )
        g0, lam0 = estimate(net, s, a, ref)
        print(
            f"\n**Two hidden layers (64, 64), action dim {da}, eps = {eps}** "
            f"(median |lambda_min| {lam0.abs().median():.3f}; reference: Stein n=4096)\n"
        )
        print(HEADER)
        for name, cfg in estimators(eps):
            g, lam = estimate(net, s, a, cfg)
            print(row(name, g, lam, g0, lam0))


if __name__ == "__main__":
    main()
