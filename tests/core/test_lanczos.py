"""Batched Lanczos (gdc_wrappers.core.lanczos): Ritz-value properties against eigvalsh."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from gdc_wrappers.core.lanczos import lanczos_min_eig

F64 = torch.float64


def _sym_batch(seed: int, batch: int, d: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    m = torch.randn(batch, d, d, generator=g, dtype=F64)
    return 0.5 * (m + m.transpose(-1, -2))


def _matvec(mats: torch.Tensor):
    return lambda v: (mats @ v.unsqueeze(-1)).squeeze(-1)


@st.composite
def symmetric_problems(draw):
    """A batch of random symmetric matrices (d in 1..9) and a starting-vector seed."""
    d = draw(st.integers(1, 9))
    seed = draw(st.integers(0, 10_000))
    return _sym_batch(seed, 3, d), seed


@given(symmetric_problems())
def test_ritz_value_bounded_monotone_and_exact(problem):
    mats, seed = problem
    d = mats.shape[-1]
    v0 = torch.randn(3, d, generator=torch.Generator().manual_seed(seed + 1), dtype=F64)
    truth = torch.linalg.eigvalsh(mats)[:, 0]
    previous = torch.full((3,), torch.inf, dtype=F64)
    for m in range(1, d + 1):
        res = lanczos_min_eig(_matvec(mats), v0, m)
        assert not res.breakdown.any()
        assert torch.all(res.ritz_min >= truth - 1e-9), (m, res.ritz_min, truth)
        assert torch.all(res.ritz_min <= previous + 1e-9), (m, res.ritz_min, previous)
        previous = res.ritz_min
    torch.testing.assert_close(previous, truth, rtol=0, atol=1e-9)
    # more steps than the dimension changes nothing
    res = lanczos_min_eig(_matvec(mats), v0, d + 5)
    torch.testing.assert_close(res.ritz_min, truth, rtol=0, atol=1e-9)


def test_too_few_steps_under_report_negative_curvature():
    # one negative eigenvalue hidden among many positive ones; two steps miss most of it
    d = 12
    evals = torch.linspace(1.0, 5.0, d, dtype=F64)
    evals[0] = -3.0
    q, _ = torch.linalg.qr(torch.randn(d, d, generator=torch.Generator().manual_seed(3), dtype=F64))
    mat = (q * evals) @ q.T
    v0 = torch.ones(1, d, dtype=F64)
    short = lanczos_min_eig(_matvec(mat[None]), v0, 2).ritz_min.item()
    full = lanczos_min_eig(_matvec(mat[None]), v0, d).ritz_min.item()
    assert abs(full + 3.0) < 1e-9
    assert short > -2.0  # a witness that m < d under-reports


def test_early_stop_on_invariant_krylov_space_per_sample():
    # sample 0: two distinct eigenvalues -> Krylov space of dimension 2; sample 1: generic
    d = 6
    diag0 = torch.tensor([-1.0, -1.0, -1.0, 2.0, 2.0, 2.0], dtype=F64)
    mats = torch.stack([torch.diag(diag0), _sym_batch(0, 1, d)[0]])
    v0 = torch.ones(2, d, dtype=F64)
    res = lanczos_min_eig(_matvec(mats), v0, d)
    assert res.steps.tolist() == [2, d]
    torch.testing.assert_close(res.ritz_min, torch.linalg.eigvalsh(mats)[:, 0], rtol=0, atol=1e-9)


def test_zero_operator_stops_at_once_and_dim_caps_steps():
    res = lanczos_min_eig(lambda v: torch.zeros_like(v), torch.ones(2, 4, dtype=F64), 8)
    assert res.steps.tolist() == [1, 1]
    assert res.ritz_min.tolist() == [0.0, 0.0]
    mats = _sym_batch(1, 2, 5)
    res = lanczos_min_eig(_matvec(mats), torch.ones(2, 5, dtype=F64), 5, dim=torch.tensor([2, 0]))
    assert res.steps.tolist() == [2, 0]
    assert torch.isnan(res.ritz_min[1])


def test_non_finite_operator_breaks_down_only_that_sample():
    mats = _sym_batch(2, 3, 4)
    mats[1, 0, 0] = torch.nan
    res = lanczos_min_eig(_matvec(mats), torch.ones(3, 4, dtype=F64), 4)
    assert res.breakdown.tolist() == [False, True, False]
    assert torch.isnan(res.ritz_min[1])
    truth = torch.linalg.eigvalsh(mats[[0, 2]])[:, 0]
    torch.testing.assert_close(res.ritz_min[[0, 2]], truth, rtol=0, atol=1e-9)


def test_float32_matches_float64_to_single_precision():
    mats = _sym_batch(4, 4, 7)
    v0 = torch.ones(4, 7, dtype=F64)
    r64 = lanczos_min_eig(_matvec(mats), v0, 7).ritz_min
    r32 = lanczos_min_eig(_matvec(mats.float()), v0.float(), 7).ritz_min
    assert r32.dtype == torch.float32
    torch.testing.assert_close(r32.double(), r64, rtol=0, atol=1e-4)


def test_bad_steps_raise():
    with pytest.raises(ValueError, match="steps"):
        lanczos_min_eig(lambda v: v, torch.ones(1, 2), 0)
    with pytest.raises(ValueError, match=r"\(B, d\)"):
        lanczos_min_eig(lambda v: v, torch.ones(2), 1)
