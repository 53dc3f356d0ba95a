"""Render ``THEORY.md`` from the JSON report of ``gdc verify --json``.

Usage::

    gdc verify --quick --json report.json
    python -m gdc_theory.render report.json results/benchmarks/mutate_theory.json > THEORY.md

:func:`render_theory` takes the report as a dict (``VerificationReport.to_dict()`` or the
parsed JSON) and returns the Markdown text. Every statement, verdict and number comes from the
report; timings are left out so that the text depends only on the computation. Numbers are
printed with four significant digits.
"""

from __future__ import annotations

import json
import sys
from typing import Any

from gdc_theory.claims.base import KINDS

__all__ = ["render_theory"]

_HEADER = """# What holds in the theory of GDC, and what does not

This file is generated from the report of `gdc verify --quick --json` by
`python -m gdc_theory.render` (a test fails when it differs from a fresh run). For each claim
of the source paper (Lemma 3.1, Lemma 3.2, Theorem 3.3, Proposition 4.1, the App. K margin) it
gives the exact statement checked, quoted from the source with its hypotheses, and one verdict:

* **holds** - the hypotheses are met and the conclusion holds on everything checked;
* **false** - the hypotheses are met and the conclusion fails: a witness is given, and it was
  checked against the hypotheses before it was reported;
* **vacuous** - the hypotheses cannot be met at the stated settings;
* **not applicable** - the setting the claim needs does not arise (or does not exist yet).

Each row also says what it tests (the table's second column): the source's **statement**
under the reading given; a **proof step** of the source (refuting it does not refute the
theorem); a **premise** the source's argument needs but never states; a **corrected**
statement (this toolkit's); or the **project**'s own code (GDC's estimators, not a claim of the
source). Where two readings of the source's words are natural, each has its own row and names
the other. "Certified" is used only for bounds the toolkit has proven or verified.

No verdict is written down anywhere: each is computed from the numbers. Reproduce:

```
gdc verify --quick --json report.json     # this file's numbers (Table 10 preset, seed 0)
python -m gdc_theory.render report.json results/benchmarks/mutate_theory.json > THEORY.md
gdc verify --quick --preset relu          # Gaussian-mollified ReLU critic (eps = 0.05)
gdc verify --json full.json               # full size: [obs+act, 256, 256, 1], longer searches
pytest -k theory                          # the tests behind every verdict
python benchmarks/mutate_theory.py --json results/benchmarks/mutate_theory.json  # slow
```

Where the code lives (one module per claim family):

| claim | module |
|---|---|
| Lemma 3.1 (exact mollifier); Theorem 3.3 premise (no mollifier) | `gdc_theory/mollified_risk.py` |
| Lemma 3.1 for the Monte-Carlo estimators GDC runs | `gdc_theory/estimator_risk.py` |
| Lemma 3.2 (gradient) | `gdc_theory/gradient_lipschitz.py` (layers: `gdc_theory/mlp.py`) |
| Lemma 3.2 (Hessian, both readings) | `gdc_theory/hessian_lipschitz.py`, `gdc_theory/symbolic.py` |
| Theorem 3.3 (source settings, Algorithm 1 both readings, eq. 2.4, fixed sigma) | `gdc_theory/contraction.py` |
| Theorem 3.3 proof, E.3 (additive lag); Theorem 3.3 (inexact iteration) | `gdc_theory/lag.py` |
| Proposition 4.1 (printed, corrected on exact models) | `gdc_theory/safety_margin.py` |
| Proposition 4.1 (rollouts, calibrated margin) | `gdc_theory/rollout_margin.py` |
| App. K margin | `gdc_theory/margin.py` |
| the report, `gdc verify`, this file | `gdc_theory/report.py`, `gdc_wrappers/cli/verify.py`, `gdc_theory/render.py` |

Notation: `L_a` is the action-Lipschitz constant of Q (`sup ||grad_a Q||`, Lemma 3.2's
`L_{grad Q^eps}`); `H_norm` is Proposition 4.1's `L_{grad Q}`, the Lipschitz constant of
`grad Q` (a Hessian norm).
"""


def _fmt(v: Any) -> str:
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {_fmt(x)}" for k, x in v.items()) + "}"
    return str(v)


def _numbers(d: dict[str, Any] | None) -> list[str]:
    if not d:
        return []
    return [f"  * `{k}`: {_fmt(v)}" for k, v in d.items() if "seconds" not in k]


def _table(claims: list[dict[str, Any]]) -> list[str]:
    rows = ["| claim | tests | verdict |", "|---|---|---|"]
    rows += [f"| {c['claim']} | {c.get('kind', '')} | **{c['verdict']}** |" for c in claims]
    return rows


def _mutation(m: dict[str, Any]) -> list[str]:
    rows = m.get("mutants", [])
    caught = sum(r["outcome"] == "caught" for r in rows)
    out = [
        "## Mutation run",
        "",
        f"`python benchmarks/mutate_theory.py`: {caught} of {len(rows)} mutants of `gdc_theory/` "
        "caught by `pytest -k theory` with the comparison against this file deselected (one "
        "edit at a time: a tolerance on the wrong side, a constant halved, an off-by-one, a "
        "sign).",
        "",
        "| mutant | file | outcome | caught by (or why it is equivalent) |",
        "|---|---|---|---|",
    ]
    out += [
        f"| {r['name']} | `{r['path']}` | {r['outcome']} | "
        f"{r.get('caught_by') or r.get('equivalent', '')} |"
        for r in rows
    ]
    return [*out, ""]


def render_theory(report: dict[str, Any], mutation: dict[str, Any] | None = None) -> str:
    """``THEORY.md`` text for a report dict (``VerificationReport.to_dict()`` or its JSON), with
    the mutation run's results (the JSON of ``benchmarks/mutate_theory.py --json``) when given."""
    settings = report.get("settings", {})
    claims = report["claims"]
    out = [_HEADER.rstrip(), ""]
    cfg = settings.get("config", {})
    out.append(
        f"Settings of this run: `quick={settings.get('quick')}`, `seed={settings.get('seed')}`, "
        f"critic {settings.get('critic')}, preset `{cfg.get('source', '')}` "
        f"(k = {_fmt(cfg.get('k'))}, c = {_fmt(cfg.get('c'))}, mollifier "
        f"`{cfg.get('mollifier')}`), `||R||_inf = {_fmt(settings.get('R_inf'))}`."
    )
    out += ["", "## Verdicts", "", *_table(claims), ""]
    for c in claims:
        out += [f"## {c['claim']}: {c['verdict']}", ""]
        out += [f"**Statement checked.** {c['statement']}", ""]
        if c.get("kind"):
            out += [f"**What it tests.** {KINDS.get(c['kind'], c['kind'])}.", ""]
        if c.get("reading"):
            out += [f"**Reading.** {c['reading']}", ""]
        if c.get("critic"):
            out += [f"**Critic.** {c['critic']}", ""]
        if c.get("hypotheses"):
            out += [f"**Hypotheses.** {c['hypotheses']}", ""]
        if c.get("notes"):
            out += [f"**What it means.** {c['notes']}", ""]
        out += ["**Numbers.**", "", *_numbers(c.get("numbers")), ""]
        if c.get("witness"):
            out += ["**Witness.**", "", *_numbers(c["witness"]), ""]
    if mutation is not None:
        out += _mutation(mutation)
    return "\n".join(out).rstrip() + "\n"


def main(argv: list[str] | None = None) -> int:
    """``python -m gdc_theory.render REPORT.json``: print ``THEORY.md`` to stdout."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) not in (1, 2):
        print("usage: python -m gdc_theory.render REPORT.json [MUTATION.json]", file=sys.stderr)
        return 2
    with open(args[0], encoding="utf-8") as fh:
        report = json.load(fh)
    mutation = None
    if len(args) == 2:
        with open(args[1], encoding="utf-8") as fh:
            mutation = json.load(fh)
    sys.stdout.write(render_theory(report, mutation))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
