"""How long a LipSDP certificate of a critic takes, and how tight it is.

For critics ``[obs+act, w, w, 1]`` (ReLU, PyTorch's default initialisation)
with ``w`` in 32, 64, 128 and the paper's 256, it prints, for the
action-Lipschitz constant (``action_slice`` = the action columns):

- ``full``: LipSDP-Neuron on the whole network (cvxpy + SCS), re-verified in
  numpy (:func:`gdc_theory.gradient_lipschitz.lipsdp_certificate`), and its wall-clock
  and CPU time; ``--formulation`` ``auto`` (default), ``reduced`` (exact: the
  last hidden layer eliminated by a Schur complement) or ``full`` (the
  textbook LMI);
- ``comp``: the compositional bound (one-hidden-layer LipSDP block, then the
  exact bound of the last block; :func:`gdc_theory.gradient_lipschitz.lipsdp_compositional`);
- ``prod``: Lemma 3.2's product of spectral norms;
- ``sampled``: a sampled lower bound (:func:`gdc_theory.gradient_lipschitz.sampled_gradient_lipschitz`);
- the ratios ``full/sampled``, ``prod/full`` and ``comp/full``.

Run ``python benchmarks/bench_theory.py`` (``--quick``: widths 32 and 64 and
the paper critic's compositional bound only; ``--skip-full-paper``: no full
LipSDP at width 256).
"""

from __future__ import annotations

import argparse
import math
import time

import torch
from torch import nn

from gdc_theory.gradient_lipschitz import (
    lipsdp_certificate,
    lipsdp_compositional,
    sampled_gradient_lipschitz,
    spectral_norm_product,
)
from gdc_theory.mlp import mlp_layers

__all__ = ["main", "make_critic"]


def make_critic(obs_dim: int, act_dim: int, width: int, seed: int) -> nn.Sequential:
    """A ``[obs+act, width, width, 1]`` ReLU critic with PyTorch's default initialisation."""
    torch.manual_seed(seed)
    return nn.Sequential(
        nn.Linear(obs_dim + act_dim, width),
        nn.ReLU(),
        nn.Linear(width, width),
        nn.ReLU(),
        nn.Linear(width, 1),
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick", action="store_true", help="widths 32, 64; paper critic: compositional only"
    )
    parser.add_argument(
        "--skip-full-paper", action="store_true", help="no full LipSDP at width 256"
    )
    parser.add_argument("--obs-dim", type=int, default=2)
    parser.add_argument("--act-dim", type=int, default=2)
    parser.add_argument("--scs-eps", type=float, default=1e-5, help="SCS eps_abs = eps_rel")
    parser.add_argument("--samples", type=int, default=2048)
    parser.add_argument("--formulation", choices=["auto", "reduced", "full"], default="auto")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    widths = [32, 64] if args.quick else [32, 64, 128]
    widths.append(256)
    opts = {"eps_abs": args.scs_eps, "eps_rel": args.scs_eps}
    sl = slice(args.obs_dim, args.obs_dim + args.act_dim)
    header = (
        f"{'width':>5} {'full':>8} {'t_full':>7} {'cpu':>7} {'comp':>8} {'t_comp':>7} {'prod':>8} "
        f"{'sampled':>8} {'full/smp':>8} {'prod/full':>9} {'comp/full':>9} {'comp/smp':>8}"
    )
    print(
        f"critic [obs {args.obs_dim} + act {args.act_dim}, w, w, 1], ReLU, action-Lipschitz; "
        f"SCS eps {args.scs_eps:g}; LipSDP formulation {args.formulation}; times in seconds"
    )
    print(header)
    for width in widths:
        net = make_critic(args.obs_dim, args.act_dim, width, args.seed).double()
        layers = mlp_layers(net)
        gen = torch.Generator().manual_seed(args.seed)
        obs = 2.0 * torch.randn(args.samples, args.obs_dim, generator=gen, dtype=torch.float64)
        act = 2.0 * torch.randn(args.samples, args.act_dim, generator=gen, dtype=torch.float64)
        sampled = sampled_gradient_lipschitz(net, obs, act, ascent_steps=30, seed=args.seed)
        prod = spectral_norm_product(layers, action_slice=sl)
        start = time.perf_counter()
        comp, _, comp_res = lipsdp_compositional(layers, action_slice=sl, solver_options=opts)
        t_comp = time.perf_counter() - start
        full_skipped = width == 256 and (args.quick or args.skip_full_paper)
        cpu0 = time.process_time()
        if full_skipped:
            full, t_full = math.nan, math.nan
        else:
            res = lipsdp_certificate(
                layers, action_slice=sl, solver_options=opts, formulation=args.formulation
            )
            full, t_full = (res.bound if res.certified else math.inf), res.total_seconds
            if not res.certified:
                print(f"  width {width}: full LipSDP not certified: {res.note}")
        cpu_full = time.process_time() - cpu0 if not full_skipped else math.nan
        if not comp_res[0].certified:
            print(f"  width {width}: compositional block not certified: {comp_res[0].note}")
        print(
            f"{width:>5} {full:8.4f} {t_full:7.1f} {cpu_full:7.1f} {comp:8.4f} {t_comp:7.1f} {prod:8.4f} "
            f"{sampled:8.4f} {full / sampled:8.3f} {prod / full:9.3f} {comp / full:9.3f} {comp / sampled:8.3f}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
