"""Mutation run of ``gdc_theory``: does ``pytest -k theory`` catch a wrong bound?

Each mutant is one realistic slip in the toolkit's own code (a tolerance on the wrong side, a
constant halved, an off-by-one in an order statistic, a sign). For each one, in turn, the
script copies the tracked files of the repository to a temporary directory, applies that one
edit, and runs ``pytest -q -x -k theory`` there with the THEORY.md golden comparison
deselected (re-rendering THEORY.md after a bug would silence it, so it does not count as a
catch), and the docstring examples too unless ``--with-doctests`` (their numbers are written
down beside the code they check). A mutant is *caught* when some other test fails, *missed* when all pass (*error* when pytest
stops on an error that is not a failed test, twice).

Run ``python benchmarks/mutate_theory.py`` (``--only NAME ...`` for some mutants,
``--list`` to print them, ``--json OUT`` to write the outcomes, which
``python -m gdc_theory.render`` puts in THEORY.md). Slow (up to a minute per missed mutant); not part of the suite.
It exits 1 when a mutant is missed or does not apply.

Contents:
    * :class:`Mutant` - one edit: file, exact old text (must occur once), new text, why.
    * :data:`MUTANTS` - the mutants.
    * :func:`run_mutant` - the outcome of one mutant.
    * :func:`main` - the command line.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

__all__ = ["MUTANTS", "Mutant", "main", "run_mutant"]

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = "tests/theory/test_report.py::test_theory_md_is_rendered_from_the_quick_report"
DOCTESTS = "--deselect=tests/theory/test_doctests.py::test_theory_docstring_examples"


@dataclass(frozen=True)
class Mutant:
    """One edit of the toolkit: ``old`` (which must occur exactly once in ``path``) -> ``new``;
    ``equivalent`` says why a surviving mutant is equivalent in practice."""

    name: str
    path: str
    old: str
    new: str
    why: str
    equivalent: str = ""  # why no test can tell it apart, for a mutant that survives


MUTANTS: tuple[Mutant, ...] = (
    # --- the three the review found
    Mutant(
        "lipsdp-accept-tol-sign",
        "gdc_theory/gradient_lipschitz.py",
        "return bool(top <= -tol), top, tol",
        "return bool(top <= tol), top, tol",
        "tolerance direction: a certificate whose LMI is not negative definite is accepted",
    ),
    Mutant(
        "zero-order-constant-halved",
        "gdc_theory/estimator_risk.py",
        "c0 = g0 + 2.0 * config.c * op.mean(dim=1)",
        "c0 = g0 + config.c * op.mean(dim=1)",
        "constant factor: the zero-order estimator's sup-norm constant 2c -> c (unsound)",
    ),
    Mutant(
        "conformal-rank-off-by-one",
        "gdc_theory/rollout_margin.py",
        "k = math.ceil((1.0 - alpha) * (n + 1))",
        "k = math.ceil((1.0 - alpha) * n)",
        "off-by-one: the split-conformal rank without the +1 (under-covers)",
    ),
    # --- more of the same kinds, elsewhere
    Mutant(
        "lipsdp-solver-accept-tol-sign",
        "gdc_theory/gradient_lipschitz.py",
        "    if ok0:\n",
        "    if eig <= tol:\n",
        "tolerance direction: the solver's rho accepted without the strict margin",
        equivalent="equivalent in practice: it differs only when SCS's rho lands within 16 n eps_64 times the norm of M of the LMI's singular point (SCS's answers are off by ~1e-6 relative); a result it accepted would still fail the re-verification the tests apply to every certificate",
    ),
    Mutant(
        "modulus-slope-k-over-2",
        "gdc_theory/contraction.py",
        "return float(gamma + k / 4.0 * L_kappa * R_pos_inf)",
        "return float(gamma + k / 8.0 * L_kappa * R_pos_inf)",
        "constant factor: the sigmoid's slope k/4 -> k/8 in the certified modulus",
    ),
    Mutant(
        "gauss-d2-constant",
        "gdc_theory/mollified_risk.py",
        "GAUSS_D2_L1 = 4.0 * math.exp(-0.5) / math.sqrt(2.0 * math.pi)",
        "GAUSS_D2_L1 = 2.0 * math.exp(-0.5) / math.sqrt(2.0 * math.pi)",
        "constant factor: int |phi''| halved in the continuum bound of Lemma 3.1",
    ),
    Mutant(
        "inexact-tail-off-by-one",
        "gdc_theory/lag.py",
        "tail = b * (1.0 - rho**k) / (1.0 - rho) if sharp else b / (1.0 - rho)",
        "tail = b * (1.0 - rho ** (k - 1)) / (1.0 - rho) if sharp else b / (1.0 - rho)",
        "off-by-one: the inexact-iteration tail summed over k - 1 steps",
    ),
    Mutant(
        "corrected-upper-without-lag",
        "gdc_theory/safety_margin.py",
        "    return r_lo - move, r_hi + move\n",
        "    return r_lo - move, r_hi - move\n",
        "sign: the corrected upper bound subtracts the boundary's motion",
    ),
    Mutant(
        "c1-constant-drops-gradient",
        "gdc_theory/estimator_risk.py",
        "g1 = 1.0 if config.use_gradient else 0.0",
        "g1 = 0.0",
        "constant: the first-order C^1 constant without the gradient term",
    ),
    Mutant(
        "hessian-lip-eps-power",
        "gdc_theory/hessian_lipschitz.py",
        "up(up(c2) * L_a / eps**2)",
        "up(up(c2) * L_a / eps)",
        "wrong power: Lip(H_eps) bound with 1/eps in place of 1/eps^2",
    ),
)


def _copy_tree(dst: Path) -> None:
    files = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard"],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    ).stdout.split("\n")
    for rel in files:
        if not rel or not (ROOT / rel).is_file():
            continue
        out = dst / rel
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, out)


def run_mutant(m: Mutant, extra: list[str] | None = None) -> tuple[str, str, float]:
    """``(outcome, first failing test or reason, seconds)``; outcome ``caught``/``missed``/``stale``."""
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="gdc-mutant-") as tmp:
        dst = Path(tmp)
        _copy_tree(dst)
        target = dst / m.path
        text = target.read_text(encoding="utf-8")
        if text.count(m.old) != 1:
            return "stale", f"old text occurs {text.count(m.old)} times", 0.0
        target.write_text(text.replace(m.old, m.new), encoding="utf-8")
        env = dict(os.environ, PYTHONPATH=str(dst), PYTHONDONTWRITEBYTECODE="1")
        cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider"]
        cmd += ["-k", "theory", "--deselect", GOLDEN, *(extra or [])]
        for _attempt in range(2):  # an ERROR (collection, not a failed test) is retried once
            proc = subprocess.run(cmd, cwd=dst, env=env, capture_output=True, text=True)
            out = proc.stdout.splitlines()
            failed = [ln.split(" ", 1)[1] for ln in out if ln.startswith("FAILED ")]
            if proc.returncode == 0 or failed:
                break
        dt = time.perf_counter() - t0
        if proc.returncode == 0:
            return "missed", "", dt
        if not failed:
            errors = [ln for ln in out if ln.startswith("ERROR ")]
            return "error", (errors[0] if errors else f"rc {proc.returncode}")[:110], dt
        return "caught", failed[0].split(" - ")[0][:110], dt


def main(argv: list[str] | None = None) -> int:
    """Run the mutants and print one line each: caught/missed, the test that caught it."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--only", nargs="*", default=None, help="mutant names")
    p.add_argument("--list", action="store_true", help="print the mutants and exit")
    p.add_argument("--json", default=None, metavar="OUT", help="also write the outcomes as JSON")
    p.add_argument(
        "--with-doctests",
        action="store_true",
        help="let the docstring examples count as catches (default: deselected, like the "
        "golden file: a hard-coded example is re-written with the code)",
    )
    args = p.parse_args(argv)
    todo = [m for m in MUTANTS if args.only is None or m.name in args.only]
    if args.list:
        for m in todo:
            print(f"{m.name:32s} {m.path}: {m.why}")
        return 0
    bad = 0
    rows = []
    for m in todo:
        outcome, detail, dt = run_mutant(m, [] if args.with_doctests else [DOCTESTS])
        bad += outcome != "caught"
        print(f"{outcome:7s} {m.name:32s} {dt:6.1f} s  {detail}", flush=True)
        rows.append(
            {
                "name": m.name,
                "path": m.path,
                "why": m.why,
                "outcome": outcome,
                "caught_by": detail if outcome == "caught" else "",
                "equivalent": m.equivalent if outcome != "caught" else "",
            }
        )
    if args.json is not None:
        Path(args.json).write_text(json.dumps({"mutants": rows}, indent=2) + "\n")
    left_out = "golden THEORY.md comparison" + ("" if args.with_doctests else " and doctests")
    print(f"\n{len(todo) - bad}/{len(todo)} mutants caught ({left_out} deselected)")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
