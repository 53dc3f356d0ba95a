"""What every claim check of :func:`~gdc_theory.report.verify` shares: verdicts and results.

Contents:
    * :class:`CheckInputs` - what every check reads: the critic and its batch, the
      configuration, the seed, the environment's numbers and the source's discount. Each
      claim module adds its own settings (``Lemma31Settings``, ...).
    * :class:`ClaimResult` - one checkable statement of the source, quoted with its hypotheses:
      verdict ``"holds"``, ``"false"`` (with a witness that meets the hypotheses), ``"vacuous"``
      or ``"not applicable"`` (``"error"`` when a check could not run), and the numbers.
    * :func:`decide` - the verdict from two computed facts (hypotheses met, conclusion holds).
    * :func:`guard` - runs one check and turns an exception into an ``"error"`` result.
    * :func:`jsonable` - plain JSON values (non-finite floats as strings).
    * :func:`sci` - a setting in short scientific notation (``1e-3``) for a statement.
    * :data:`Verdict`, :data:`VERDICTS` - the verdicts.
    * :data:`Kind`, :data:`KINDS` - what a row tests: the source's statement, a step of its
      proof, a premise it uses without stating, a corrected statement, or the project's own
      code (with the words the report prints for each).
"""

from __future__ import annotations

import math
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

if TYPE_CHECKING:
    import torch

    from gdc_wrappers.config import GDCConfig

__all__ = [
    "KINDS",
    "VERDICTS",
    "CheckInputs",
    "ClaimResult",
    "Kind",
    "Verdict",
    "decide",
    "guard",
    "jsonable",
    "sci",
]

Verdict = Literal["holds", "false", "vacuous", "not applicable", "error"]
VERDICTS = ("holds", "false", "vacuous", "not applicable", "error")

Kind = Literal["statement", "proof step", "premise", "corrected", "project"]
#: What a row tests, and how the report says it.
KINDS: dict[str, str] = {
    "statement": "the source's statement, under the reading given",
    "proof step": "a step of the source's proof, not the theorem itself",
    "premise": "a premise the source's argument needs but never states",
    "corrected": "a corrected statement (this toolkit's, not the source's)",
    "project": "the project's own code (GDC's estimators), not a claim of the source",
}


# --------------------------------------------------------------------------- results
def jsonable(x: Any) -> Any:
    """Plain JSON values: non-finite floats become the strings ``"inf"``, ``"-inf"``, ``"nan"``."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        v = float(x)
        if math.isfinite(v):
            return v
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if x is None or isinstance(x, str):
        return x
    return repr(x)


@dataclass
class ClaimResult:
    """One claim of the source, as a checkable statement, and what the check found.

    Attributes:
        claim: a short name (``"Theorem 3.3 (Algorithm 1)"``).
        statement: the exact statement checked: the source's words (quoted) and the reading
            under which it is checked.
        verdict: ``"holds"``; ``"false"`` (hypotheses met, conclusion fails: ``witness`` given,
            and checked against the hypotheses); ``"vacuous"`` (the hypotheses cannot be met at
            the stated settings); ``"not applicable"``; ``"error"`` (the check did not run).
        numbers: the measured quantities.
        witness: the counterexample of a ``"false"`` verdict (``None`` otherwise).
        hypotheses: the hypotheses, in words.
        notes: what the verdict means and what holds instead.
        kind: what the row tests (:data:`KINDS`): ``"statement"``, ``"proof step"``,
            ``"premise"``, ``"corrected"`` or ``"project"``.
        reading: the reading of the source's words under which the verdict was reached (where
            two are natural, each gets its own row and names the other).
        critic: the critic the row's numbers come from, in words (``""`` when the row uses
            none); :func:`~gdc_theory.report.verify` compares it with the one it was given.
    """

    claim: str
    statement: str
    verdict: Verdict
    numbers: dict[str, Any] = field(default_factory=dict)
    witness: dict[str, Any] | None = None
    hypotheses: str = ""
    notes: str = ""
    kind: Kind = "statement"
    reading: str = ""
    critic: str = ""

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict must be one of {VERDICTS}, received {self.verdict!r}")
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {tuple(KINDS)}, received {self.kind!r}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly copy."""
        return jsonable(
            {
                "claim": self.claim,
                "statement": self.statement,
                "verdict": self.verdict,
                "numbers": self.numbers,
                "witness": self.witness,
                "hypotheses": self.hypotheses,
                "notes": self.notes,
                "kind": self.kind,
                "reading": self.reading,
                "critic": self.critic,
            }
        )


@dataclass(frozen=True)
class CheckInputs:
    """What every check of :func:`~gdc_theory.report.verify` reads (built by ``verify``).

    Attributes:
        critic: the critic of the critic-based checks, called ``critic(obs, actions) -> (B,)``.
        config: the GDC configuration (``k``, ``c``, the mollifier and its ``eps``).
        obs: the batch of states, ``(B, obs_dim)``.
        actions: the batch of actions, ``(B, act_dim)``.
        seed: seed of every random choice.
        quick: small searches and sample sizes.
        R_inf: ``||R||_inf`` of the environment, per step.
        dynamic_critic: the critic of Proposition 4.1's rollouts on
            ``GDC/DynamicOptimalTrap-v0``.
        dynamic_critic_kind: which critic that is, in words.
        critic_kind: which critic ``critic`` is, in words.
        dQ_min: Proposition 4.1's minimum value drop at failure (the crash penalty of the
            rollouts' environment).
        gamma: the source's discount: Theorem 3.3 at the source's settings and with a fixed
            sigma, and App. K's margin.
    """

    critic: torch.nn.Module
    config: GDCConfig
    obs: torch.Tensor
    actions: torch.Tensor
    seed: int
    quick: bool
    R_inf: float
    dynamic_critic: torch.nn.Module
    dynamic_critic_kind: str
    dQ_min: float
    gamma: float = 0.99
    critic_kind: str = "the critic given"


def sci(x: float) -> str:
    """``x`` in scientific notation with the fewest digits that give it back, no padding.

    Example:
        >>> sci(1e-3), sci(1.5e-4)
        ('1e-3', '1.5e-4')
    """
    return np.format_float_scientific(x, trim="-", exp_digits=1)


def decide(hypotheses_met: bool, conclusion_holds: bool) -> Verdict:
    """The verdict from two computed facts: ``vacuous`` / ``holds`` / ``false``."""
    if not hypotheses_met:
        return "vacuous"
    return "holds" if conclusion_holds else "false"


def guard(
    claim: str, statement: str, fn: Callable[[], ClaimResult | list[ClaimResult]]
) -> list[ClaimResult]:
    """``fn()`` as a list of results; an exception becomes one ``"error"`` result of ``claim``
    (so one failing check never hides the others)."""
    try:
        out = fn()
    except Exception as exc:  # each check reports its own failure
        tb = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return [ClaimResult(claim, statement, "error", {"error": tb})]
    return out if isinstance(out, list) else [out]
