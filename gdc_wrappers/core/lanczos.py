"""Batched Lanczos for the smallest eigenvalue of a batch of symmetric operators.

Functions:
    * :func:`lanczos_min_eig` - ``m`` Lanczos steps on ``B`` symmetric operators at once,
      with full reorthogonalisation and a per-sample early stop.

Classes:
    * :class:`LanczosResult` - smallest Ritz value, steps taken and breakdown flags per sample.

This is Algorithm 3 of the source run on a whole batch: one matrix-vector
product per step for all samples together (the operator is a callable mapping
``(B, d) -> (B, d)``), a loop over steps only. Two departures from the printed
algorithm, both standard and both needed:

* the printed step 5 subtracts only the two previous vectors ("re-orthogonalize"),
  which loses orthogonality in floating point and produces spurious copies of
  extreme Ritz values; here every new vector is orthogonalised against the whole
  basis (classical Gram-Schmidt, applied twice);
* the printed early stop ``beta_j < 1e-8`` is absolute, so it depends on the
  scale of the critic. Here a sample stops when ``beta_j <= tol * scale_j``
  (``scale_j`` the largest ``|alpha|``/``beta`` seen so far for that sample) or
  when its Krylov space has reached the operator's dimension.

Properties (exact arithmetic, checked by the tests): the smallest Ritz value is
``>= lambda_min``, non-increasing in the number of steps, and equal to
``lambda_min`` once the Krylov space is invariant (at the latest after ``d`` steps).
With ``m < d`` steps it can miss negative curvature, i.e. it under-reports the
unsafe direction (ERRATA.md, item 4).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

__all__ = ["LanczosResult", "lanczos_min_eig"]


@dataclass(frozen=True)
class LanczosResult:
    """Outcome of :func:`lanczos_min_eig` for a batch.

    Attributes:
        ritz_min: ``(B,)`` smallest Ritz value (NaN where a sample took no step).
        steps: ``(B,)`` number of Lanczos steps taken (the size of its tridiagonal matrix).
        breakdown: ``(B,)`` bool, a non-finite coefficient appeared for that sample.
    """

    ritz_min: torch.Tensor
    steps: torch.Tensor
    breakdown: torch.Tensor


def lanczos_min_eig(
    matvec: Callable[[torch.Tensor], torch.Tensor],
    v0: torch.Tensor,
    steps: int,
    *,
    dim: torch.Tensor | None = None,
    tol: float | None = None,
) -> LanczosResult:
    """Smallest Ritz value of ``steps`` Lanczos iterations, for a batch of operators.

    Args:
        matvec: maps a ``(B, d)`` batch of vectors to the ``(B, d)`` products with
            ``B`` symmetric operators (sample ``b`` only sees row ``b``).
        v0: ``(B, d)`` starting vectors (need not be normalised). A zero row takes no step.
        steps: maximal number of Lanczos steps ``m >= 1``.
        dim: optional ``(B,)`` dimension of each operator's space (e.g. the size of a
            restricted subspace that ``v0`` and ``matvec`` live in); a sample stops after
            that many steps. Defaults to ``d``.
        tol: relative early-stop tolerance on ``beta``; default
            ``max(1e-8, 8 * machine epsilon of the dtype)``.

    Returns:
        :class:`LanczosResult`.

    Example:
        >>> A = torch.diag(torch.tensor([-2.0, 1.0, 3.0], dtype=torch.float64)).expand(4, 3, 3)
        >>> res = lanczos_min_eig(lambda v: (A @ v.unsqueeze(-1)).squeeze(-1),
        ...                       torch.ones(4, 3, dtype=torch.float64), steps=3)
        >>> torch.allclose(res.ritz_min, torch.full((4,), -2.0, dtype=torch.float64))
        True
    """
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 1:
        raise ValueError(f"lanczos_min_eig: steps must be an integer >= 1, received {steps!r}")
    if v0.ndim != 2:
        raise ValueError(f"lanczos_min_eig: v0 must have shape (B, d), received {tuple(v0.shape)}")
    batch, d = v0.shape
    dtype, device = v0.dtype, v0.device
    if tol is None:
        tol = max(1e-8, 8.0 * torch.finfo(dtype).eps)
    if dim is None:
        dim = torch.full((batch,), d, dtype=torch.long, device=device)
    steps = min(steps, d)

    tiny = torch.finfo(dtype).tiny
    norm0 = torch.linalg.vector_norm(v0, dim=-1)
    active = (norm0 > 0) & (dim > 0)
    v = v0 * (active.to(dtype) / norm0.clamp_min(tiny))[:, None]
    basis = v0.new_zeros(batch, steps, d)
    alphas = v0.new_zeros(batch, steps)
    betas = v0.new_zeros(batch, steps)
    n_steps = torch.zeros(batch, dtype=torch.long, device=device)
    scale = v0.new_zeros(batch)
    v_prev = torch.zeros_like(v)
    beta_prev = v0.new_zeros(batch)

    for j in range(steps):
        basis[:, j] = v
        w = matvec(v)
        alpha = (w * v).sum(-1)
        w = w - alpha[:, None] * v - beta_prev[:, None] * v_prev
        previous = basis[:, : j + 1]
        for _ in range(2):  # full reorthogonalisation, twice is enough
            coeff = torch.bmm(w.unsqueeze(1), previous.transpose(1, 2))
            w = w - torch.bmm(coeff, previous).squeeze(1)
        beta = torch.linalg.vector_norm(w, dim=-1)

        alphas[:, j] = alpha * active.to(dtype)
        n_steps = n_steps + active.long()
        scale = torch.maximum(scale, torch.maximum(alpha.abs(), beta_prev))
        # NaN compares False: a sample with non-finite coefficients stops here as well
        keep = active & (beta > tol * scale) & (n_steps < dim)
        keep_f = keep.to(dtype)
        betas[:, j] = beta * keep_f
        v_prev = v
        v = w * (keep_f / beta.clamp_min(tiny))[:, None]
        beta_prev = betas[:, j]
        active = keep
        if not bool(active.any()):
            break
    breakdown = ~(torch.isfinite(alphas).all(dim=-1) & torch.isfinite(betas).all(dim=-1))

    # Tridiagonal T (B, m, m); slots beyond a sample's own steps get a diagonal entry
    # above its spectrum (Gershgorin bound), so they cannot become the minimum.
    idx = torch.arange(steps, device=device)
    used = idx[None, :] < n_steps[:, None]
    finite_a = torch.where(torch.isfinite(alphas), alphas, 0.0)
    finite_b = torch.where(torch.isfinite(betas), betas, 0.0)
    bound = finite_a.abs().amax(-1) + 2.0 * finite_b.abs().amax(-1) + 1.0
    diag = torch.where(used, finite_a, bound[:, None])
    tri = torch.diag_embed(diag)
    if steps > 1:
        off = finite_b[:, : steps - 1]
        tri = tri + torch.diag_embed(off, offset=1) + torch.diag_embed(off, offset=-1)
    ritz = torch.linalg.eigvalsh(tri)[:, 0]
    ritz = torch.where(breakdown | (n_steps == 0), torch.nan, ritz)
    return LanczosResult(ritz_min=ritz, steps=n_steps, breakdown=breakdown)
