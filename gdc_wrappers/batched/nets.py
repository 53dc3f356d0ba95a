"""Networks of S seeds as stacked tensors: one batched matrix product per layer for all seeds.

Classes:
    * :class:`StackedMLP` - S independent ReLU MLPs whose layer ``l`` is one weight
      ``(S, out, in)`` and one bias ``(S, 1, out)``; a forward pass is one
      ``torch.baddbmm`` per layer.

Functions:
    * :func:`squashed_sample` - ``tanh(mean + std * noise)`` and its log-probability under the
      tanh-squashed diagonal Gaussian (the policy distribution of SAC).

Layout: a weight is ``(S, out, in)`` like ``nn.Linear.weight`` per seed, so seed ``s``'s
layer is ``weight[s]`` with the shape and memory layout of a single ``nn.Linear``'s
(copying from one, and reading one seed as an ordinary MLP for the GDC risk, need no
transpose). The forward pass reads the transpose as a view
(``baddbmm(bias, x, weight.mT)``), which BLAS takes with its transpose flag.

Independence: every operation is batched over the leading seed axis and never mixes
seeds, so the gradient of a loss summed over seeds gives each seed the gradient of its own
loss.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F

__all__ = ["LOG_STD_MAX", "LOG_STD_MIN", "SQUASH_EPS", "StackedMLP", "squashed_sample"]

#: Bounds of the policy's log standard deviation (the values SB3's SAC actor clamps to).
LOG_STD_MIN = -20.0
LOG_STD_MAX = 2.0
#: Added inside ``log(1 - tanh(u)^2 + eps)`` of the squash correction (SB3's value).
SQUASH_EPS = 1e-6

_HALF_LOG_2PI = math.log(math.sqrt(2.0 * math.pi))


class StackedMLP(torch.nn.Module):
    """``S`` independent MLPs ``in -> hidden... -> out`` with ReLU between layers.

    Args:
        n_members: ``S``, the number of stacked networks (>= 1).
        sizes: layer widths ``[in, h_1, ..., out]`` (at least two, all >= 1).
        generators: one CPU ``torch.Generator`` per member for the initialisation
            (``nn.Linear``'s default: weights and biases uniform in ``+-1/sqrt(in)``);
            ``None`` draws from torch's global generator.
        dtype: parameter dtype.

    Attributes:
        weights: ``torch.nn.ParameterList`` of ``(S, out, in)`` weights.
        biases: ``torch.nn.ParameterList`` of ``(S, 1, out)`` biases.

    Example:
        >>> net = StackedMLP(3, [4, 8, 8, 2])
        >>> net(torch.zeros(3, 5, 4)).shape
        torch.Size([3, 5, 2])
    """

    def __init__(
        self,
        n_members: int,
        sizes: Sequence[int],
        *,
        generators: Sequence[torch.Generator] | None = None,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__()
        if isinstance(n_members, bool) or not isinstance(n_members, int) or n_members < 1:
            raise ValueError(f"n_members must be an integer >= 1, received {n_members!r}")
        sizes = [int(x) for x in sizes]
        if len(sizes) < 2 or any(x < 1 for x in sizes):
            raise ValueError(
                f"sizes must be at least [in, out] with positive widths, received {sizes!r}"
            )
        if generators is not None and len(generators) != n_members:
            raise ValueError(
                f"generators must hold one generator per member ({n_members}), "
                f"received {len(generators)}"
            )
        self.n_members = n_members
        self.sizes = sizes
        self.weights = torch.nn.ParameterList()
        self.biases = torch.nn.ParameterList()
        for fan_in, fan_out in itertools.pairwise(sizes):
            bound = 1.0 / math.sqrt(fan_in)
            w = torch.empty(n_members, fan_out, fan_in, dtype=dtype)
            b = torch.empty(n_members, 1, fan_out, dtype=dtype)
            for s in range(n_members):
                gen = None if generators is None else generators[s]
                w[s].uniform_(-bound, bound, generator=gen)
                b[s].uniform_(-bound, bound, generator=gen)
            self.weights.append(torch.nn.Parameter(w))
            self.biases.append(torch.nn.Parameter(b))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(S, B, in) -> (S, B, out)``."""
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(b, x, w.mT)
            if i < last:
                x = F.relu(x)
        return x

    def hidden(self, x: torch.Tensor, n_layers: int) -> torch.Tensor:
        """The output of the first ``n_layers`` layers, each followed by its ReLU."""
        for w, b in zip(self.weights[:n_layers], self.biases[:n_layers], strict=True):
            x = F.relu(torch.baddbmm(b, x, w.mT))
        return x


def squashed_sample(
    mean: torch.Tensor, log_std: torch.Tensor, noise: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(tanh(u), log pi(tanh(u)))`` with ``u = mean + exp(log_std) * noise``.

    The log-probability is the diagonal Gaussian's at ``u`` (summed over the last axis)
    minus ``sum log(1 - tanh(u)^2 + SQUASH_EPS)``, the change of variables of the tanh
    squash; shapes ``(..., d) -> (..., d), (...)``.

    Example:
        >>> a, logp = squashed_sample(torch.zeros(1, 2), torch.zeros(1, 2), torch.zeros(1, 2))
        >>> a.tolist(), round(float(logp[0]), 4)  # two standard normals at 0: -log(2 pi)
        ([[0.0, 0.0]], -1.8379)
    """
    std = log_std.exp()
    gaussian = mean + noise * std
    actions = torch.tanh(gaussian)
    log_gauss = -((gaussian - mean) ** 2) / (2 * std**2) - std.log() - _HALF_LOG_2PI
    log_prob = log_gauss.sum(-1) - torch.log(1 - actions**2 + SQUASH_EPS).sum(-1)
    return actions, log_prob
