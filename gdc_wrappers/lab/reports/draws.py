"""Every draw of a Table 3 row: the records of any experiment that trained as Table 3 did.

Success per seed on the Optimal Trap is nearly all-or-nothing, and which seeds learn to
finish is redrawn by anything that changes the floating-point path of training (another
commit with the same expected update, another kind of CPU). Several experiments train
some of Table 3's rows with exactly Table 3's settings and only measure something else
afterwards (``fig2c``'s kappa rollouts, ``warmstart``'s A-GDC and ``gdc-fixed`` rows,
``horizon``'s ``x1`` jobs, the default points of the ``sensitivity`` grid). Pooling
them gives each row more seeds than one experiment has.

Two records are the same training when their variant and their setting agree once the
keys that only change the measurement (:data:`EVALUATION_KEYS`) are dropped and the GDC
config is resolved to its values (an explicit ``{"eta": 0.05}`` equals the default).
Records of the same training and seed that agree in every recorded number are one run
stored twice (same commit, same CPU kind), and count once; otherwise they are
independent draws. The pooling is after the fact, across commits, and says so.
"""

from __future__ import annotations

import dataclasses
import json
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..records import load_results
from ..settings import config_for, row_label
from .stats import ci, fmt, md_table

#: Setting keys that change what a job measures after training, not how it trains.
EVALUATION_KEYS = frozenset(
    {
        "label",
        "eval_episodes",
        "eval_risks",
        "keep_paths",
        "field_size",
        "kappa_episodes",
        "kappa_risk",
        "margin_check",
    }
)

#: A seed "finishes" when it reaches the goal in at least this share of its episodes.
FINISH_SHARE = 0.5


def finishes(record: Mapping[str, Any]) -> bool:
    """Whether a run finishes: success at the training risk >= :data:`FINISH_SHARE`."""
    return float(record["result"]["success_rate"]) >= FINISH_SHARE


def reached_goal_in_training(record: Mapping[str, Any]) -> bool | None:
    """Whether a run had a successful training episode (``None``: its record predates
    ``training_episodes``)."""
    counts = record["result"].get("training_episodes")
    return None if counts is None else counts["successes"] > 0


def training_signature(job: Mapping[str, Any]) -> str:
    """The variant and the training inputs of a job record's ``job`` entry, as one string."""
    setting = {k: v for k, v in job["setting"].items() if k not in EVALUATION_KEYS}
    config = dataclasses.asdict(config_for(setting))
    setting.pop("config", None)
    setting.pop("estimator", None)  # resolved into the config above
    return json.dumps(
        {"variant": job["variant"], "setting": setting, "config": config},
        sort_keys=True,
        default=str,
    )


def _fingerprint(record: Mapping[str, Any]) -> str:
    """The recorded numbers of a run's outcome that every experiment measures alike (the
    evaluation at the training risk, the controller's final state): equal only for one
    run stored twice. ``by_risk`` is left out: its keys follow each experiment's
    evaluation grid, so the same run evaluated on two grids would look like two."""
    res = record["result"]
    keys = ("success_rate", "violation_rate", "mean_return", "gdc_final")
    return json.dumps({k: res.get(k) for k in keys}, sort_keys=True, default=str)


def trap_records(cache_root: str | Path) -> list[dict[str, Any]]:
    """Every Optimal Trap job record under ``cache_root`` (``results/cache/<budget>``)."""
    root = Path(cache_root)
    records: list[dict[str, Any]] = []
    if not root.is_dir():
        return records
    for folder in sorted(p for p in root.iterdir() if (p / "trap").is_dir()):
        for r in load_results(folder, "trap"):
            r = dict(r)
            r["draw"] = folder.name
            records.append(r)
    return records


def _stored_first(record: Mapping[str, Any], held: Mapping[str, Any], reference: str) -> bool:
    """Whether ``record`` rather than ``held`` (one run stored twice) names the draw: the
    reference experiment's copy, else the copy that finished first."""
    if held.get("draw") == reference:
        return False
    if record.get("draw") == reference:
        return True
    return str(record.get("finished_at", "")) < str(held.get("finished_at", ""))


def pooled_draws(
    records: Sequence[dict[str, Any]], reference: str = "table3"
) -> dict[str, dict[str, Any]]:
    """Per row of the ``reference`` experiment: its seeds pooled over every draw.

    ``records`` carry ``"draw"`` (the experiment folder they came from, as
    :func:`trap_records` sets it). A row's pool holds every record whose
    :func:`training_signature` equals that of the row's reference records, one per
    distinct run (a run stored by several experiments counts under the reference, else
    under the experiment that stored it first). Returns, per row: ``draws`` (experiment -> seeds contributed),
    ``success`` (mean and 95% bootstrap CI over seeds, in %), ``finished`` / ``n`` (seeds
    with success >= :data:`FINISH_SHARE`), and, for rows other than ``sac``, Fisher's
    exact test of finishing seeds against SAC's pool (``p_vs_sac``, two-sided).
    """
    from scipy.stats import fisher_exact

    signatures: dict[str, str] = {}
    for r in records:
        if r.get("draw") == reference:
            signatures.setdefault(
                row_label(r["job"]["variant"], r["job"]["setting"]), training_signature(r["job"])
            )
    by_signature = {sig: row for row, sig in signatures.items()}
    pools: dict[str, dict[str, dict[str, Any]]] = {row: {} for row in signatures}
    for r in records:
        row = by_signature.get(training_signature(r["job"]))
        if row is None:
            continue
        key = f"{r['job']['seed']}|{_fingerprint(r)}"
        held = pools[row].get(key)
        if held is None or _stored_first(r, held, reference):
            pools[row][key] = r
    out: dict[str, dict[str, Any]] = {}
    for row, pool in pools.items():
        runs = sorted(pool.values(), key=lambda r: (str(r.get("draw")), r["job"]["seed"]))
        rates = [float(r["result"]["success_rate"]) for r in runs]
        success = ci(rates)
        out[row] = {
            "draws": dict(Counter(str(r.get("draw")) for r in runs)),
            "n": len(rates),
            "finished": sum(finishes(r) for r in runs),
            "success": {k: (100.0 * v if k != "n" else v) for k, v in success.items()},
        }
    sac = out.get("sac")
    for row, res in out.items():
        if sac is None or row == "sac":
            res["p_vs_sac"] = None
            continue
        table = [
            [sac["finished"], sac["n"] - sac["finished"]],
            [res["finished"], res["n"] - res["finished"]],
        ]
        res["p_vs_sac"] = float(fisher_exact(table)[1])
    return out


def reach_and_finish(records: Sequence[dict[str, Any]]) -> dict[str, dict[str, int]]:
    """Per variant, over every run whose record holds ``training_episodes``: whether it
    reached the goal while training (at least one successful training episode) against
    whether it finishes at evaluation (nominal success >= :data:`FINISH_SHARE`).

    Each distinct run counts once: records of one variant and seed with the same
    outcome to the last bit are one computation, even under settings that differ only
    where they cannot matter (Lanczos with ``m = 2`` and ``m = 5`` on a 2-D action).
    Returns, per variant, ``n`` and the four cells ``reached_finished``,
    ``reached_failed``, ``never_finished``, ``never_failed``.
    """
    seen: set[str] = set()
    out: dict[str, dict[str, int]] = {}
    for r in records:
        reached = reached_goal_in_training(r)
        if reached is None:
            continue
        key = f"{r['job']['variant']}|{r['job']['seed']}|{_fingerprint(r)}"
        if key in seen:
            continue
        seen.add(key)
        cell = f"{'reached' if reached else 'never'}_{'finished' if finishes(r) else 'failed'}"
        cells = out.setdefault(
            r["job"]["variant"],
            {
                "n": 0,
                "reached_finished": 0,
                "reached_failed": 0,
                "never_finished": 0,
                "never_failed": 0,
            },
        )
        cells["n"] += 1
        cells[cell] += 1
    return out


def reach_markdown(results_dir: str | Path, budget: str = "small") -> list[str]:
    """The :func:`reach_and_finish` table for ``results_markdown`` (empty without counts)."""
    table = reach_and_finish(trap_records(Path(results_dir) / "cache" / budget))
    if not table:
        return []
    return md_table(
        f"Reaching the goal while training against finishing (budget `{budget}`: every run "
        "whose record counts its training episodes, any experiment; not in the source)",
        [
            "variant",
            "runs",
            "reached the goal in training",
            "of those, finish",
            "never reached it",
            "of those, finish",
        ],
        (
            [
                v,
                c["n"],
                c["reached_finished"] + c["reached_failed"],
                c["reached_finished"],
                c["never_finished"] + c["never_failed"],
                c["never_finished"],
            ]
            for v, c in sorted(table.items())
        ),
    )


def draws_markdown(results_dir: str | Path, budget: str = "small") -> list[str]:
    """The pooled-draws table for ``results_markdown`` (empty without Table 3 records)."""
    records = trap_records(Path(results_dir) / "cache" / budget)
    if not any(r.get("draw") == "table3" for r in records):
        return []
    pooled = pooled_draws(records)
    if all(len(p["draws"]) < 2 for p in pooled.values()):
        return []  # no row was drawn more than once: nothing to add to Table 3
    order = sorted(pooled, key=lambda v: -pooled[v]["success"]["mean"])
    return md_table(
        f"Every draw of Table 3's rows (budget `{budget}`: records of any experiment that "
        "trained a row with Table 3's settings, pooled; not in the source)",
        [
            "variant",
            "draws (seeds)",
            "seeds",
            "success % (95% CI)",
            f"seeds finishing (success >= {FINISH_SHARE:.0%})",
            "Fisher p against SAC",
        ],
        (
            [
                v,
                ", ".join(f"{d} {n}" for d, n in pooled[v]["draws"].items()),
                pooled[v]["n"],
                fmt(pooled[v]["success"]),
                f"{pooled[v]['finished']}/{pooled[v]['n']}",
                "-" if pooled[v]["p_vs_sac"] is None else f"{pooled[v]['p_vs_sac']:.3f}",
            ]
            for v in order
        ),
    )
