"""Theorem 3.3 on finite MDPs: when is the GDC operator a contraction?

Theorem 3.3: "Let T_G^tgt be the practical GDC operator implemented in Algorithm 1, using a
lagged target network Q_tgt. Let tau = sup ||Q - Q_tgt||_inf be the maximal lag. If
gamma + k/4 L_kappa ||R||_inf + C_tau tau < 1 (3.2), where k is the sigmoid slope, L_kappa is
the Lipschitz constant of kappa, and C_tau depends on policy/update stability, then T_G^tgt
is a contraction."

Contents:
    * :class:`GDCOperator` - the tabular operator ``T_G(Q) = R_G(Q) + gamma P max_a' Q`` with
      the switch at ``(s, a)`` (eq. 2.4) or at the next state's action (Algorithm 1).
    * :func:`pair_ratio`, :func:`empirical_modulus`, :func:`search_modulus` - the modulus
      ``||T Q1 - T Q2||_inf / ||Q1 - Q2||_inf`` on pairs, and a seeded search that maximises it.
    * :func:`certified_modulus` - ``gamma + k/4 L_kappa ||R+||_inf``, and
      :func:`tightness_pair` - a pair built from the kernels that attains it.
    * :func:`printed_rho` - the left side of (3.2) for an operator (``L_kappa`` of its grid and,
      beside it, of the continuum mollifier).
    * :func:`theorem33_counterexample` - the findings at the source's settings
      (:class:`Theorem33Findings`): (3.2) cannot be met there (the theorem is vacuous), and
      the operator is not a contraction either.
    * :func:`algorithm1_counterexample` - Algorithm 1's form (``sigma`` at the greedy next
      action) with (3.2) met: a pair whose ratio exceeds 1 and grows like ``1/delta``
      (:class:`Algorithm1Witness`).
    * :func:`eps_needed_for_contraction` - the bandwidth (3.2) needs.

What holds and what does not (ERRATA.md, item 6):

* With the switch at ``(s, a)`` (eq. 2.4) and no lag, ``gamma + k/4 L_kappa ||R+||_inf`` is a
  modulus (:func:`certified_modulus`, attained by :func:`tightness_pair`); only the positive
  part of ``R`` is re-weighted (``R_G - R = -sigma max(R, 0)``).
* With the switch at the greedy next action (Algorithm 1), the argmax jumps between two
  near-tied actions with different risks, so no modulus exists even when (3.2) holds.
* At the source's settings (``eps = 1e-3``) ``L_kappa`` is of order ``1e6``: (3.2) cannot hold.
* With a *fixed* switch the operator is a Bellman operator with reward
  ``R - sigma max(R, 0)``: a ``gamma``-contraction (and the ratio ``gamma`` is attained).
* The lag term: :mod:`gdc_theory.lag`.

The discrete constant ``L_kappa`` of :class:`~gdc_theory.mollified_risk.ActionMollifier`
certifies the discretised operator; the continuum constant
(:func:`~gdc_theory.mollified_risk.L_kappa_continuum_exact`) is reported beside it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gdc_theory.mollified_risk import (
    GAUSS_D1_L1,
    GAUSS_D2_L1,
    ActionMollifier,
    FloatArray,
    L_kappa_continuum,
    L_kappa_continuum_exact,
    L_kappa_mollified,
    finite_positive,
)

__all__ = [
    "Algorithm1Witness",
    "GDCOperator",
    "ModulusWitness",
    "Theorem33Findings",
    "algorithm1_counterexample",
    "certified_modulus",
    "empirical_modulus",
    "eps_needed_for_contraction",
    "pair_ratio",
    "printed_rho",
    "random_mdp",
    "search_modulus",
    "theorem33_counterexample",
    "tightness_pair",
]


def eps_needed_for_contraction(
    gamma: float, k: float, c: float, R_pos_inf: float, C_tau_tau: float = 0.0
) -> float:
    """Smallest bandwidth with ``gamma + k/4 L_kappa_continuum(eps, c) ||R+|| + C_tau tau < 1``.

    Solves ``A/eps + c B/eps^2 = M`` for ``eps`` with ``M = 4 (1 - gamma - C_tau tau) / (k ||R+||)``;
    ``inf`` when ``gamma + C_tau tau >= 1`` (no bandwidth helps).
    """
    slack = 1.0 - gamma - C_tau_tau
    if slack <= 0:
        return math.inf
    if R_pos_inf == 0:
        return 0.0
    M = 4.0 * slack / (k * R_pos_inf)
    A, B = GAUSS_D1_L1, c * GAUSS_D2_L1
    return (A + math.sqrt(A * A + 4.0 * M * B)) / (2.0 * M)


def _sigmoid(x: FloatArray) -> FloatArray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


class GDCOperator:
    """The GDC Bellman operator on a finite MDP with a 1-D action grid.

    ``T_G(Q)(s, a) = R(s, a) - w(s, a) max(R(s, a), 0) + gamma sum_s' P[s, a, s'] max_a' Q(s', a')``
    with ``w = sigma(s, a)`` (``evaluate_at="current"``, eq. 2.4) or
    ``w = sum_s' P[s, a, s'] sigma(s', a'(s'))`` (``"next"``, Algorithm 1; ``a'`` greedy for
    ``next_action="greedy"``, or a fixed index per state), ``sigma = sigmoid(k (kappa - kappa0))``
    and ``kappa`` from :class:`ActionMollifier`. With ``fixed_sigma`` (``(S, n)``) the switch
    does not depend on ``Q``. Note ``(1 - sigma) R + sigma min(0, R) = R - sigma max(R, 0)``.

    Args:
        P: transition tensor ``(S, n, S)``, rows summing to 1.
        R: rewards ``(S, n)``.
        gamma: discount in ``[0, 1)``.
        grid: uniform action grid (``n`` points).
        k, c, kappa0, eps: switch slope, curvature weight, threshold, mollifier bandwidth.
    """

    def __init__(
        self,
        P: ArrayLike,
        R: ArrayLike,
        gamma: float,
        grid: ArrayLike,
        *,
        k: float = 1.0,
        c: float = 1.0,
        kappa0: float = 0.0,
        eps: float = 0.1,
        evaluate_at: Literal["current", "next"] = "current",
        next_action: Literal["greedy"] | ArrayLike = "greedy",
        fixed_sigma: ArrayLike | None = None,
        truncate: float = 4.0,
    ) -> None:
        self.P = np.asarray(P, dtype=np.float64)
        self.R = np.asarray(R, dtype=np.float64)
        self.mollifier = ActionMollifier(grid, eps, truncate)
        S, n = self.R.shape if self.R.ndim == 2 else (None, None)
        if S is None or n != self.mollifier.n:
            raise ValueError(f"R must have shape (S, {self.mollifier.n}), received {self.R.shape}")
        if self.P.shape != (S, n, S):
            raise ValueError(f"P must have shape {(S, n, S)}, received {self.P.shape}")
        if np.any(self.P < 0) or not np.allclose(self.P.sum(-1), 1.0, atol=1e-8):
            raise ValueError("P must be non-negative with rows summing to 1")
        if not (isinstance(gamma, int | float) and 0.0 <= gamma < 1.0):
            raise ValueError(f"gamma must lie in [0, 1), received {gamma!r}")
        if evaluate_at not in ("current", "next"):
            raise ValueError(f"evaluate_at must be 'current' or 'next', received {evaluate_at!r}")
        self.gamma = float(gamma)
        self.k = finite_positive("k", k)
        self.c = finite_positive("c", c, strict=False)
        self.kappa0 = float(kappa0)
        self.evaluate_at = evaluate_at
        if isinstance(next_action, str):
            if next_action != "greedy":
                raise ValueError(
                    f"next_action must be 'greedy' or indices, received {next_action!r}"
                )
            self.next_action: NDArray[np.int64] | None = None
        else:
            idx = np.asarray(next_action, dtype=np.int64)
            if idx.shape != (S,) or np.any(idx < 0) or np.any(idx >= n):
                raise ValueError(
                    f"next_action must be {S} indices in [0, {n}), received {next_action!r}"
                )
            self.next_action = idx
        if fixed_sigma is None:
            self.fixed_sigma: FloatArray | None = None
        else:
            fs = np.asarray(fixed_sigma, dtype=np.float64)
            if fs.shape != (S, n) or np.any(fs < 0) or np.any(fs > 1):
                raise ValueError(f"fixed_sigma must have shape {(S, n)} with values in [0, 1]")
            self.fixed_sigma = fs
        self.R_pos = np.maximum(self.R, 0.0)

    @property
    def shape(self) -> tuple[int, int]:
        """``(S, n)``: the shape of a Q table."""
        return self.R.shape  # type: ignore[return-value]

    def kappa(self, Q: ArrayLike) -> FloatArray:
        """Risk ``kappa(s, a)`` from the mollified ``Q(s, .)``."""
        return self.mollifier.kappa(Q, self.c)

    def sigma(self, Q: ArrayLike) -> FloatArray:
        """Switch ``sigma(s, a)`` (the fixed one when given)."""
        if self.fixed_sigma is not None:
            return self.fixed_sigma
        return _sigmoid(self.k * (self.kappa(Q) - self.kappa0))

    def weight(self, Q: ArrayLike) -> FloatArray:
        """Weight ``w(s, a)`` on ``max(R, 0)`` of the chosen variant."""
        q = np.asarray(Q, dtype=np.float64)
        sig = self.sigma(q)
        if self.evaluate_at == "current":
            return sig
        idx = q.argmax(axis=1) if self.next_action is None else self.next_action
        sig_next = sig[np.arange(sig.shape[0]), idx]
        return self.P @ sig_next

    def __call__(self, Q: ArrayLike) -> FloatArray:
        q = np.asarray(Q, dtype=np.float64)
        if q.shape != self.shape:
            raise ValueError(f"Q must have shape {self.shape}, received {q.shape}")
        return self.R - self.weight(q) * self.R_pos + self.gamma * (self.P @ q.max(axis=1))

    def with_fixed_sigma(self, sigma: ArrayLike) -> GDCOperator:
        """The same MDP with the switch frozen at ``sigma``."""
        return GDCOperator(
            self.P,
            self.R,
            self.gamma,
            self.mollifier.grid,
            k=self.k,
            c=self.c,
            kappa0=self.kappa0,
            eps=self.mollifier.eps,
            evaluate_at="current",
            fixed_sigma=sigma,
            truncate=self.mollifier.truncate,
        )

    def L_kappa(self) -> float:
        """Exact sup-norm Lipschitz constant of ``Q -> kappa`` (:func:`L_kappa_mollified`)."""
        m = self.mollifier
        return L_kappa_mollified(m.eps, self.c, m.grid, m.truncate)

    def certified_modulus(self) -> float:
        """``gamma + k/4 L_kappa ||R+||_inf`` (``gamma`` with a fixed switch)."""
        if self.fixed_sigma is not None:
            return self.gamma
        if self.evaluate_at == "next" and self.next_action is None:
            return math.inf
        return certified_modulus(self.gamma, self.k, self.L_kappa(), float(self.R_pos.max()))


def certified_modulus(gamma: float, k: float, L_kappa: float, R_pos_inf: float) -> float:
    """Certified modulus ``gamma + k/4 L_kappa ||R+||_inf`` of the GDC operator.

    Since ``R_G - R = -sigma max(R, 0)``, only ``||R+||_inf`` enters (the source writes
    ``||R||_inf``, which is larger or equal); ``k/4`` is the sigmoid's largest slope.
    The value is an upper bound of :func:`pair_ratio` for ``evaluate_at="current"``.

    Example:
        >>> certified_modulus(0.99, 1.0, 0.0, 1.0)
        0.99
    """
    for name, v in (("gamma", gamma), ("k", k), ("L_kappa", L_kappa), ("R_pos_inf", R_pos_inf)):
        if isinstance(v, bool) or not isinstance(v, int | float) or math.isnan(v) or v < 0:
            raise ValueError(f"{name} must be a number >= 0, received {v!r}")
    return float(gamma + k / 4.0 * L_kappa * R_pos_inf)


def tightness_pair(
    operator: GDCOperator, state: int, index: int, delta: float = 1e-9
) -> tuple[FloatArray, FloatArray, float]:
    """A pair ``Q1, Q2`` whose ratio at ``(state, index)`` approaches :func:`certified_modulus`.

    Construction (``evaluate_at="current"``): ``Q1(state, .) = -beta (a - a_i) - alpha (a - a_i)^2``
    puts ``kappa`` on the piece with gradient ``-(D1_i + c D2_i)``; the difference
    ``Q2 - Q1 = -delta sign(D1_i + c D2_i)`` at ``state`` (so ``kappa`` rises by
    ``delta L_kappa``) and ``-delta`` at every other state (so ``max_a' Q`` falls by ``delta``).
    Returns ``(Q1, Q2, kappa0)``: the threshold that puts ``sigma`` at its steepest point,
    ``kappa0 = kappa(Q1)(state, index)``; use it as the operator's ``kappa0``. Needs an
    interior index and ``P[state, index, state] = 0``. The ratio then tends to
    ``gamma + k/4 L_kappa max(R(state, index), 0)`` as ``delta -> 0``.
    """
    S, n = operator.shape
    mol = operator.mollifier
    if not (0 <= state < S) or not (mol.m <= index < n - mol.m):
        raise ValueError(
            f"need 0 <= state < {S} and an interior index in [{mol.m}, {n - mol.m}), received {state}, {index}"
        )
    if operator.P[state, index, state] != 0.0:
        raise ValueError("tightness_pair needs P[state, index, state] == 0")
    x = mol.grid - mol.grid[index]
    Q1 = np.zeros((S, n))
    Q1[state] = -1.0 * x - 1.0 * x**2
    D = np.zeros(n)
    w = mol.w1 + operator.c * mol.w2  # row i of D1 + c D2 is w[::-1] placed around i
    D[index - mol.m : index + mol.m + 1] = w[::-1]
    Q2 = Q1 - delta
    Q2[state] = Q1[state] - delta * np.sign(D)
    kappa0 = float(mol.kappa(Q1[state], operator.c)[index])
    return Q1, Q2, kappa0


def pair_ratio(operator: Callable[[FloatArray], FloatArray], Q1: ArrayLike, Q2: ArrayLike) -> float:
    """``||T Q1 - T Q2||_inf / ||Q1 - Q2||_inf`` (``nan`` when ``Q1 == Q2``)."""
    q1 = np.asarray(Q1, dtype=np.float64)
    q2 = np.asarray(Q2, dtype=np.float64)
    den = float(np.abs(q1 - q2).max())
    if den == 0.0:
        return math.nan
    return float(np.abs(operator(q1) - operator(q2)).max() / den)


def empirical_modulus(
    operator: Callable[[FloatArray], FloatArray], Q_pairs: Sequence[tuple[ArrayLike, ArrayLike]]
) -> float:
    """Largest :func:`pair_ratio` over ``Q_pairs`` (pairs with ``Q1 == Q2`` are skipped).

    Example:
        >>> import numpy as np
        >>> empirical_modulus(lambda q: 0.5 * q, [(np.zeros(3), np.ones(3))])
        0.5
    """
    ratios = [pair_ratio(operator, a, b) for a, b in Q_pairs]
    ratios = [r for r in ratios if not math.isnan(r)]
    if not ratios:
        raise ValueError("Q_pairs holds no pair with Q1 != Q2")
    return float(max(ratios))


@dataclass
class ModulusWitness:
    """The best pair a :func:`search_modulus` run found."""

    ratio: float
    Q1: FloatArray
    Q2: FloatArray
    evaluations: int
    description: dict[str, Any] = field(default_factory=dict)
    #: floating-point uncertainty of ``ratio`` (cancellation in ``T Q1 - T Q2`` for tiny ``delta``)
    rounding: float = 0.0

    def summary(self) -> dict[str, Any]:
        """JSON-friendly numbers (no arrays)."""
        return {
            "ratio": self.ratio,
            "sup_norm_Q1_minus_Q2": float(np.abs(self.Q1 - self.Q2).max()),
            "evaluations": self.evaluations,
            "rounding": self.rounding,
            **self.description,
        }


def _direction(
    grid: FloatArray, S: int, kind: str, omega: float, phase: FloatArray, signs: FloatArray
) -> FloatArray:
    if kind == "constant":
        return np.repeat(signs[:, None], grid.size, axis=1)
    return signs[:, None] * np.sin(omega * grid[None, :] + phase[:, None])


def search_modulus(
    operator: GDCOperator,
    *,
    seed: int = 0,
    n_restarts: int = 24,
    n_local: int = 24,
    q_scale: float = 1.0,
    delta_range: tuple[float, float] = (1e-9, 1.0),
) -> ModulusWitness:
    """Seeded search for the pair ``Q1, Q2`` that maximises :func:`pair_ratio`.

    Each restart draws a base ``Q1`` (zero, constant, uniform noise or a smooth random
    table of scale ``q_scale``) and a difference ``Q2 - Q1 = delta d`` with ``d`` a constant
    shift or ``sin(omega a + phase)`` per state with random signs (ERRATA.md item 6: high ``omega``
    moves ``kappa`` by ``O(delta omega^2)`` while ``||Q1 - Q2|| = delta``); ``omega`` is
    log-uniform up to the grid's Nyquist frequency and ``delta`` log-uniform in
    ``delta_range``. The best restart is then refined by a local random search on
    ``(log delta, log omega, phase)``.

    Example:
        >>> import numpy as np
        >>> grid = np.linspace(-1, 1, 21)
        >>> P = np.full((2, 21, 2), 0.5)
        >>> op = GDCOperator(P, np.ones((2, 21)), 0.9, grid, fixed_sigma=np.zeros((2, 21)))
        >>> round(search_modulus(op, n_restarts=4, n_local=2).ratio, 6)
        0.9
    """
    rng = np.random.default_rng(seed)
    S, n = operator.shape
    grid = operator.mollifier.grid
    omega_max = math.pi / operator.mollifier.h
    lo, hi = math.log(delta_range[0]), math.log(delta_range[1])
    best: tuple[float, FloatArray, FloatArray, dict[str, Any]] | None = None
    evaluations = 0

    def evaluate(q1: FloatArray, params: dict[str, Any]) -> tuple[float, FloatArray]:
        nonlocal evaluations
        d = _direction(grid, S, params["kind"], params["omega"], params["phase"], params["signs"])
        q2 = q1 + math.exp(params["log_delta"]) * d
        evaluations += 1
        r = pair_ratio(operator, q1, q2)
        return (-math.inf if math.isnan(r) else r), q2

    for restart in range(n_restarts):
        base = ("zero", "constant", "noise", "smooth")[restart % 4]
        if base == "zero":
            q1 = np.zeros((S, n))
        elif base == "constant":
            q1 = np.full((S, n), rng.uniform(-q_scale, q_scale))
        elif base == "noise":
            q1 = rng.uniform(-q_scale, q_scale, size=(S, n))
        else:
            w = rng.uniform(0.5, 6.0, size=(S, 1))
            q1 = q_scale * np.sin(w * grid[None, :] + rng.uniform(0, 2 * math.pi, size=(S, 1)))
        params = {
            "kind": "constant" if rng.random() < 0.2 else "sine",
            "omega": math.exp(rng.uniform(0.0, math.log(omega_max))),
            "phase": rng.uniform(0, 2 * math.pi, size=S),
            "signs": rng.choice([-1.0, 1.0], size=S) * (rng.random(S) < 0.8 if S > 1 else 1.0),
            "log_delta": rng.uniform(lo, hi),
        }
        if not np.any(params["signs"]):
            params["signs"][rng.integers(S)] = 1.0
        r, q2 = evaluate(q1, params)
        if best is None or r > best[0]:
            best = (r, q1, q2, {"base": base, **params})
    assert best is not None  # n_restarts >= 1 is checked by the loop range
    r_best, q1, q2, params = best
    for _ in range(n_local):
        trial = dict(params)
        trial["log_delta"] = float(np.clip(params["log_delta"] + rng.normal(0, 1.0), lo, hi))
        trial["omega"] = float(
            np.clip(params["omega"] * math.exp(rng.normal(0, 0.3)), 1e-3, omega_max)
        )
        trial["phase"] = params["phase"] + rng.normal(0, 0.3, size=S)
        r, q2_trial = evaluate(q1, trial)
        if r > r_best:
            r_best, q2, params = r, q2_trial, trial
    desc = {
        "base": params["base"],
        "direction": params["kind"],
        "omega": float(params["omega"]),
        "delta": float(math.exp(params["log_delta"])),
    }
    scale = float(np.abs(operator(q1)).max() + np.abs(q1).max() + 1.0)
    rounding = 16.0 * np.finfo(np.float64).eps * scale / float(np.abs(q1 - q2).max())
    return ModulusWitness(float(r_best), q1, q2, evaluations, desc, rounding)


def printed_rho(operator: GDCOperator, C_tau_tau: float = 0.0) -> dict[str, float]:
    """The left side of (3.2), ``gamma + k/4 L_kappa ||R||_inf + C_tau tau``, for ``operator``.

    ``"discrete"`` uses the operator's own (grid) ``L_kappa``; ``"continuum"`` the exact
    constant of the continuous Gaussian of the same bandwidth. ``||R||_inf`` as printed (the
    operator's sharper modulus uses ``||R+||_inf <= ||R||_inf``).
    """
    R_inf = float(np.abs(operator.R).max())
    m = operator.mollifier
    L_disc = operator.L_kappa()
    L_cont = L_kappa_continuum_exact(m.eps, operator.c)
    base = operator.gamma + C_tau_tau
    return {
        "discrete": base + operator.k / 4.0 * L_disc * R_inf,
        "continuum": base + operator.k / 4.0 * L_cont * R_inf,
        "L_kappa_discrete": L_disc,
        "L_kappa_continuum": L_cont,
        "R_inf": R_inf,
    }


@dataclass
class Theorem33Findings:
    """What :func:`theorem33_counterexample` found (see its docstring)."""

    settings: dict[str, Any]
    L_kappa: float
    L_kappa_continuum: float
    L_kappa_continuum_bound: float
    printed_rho: float
    printed_rho_continuum: float
    eps_needed: float
    witness: ModulusWitness
    fixed_sigma_max_ratio: float
    fixed_sigma_rounding: float
    fixed_sigma_ratio_constant_shift: float

    @property
    def hypothesis_met(self) -> bool:
        """Whether (3.2) can hold at these settings (already at ``tau = 0``)."""
        return self.printed_rho < 1.0 or self.printed_rho_continuum < 1.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        return {
            "settings": self.settings,
            "L_kappa": self.L_kappa,
            "L_kappa_continuum": self.L_kappa_continuum,
            "L_kappa_continuum_bound": self.L_kappa_continuum_bound,
            "printed_rho_at_tau0": self.printed_rho,
            "printed_rho_continuum_at_tau0": self.printed_rho_continuum,
            "eps_needed_for_rho_below_1": self.eps_needed,
            "witness": self.witness.summary(),
            "fixed_sigma_max_ratio": self.fixed_sigma_max_ratio,
            "fixed_sigma_rounding": self.fixed_sigma_rounding,
            "fixed_sigma_ratio_constant_shift": self.fixed_sigma_ratio_constant_shift,
        }


def random_mdp(
    n_states: int, grid: ArrayLike, rng: np.random.Generator, reward_scale: float = 1.0
) -> tuple[FloatArray, FloatArray]:
    """``(P, R)``: Dirichlet transitions and uniform rewards in ``[-reward_scale, reward_scale]``."""
    n = int(np.asarray(grid).size)
    P = rng.dirichlet(np.ones(n_states), size=(n_states, n))
    R = rng.uniform(-reward_scale, reward_scale, size=(n_states, n))
    return P, R


def theorem33_counterexample(
    *,
    gamma: float = 0.99,
    k: float = 1.0,
    c: float = 1.0,
    eps: float = 1e-3,
    eps_scale: float = 1.0 / math.sqrt(3.0),
    n_states: int = 3,
    points_per_eps: float = 2.0,
    reward_scale: float = 1.0,
    C_tau_tau: float = 0.0,
    seed: int = 0,
    n_restarts: int = 24,
    n_local: int = 24,
) -> Theorem33Findings:
    """Check Theorem 3.3 at the source's settings on a random finite MDP.

    Settings: ``gamma = 0.99``, ``k = 1`` (Table 9; ``k = 5, c = 0.5`` for Table 10),
    ``eps = 1e-3`` times the feature std of a uniform action on ``[-1, 1]``
    (``1/sqrt(3)``), rewards uniform in ``[-1, 1]``, action grid ``[-1, 1]`` with
    ``points_per_eps`` points per bandwidth. Findings:

    (a) ``L_kappa`` of the grid and of the continuum, and the printed
        ``rho = gamma + k/4 L_kappa ||R||_inf + C_tau tau`` with each (even at ``tau = 0`` it is
        far above 1: the hypothesis cannot be met), and the bandwidth (3.2) would need;
    (b) a pair found by :func:`search_modulus` with ratio ``> 1``: the operator is not a
        contraction there either;
    (c) with ``sigma`` frozen at ``sigma(Q1)`` the search never exceeds ``gamma`` and a
        constant shift attains it.
    """
    rng = np.random.default_rng(seed)
    eps_abs = eps * eps_scale
    h = eps_abs / points_per_eps
    n = round(2.0 / h) + 1
    grid = np.linspace(-1.0, 1.0, n)
    P, R = random_mdp(n_states, grid, rng, reward_scale)
    op = GDCOperator(P, R, gamma, grid, k=k, c=c, eps=eps_abs)
    rho = printed_rho(op, C_tau_tau)
    witness = search_modulus(op, seed=seed, n_restarts=n_restarts, n_local=n_local)

    frozen = op.with_fixed_sigma(op.sigma(witness.Q1))
    fixed = search_modulus(
        frozen, seed=seed + 1, n_restarts=max(4, n_restarts // 2), n_local=n_local // 2
    )
    shift_ratio = pair_ratio(frozen, witness.Q1, witness.Q1 + 1e-3)
    return Theorem33Findings(
        settings={
            "gamma": gamma,
            "k": k,
            "c": c,
            "eps": eps,
            "eps_abs": eps_abs,
            "grid_points": n,
            "n_states": n_states,
            "R_inf": rho["R_inf"],
            "R_pos_inf": float(op.R_pos.max()),
            "C_tau_tau": C_tau_tau,
            "seed": seed,
        },
        L_kappa=rho["L_kappa_discrete"],
        L_kappa_continuum=rho["L_kappa_continuum"],
        L_kappa_continuum_bound=L_kappa_continuum(eps_abs, c),
        printed_rho=rho["discrete"],
        printed_rho_continuum=rho["continuum"],
        eps_needed=eps_needed_for_contraction(gamma, k, c, float(op.R_pos.max()), C_tau_tau),
        witness=witness,
        fixed_sigma_max_ratio=fixed.ratio,
        fixed_sigma_rounding=fixed.rounding,
        fixed_sigma_ratio_constant_shift=shift_ratio,
    )


# --------------------------------------------------------------------------- Algorithm 1
@dataclass
class Algorithm1Witness:
    """What :func:`algorithm1_counterexample` found.

    Attributes:
        operator: the ``evaluate_at="next"``, greedy-``a'`` operator (``kappa0`` set).
        rho: :func:`printed_rho` of it (``"discrete"``, ``"continuum"``): the hypothesis.
        hypothesis_met: both values of ``rho`` are ``< 1``.
        deltas, sup_norms, ratios: per ``delta``, the pair's ``||Q1 - Q2||_inf`` (computed,
            must equal ``delta``) and ``||T Q1 - T Q2|| / ||Q1 - Q2||``.
        pairs: the ``(Q1, Q2)`` tables per ``delta``.
        kappa_at_peaks, sigma_jump: ``kappa`` at the two near-tied greedy actions of the next
            state, and ``|sigma(peak 1) - sigma(peak 2)|``.
        log_slope: least-squares slope of ``log ratio`` against ``log delta`` (``-1``: the
            ratio grows like ``1/delta``).
    """

    operator: GDCOperator
    rho: dict[str, float]
    hypothesis_met: bool
    deltas: list[float]
    sup_norms: list[float]
    ratios: list[float]
    pairs: list[tuple[FloatArray, FloatArray]]
    kappa_at_peaks: tuple[float, float]
    sigma_jump: float
    log_slope: float

    @property
    def max_ratio(self) -> float:
        """The largest ratio over the ``deltas``."""
        return float(max(self.ratios))

    def summary(self) -> dict[str, Any]:
        """JSON-friendly numbers (no arrays)."""
        op = self.operator
        return {
            "rho_discrete": self.rho["discrete"],
            "rho_continuum": self.rho["continuum"],
            "hypothesis_met": self.hypothesis_met,
            "gamma": op.gamma,
            "k": op.k,
            "c": op.c,
            "eps": op.mollifier.eps,
            "kappa0": op.kappa0,
            "grid_points": op.mollifier.n,
            "R_inf": self.rho["R_inf"],
            "deltas": self.deltas,
            "sup_norms": self.sup_norms,
            "ratios": self.ratios,
            "kappa_at_peaks": list(self.kappa_at_peaks),
            "sigma_jump": self.sigma_jump,
            "log_slope": self.log_slope,
        }


def algorithm1_counterexample(
    *,
    gamma: float = 0.5,
    k: float = 5.0,
    c: float = 0.5,
    eps: float = 0.25,
    n: int = 81,
    reward_share: float = 0.1,
    deltas: Sequence[float] = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6),
) -> Algorithm1Witness:
    """Refute Theorem 3.3 for Algorithm 1's switch (``sigma`` at the greedy next action).

    MDP: two states that swap (``P[0, :, 1] = P[1, :, 0] = 1``), reward ``r`` everywhere,
    with ``r`` set so that ``k/4 L_kappa ||R||_inf = reward_share (1 - gamma)``: (3.2) holds
    with ``rho = gamma + reward_share (1 - gamma) < 1`` (checked with the grid's and the
    continuum's ``L_kappa``). ``Q1(1, .)`` has two peaks of equal height, a sharp one at
    ``a = -0.5`` (curvature 40) and a flat one at ``a = 0.5`` (curvature 1), the sharp one
    raised by ``delta/2`` at its grid point; ``Q2 = Q1 + delta`` at the flat peak's grid
    point. ``||Q1 - Q2||_inf = delta``, but the greedy next action jumps from the sharp to the
    flat peak, so ``sigma(s', a')`` jumps by ``sigma_jump`` (``kappa0`` sits halfway between
    the two risks) and ``T Q`` at state 0 by about ``sigma_jump r``: the ratio grows like
    ``1/delta`` and exceeds 1 for small ``delta``. No modulus exists.

    Example:
        >>> w = algorithm1_counterexample(deltas=(1e-3, 1e-6))
        >>> w.hypothesis_met, w.ratios[1] > 100 * w.ratios[0] > 1
        (True, True)
    """
    grid = np.linspace(-1.0, 1.0, n)
    P = np.zeros((2, n, 2))
    P[0, :, 1] = P[1, :, 0] = 1.0
    probe = GDCOperator(P, np.ones((2, n)), gamma, grid, k=k, c=c, eps=eps)
    L = max(probe.L_kappa(), L_kappa_continuum_exact(eps, c))
    r = reward_share * (1.0 - gamma) / (k / 4.0 * L)
    R = np.full((2, n), r)
    i_sharp, i_flat = int(np.argmin(np.abs(grid + 0.5))), int(np.argmin(np.abs(grid - 0.5)))
    base = np.where(grid < 0, -20.0 * (grid + 0.5) ** 2, -0.5 * (grid - 0.5) ** 2)
    kap = probe.mollifier.kappa(base, c)
    k_sharp, k_flat = float(kap[i_sharp]), float(kap[i_flat])
    op = GDCOperator(
        P, R, gamma, grid, k=k, c=c, eps=eps, kappa0=0.5 * (k_sharp + k_flat), evaluate_at="next"
    )
    rho = printed_rho(op)
    sig = op.sigma(np.vstack([np.zeros(n), base]))[1]
    ds, norms, ratios, pairs = [], [], [], []
    for delta in deltas:
        Q1 = np.vstack([np.zeros(n), base])
        Q1[1, i_sharp] += 0.5 * delta
        Q2 = Q1.copy()
        Q2[1, i_flat] += delta
        ds.append(float(delta))
        norms.append(float(np.abs(Q1 - Q2).max()))
        ratios.append(pair_ratio(op, Q1, Q2))
        pairs.append((Q1, Q2))
    slope = float(np.polyfit(np.log(ds), np.log(ratios), 1)[0]) if len(ds) > 1 else math.nan
    return Algorithm1Witness(
        operator=op,
        rho=rho,
        hypothesis_met=bool(rho["discrete"] < 1.0 and rho["continuum"] < 1.0),
        deltas=ds,
        sup_norms=norms,
        ratios=ratios,
        pairs=pairs,
        kappa_at_peaks=(k_sharp, k_flat),
        sigma_jump=float(abs(sig[i_sharp] - sig[i_flat])),
        log_slope=slope,
    )
