"""Cost of the batched risk metric relative to one critic forward+backward.

Prints, for a batch of 256 and the source's critic ``[obs + act, 256, 256, 1]``
with ReLU (obs dim 17, the size of HalfCheetah's observation), the median time
of :func:`gdc_wrappers.core.risk.geometric_risk` divided by the median time of one
critic forward+backward on the same batch (measured in the same run):

* action dim 2 (exact Hessian + ``eigvalsh``) and 17 (Lanczos, ``m = 8``),
* every estimator: ``mollifier="none"`` (exact autodiff: zero curvature for ReLU),
  ``"softplus"`` (the deterministic surrogate, the default for ReLU critics; closed form
  for MLP chains, full Hessian at any action dimension), and the Stein estimators
  ``"gaussian"`` (first order) and ``"gaussian_zero_order"`` at several ``n_samples``,
* the speed-up over a literal per-sample Python loop of the source's
  Algorithms 2-3 (one double-backward HVP per call, Lanczos per sample), timed on
  a subset of the batch and scaled to the full batch,
* for reference, the same batched Lanczos with forward-over-reverse HVPs
  (``jvp`` of ``grad``), which re-runs forward and backward for every product.

Two denominators are printed: ``f+b`` is a forward pass plus ``loss.backward()``
into the parameters *and* the actions (a critic update that also needs the
action gradient), ``f+b(a)`` a forward pass plus the action gradient only.

Usage::

    python benchmarks/bench_risk.py            # full table
    python benchmarks/bench_risk.py --quick    # fewer repeats and sample counts
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from torch import nn

from gdc_wrappers.config import GDCConfig
from gdc_wrappers.core.lanczos import lanczos_min_eig
from gdc_wrappers.core.risk import geometric_risk

__all__ = ["main"]


class Critic(nn.Module):
    """The source's critic: ``[obs + act, 256, 256, 1]`` with ReLU."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int = 256) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(obs_dim + act_dim, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, 1),
        )

    def forward(self, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([s, a], -1))


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def median_time(fn: Callable[[], object], repeats: int, device: torch.device) -> float:
    """Median wall time of ``fn`` over ``repeats`` runs (after one warm-up run)."""
    fn()
    _sync(device)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        _sync(device)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def forward_backward(critic: Critic, obs: torch.Tensor, act: torch.Tensor, params: bool) -> None:
    """One forward pass and one backward pass (into parameters and actions, or actions only)."""
    a = act.detach().requires_grad_(True)
    q = critic(obs, a).sum()
    if params:
        q.backward()
    else:
        torch.autograd.grad(q, a)


def paper_loop(critic: Critic, obs: torch.Tensor, act: torch.Tensor, steps: int) -> torch.Tensor:
    """Algorithms 2-3 as printed, one sample at a time (gradient norm + Lanczos)."""
    out = []
    gen = torch.Generator().manual_seed(0)
    for s, a0 in zip(obs, act, strict=True):
        s = s[None]

        def hvp(v: torch.Tensor, s: torch.Tensor = s, a0: torch.Tensor = a0) -> torch.Tensor:
            a = a0[None].clone().requires_grad_(True)  # Algorithm 2, line 1
            q = critic(s, a).sum()
            (g,) = torch.autograd.grad(q, a, create_graph=True)
            (h,) = torch.autograd.grad((g * v).sum(), a, allow_unused=True)
            return torch.zeros_like(v) if h is None else h[0]

        a = a0[None].clone().requires_grad_(True)
        (g,) = torch.autograd.grad(critic(s, a).sum(), a)
        d = a0.shape[0]
        v = torch.randn(d, generator=gen).to(a0)
        v = v / v.norm()
        v_prev = torch.zeros_like(v)
        beta = 0.0
        alphas, betas = [], []
        for _ in range(min(steps, d)):  # Algorithm 3
            w = hvp(v)
            alpha = float(w @ v)
            w = w - alpha * v - beta * v_prev
            beta = float(w.norm())
            alphas.append(alpha)
            if beta < 1e-8:
                break
            betas.append(beta)
            v_prev, v = v, w / beta
        k = len(alphas)
        tri = torch.diag(torch.tensor(alphas))
        if k > 1:
            off = torch.tensor(betas[: k - 1])
            tri = tri + torch.diag(off, 1) + torch.diag(off, -1)
        lam = torch.linalg.eigvalsh(tri)[0]
        out.append(g.norm() + torch.clamp(-lam, min=0))
    return torch.stack(out)


def fwd_over_rev_lanczos(critic: Critic, obs: torch.Tensor, act: torch.Tensor, steps: int) -> None:
    """Batched Lanczos with forward-over-reverse HVPs (jvp of grad) for comparison."""
    grad_fn = torch.func.grad(lambda a: critic(obs, a).sum())
    v0 = torch.randn(act.shape, generator=torch.Generator().manual_seed(0)).to(act)
    with torch.no_grad():
        lanczos_min_eig(lambda v: torch.func.jvp(grad_fn, (act,), (v,))[1], v0, steps)


@dataclass
class Timing:
    """Times of one case, each repeat run right after the two baselines (same machine load)."""

    case: list[float] = field(default_factory=list)
    fb: list[float] = field(default_factory=list)
    fba: list[float] = field(default_factory=list)

    @property
    def median_ms(self) -> float:
        return 1e3 * statistics.median(self.case)

    @property
    def median_ratio(self) -> float:
        """Median over repeats of ``time(case) / time(f+b)`` measured back to back."""
        return statistics.median(c / b for c, b in zip(self.case, self.fb, strict=True))

    @property
    def best_ratio(self) -> float:
        """``min time(case) / min time(f+b)``: the least load-sensitive figure."""
        return min(self.case) / min(self.fb)

    @property
    def best_ratio_action(self) -> float:
        return min(self.case) / min(self.fba)


def measure(
    fn: Callable[[], object],
    fb: Callable[[], object],
    fba: Callable[[], object],
    repeats: int,
    device: torch.device,
) -> Timing:
    """Run ``fb``, ``fba`` and ``fn`` alternately ``repeats`` times (after a warm-up)."""
    timing = Timing()
    for f in (fn, fb, fba):
        f()
    for _ in range(repeats):
        timing.fb.append(_once(fb, device))
        timing.fba.append(_once(fba, device))
        timing.case.append(_once(fn, device))
    return timing


def _once(fn: Callable[[], object], device: torch.device) -> float:
    _sync(device)
    start = time.perf_counter()
    fn()
    _sync(device)
    return time.perf_counter() - start


def _critic(obs_dim: int, act_dim: int, activation: str, device: torch.device) -> Critic:
    critic = Critic(obs_dim, act_dim).to(device)
    if activation == "tanh":
        critic.net[1] = nn.Tanh()
        critic.net[3] = nn.Tanh()
    return critic


def softplus_mac_ratio(obs_dim: int, act_dim: int, hidden: int = 256) -> float:
    """Multiply-accumulates of the softplus closed form over those of one f+b (per sample).

    The closed form (``surrogate.chain_derivatives``) on the critic
    ``[obs + act, hidden, hidden, 1]`` does: the critic's own forward (the parse, which also
    gives the values), the surrogate's forward, the second layer's action Jacobian (``d``
    columns pushed through the ``hidden x hidden`` layer), the backward of the output
    through that layer (the gradient), and the Hessian's ``d x d`` assembly per layer.
    One f+b is a forward plus a backward into parameters and inputs (about twice the
    forward). Elementwise work is left out, so the ratio is a floor for the time ratio.
    """
    d, h = act_dim, hidden
    forward = (obs_dim + d) * h + h * h + h
    closed_form = 2 * forward + d * h * h + h * h + 2 * h * d * d
    return closed_form / (3 * forward)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats and sample counts")
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--obs-dim", type=int, default=17)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (CPU)")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--loop-subset", type=int, default=16, help="samples timed in the loop")
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    repeats = 5 if args.quick else 25
    sample_counts = (4, 16) if args.quick else (4, 16, 64)
    sub = min(args.loop_subset, args.batch)
    torch.manual_seed(0)
    print(
        f"batch {args.batch}, critic [{args.obs_dim}+act, 256, 256, 1], device {device}, "
        f"threads {torch.get_num_threads()}, {repeats} repeats"
    )
    print("f+b = critic forward + loss.backward() into parameters and actions (a critic update);")
    print("f+b(a) = forward + gradient into the actions only. 'median' = median over repeats of")
    print("back-to-back ratios; 'best' = min time / min time (least sensitive to machine load).")
    print(f"The per-sample loop (Algorithms 2-3) is timed on {sub} samples and scaled.")
    header = (
        f"{'case':<46} {'ms':>9} {'x f+b':>7} {'x f+b':>7} {'x f+b(a)':>9} {'loop/batched':>13}"
    )
    print(header)
    print(f"{'':<46} {'median':>9} {'median':>7} {'best':>7} {'best':>9} {'best':>13}")
    print("-" * len(header))
    for activation in ("relu", "tanh"):
        for act_dim in (2, 17):
            critic = _critic(args.obs_dim, act_dim, activation, device)
            obs = torch.randn(args.batch, args.obs_dim, device=device)
            act = torch.rand(args.batch, act_dim, device=device) * 2 - 1
            tag = f"{activation} d={act_dim}"

            def fb(critic=critic, obs=obs, act=act) -> None:
                forward_backward(critic, obs, act, True)

            def fba(critic=critic, obs=obs, act=act) -> None:
                forward_backward(critic, obs, act, False)

            def row(label: str, timing: Timing, loop: Timing | None = None, tag=tag) -> None:
                speed = f"{min(loop.case) / min(timing.case):12.0f}x" if loop else ""
                print(
                    f"{tag + ': ' + label:<46} {timing.median_ms:9.2f} {timing.median_ratio:7.2f} "
                    f"{timing.best_ratio:7.2f} {timing.best_ratio_action:9.2f} {speed}"
                )

            cfg = GDCConfig(c=0.5, lanczos_steps=8, mollifier="none")
            method = "exact" if act_dim <= cfg.lanczos_steps else "lanczos m=8"
            risk = measure(
                lambda c=critic, o=obs, a=act, g=cfg: geometric_risk(c, o, a, g),
                fb,
                fba,
                repeats,
                device,
            )
            loop = measure(
                lambda c=critic, o=obs[:sub], a=act[:sub]: paper_loop(c, o, a, 8),
                fb,
                fba,
                max(3, repeats // 5),
                device,
            )
            loop.case = [t * args.batch / sub for t in loop.case]
            row(f"risk none ({method})", risk, loop)
            row("per-sample loop, Alg. 2-3 (scaled)", loop)
            if act_dim > cfg.lanczos_steps:
                fwd = measure(
                    lambda c=critic, o=obs, a=act: fwd_over_rev_lanczos(c, o, a, 8),
                    fb,
                    fba,
                    repeats,
                    device,
                )
                row("batched Lanczos, fwd-over-rev HVP", fwd)
            if activation == "relu":
                cfg_s = cfg.replace(mollifier="softplus", eps=0.05, eps_scale="absolute")
                timing = measure(
                    lambda c=critic, o=obs, a=act, g=cfg_s: geometric_risk(c, o, a, g),
                    fb,
                    fba,
                    repeats,
                    device,
                )
                row("risk softplus surrogate (exact, closed form)", timing)
                for kind in ("gaussian", "gaussian_zero_order"):
                    for n in sample_counts:
                        cfg_n = cfg.replace(
                            mollifier=kind, eps=0.05, eps_scale="absolute", n_samples=n
                        )
                        timing = measure(
                            lambda c=critic, o=obs, a=act, g=cfg_n: geometric_risk(c, o, a, g),
                            fb,
                            fba,
                            max(3, repeats // 3),
                            device,
                        )
                        label = "stein 1st" if kind == "gaussian" else "stein 0th"
                        row(f"risk {label} n={n} ({method})", timing)
    print("relu + mollifier none: the Hessian is exactly 0, so Lanczos (batched and looped)")
    print("stops after one step; the tanh rows show the cost when all m steps run.")
    floors = ", ".join(f"{softplus_mac_ratio(args.obs_dim, d):.2f}x at d={d}" for d in (2, 17))
    print(
        f"multiply-accumulates of the softplus closed form / f+b: {floors} "
        "(a floor for its time ratio; the d columns of the second layer's Jacobian dominate)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
