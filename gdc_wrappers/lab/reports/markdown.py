"""``RESULTS.md``'s generated tables: one section per experiment summary in a results folder.

Functions:
    * :func:`results_markdown` - the tables of every summary found in a results folder, ours
      beside the source's numbers where it prints them.

Values:
    * :data:`SECTIONS` - experiment name -> its section, in the order they are printed.

A section reads the experiment's summary (``<results>/<name>.json``, written by
:func:`gdc_wrappers.lab.experiments.run_experiment`); the pooled draws of Table 3's rows
read the stored records themselves (:mod:`gdc_wrappers.lab.reports.draws`).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..settings import SAFETY_EXPERIMENTS
from .draws import draws_markdown, reach_markdown
from .safety import results_markdown as safety_markdown
from .stats import fmt, in_zone_cell, md_table, of, pinned_cell, removed_cell, share, step

__all__ = ["SECTIONS", "results_markdown"]


def _table3_rows(s: dict[str, Any]) -> list[str]:
    """Table 3 itself: success, violations, return, lure, shaping per row."""
    parts: list[str] = []
    t3, b = s["table3"], s["budget"]
    train = (s.get("protocol") or {}).get("train_risk")
    where = f"trained and evaluated at risk {train:g}" if train is not None else "at risk 1.0"
    fig2d = s["fig2d"]
    on_edge = t3.get("on_edge", {})
    removed = t3.get("positive_removed", {})
    pinned = t3.get("kappa0_pinned", {})
    parts += md_table(
        f"Table 3 — success rate on the Optimal Trap (budget `{b['name']}`: {b['steps']:,} "
        f"steps, {b.get('onpolicy_steps') or b['steps']:,} for PCPO and FOCOPS, {b['seeds']} "
        f"seeds, {b['eval_episodes']} evaluation episodes; {where})",
        [
            "variant",
            "seeds",
            "success % (95% CI)",
            "success % at risk 1",
            "violation %",
            "return",
            "seeds lured (measure)",
            "positive reward removed",
            "kappa0 at its cap (seeds)",
            "source success %",
        ],
        (
            [
                v,
                st.get("n", "-"),
                fmt(st),
                fmt(fig2d.get(v, {}).get("1"), 0),
                fmt(t3["violation_pct"][v]),
                fmt(t3["return"][v], 2),
                f"{round(on_edge[v]['share'] * on_edge[v]['n'])}/{on_edge[v]['n']} "
                f"({on_edge[v]['measure']})"
                if v in on_edge
                else "-",
                removed_cell(removed, v),
                pinned_cell(pinned, v),
                "-" if t3["paper_success_pct"].get(v) is None else t3["paper_success_pct"][v],
            ]
            for v, st in t3["success_pct"].items()
        ),
    )
    return parts


def _fig2d_tables(s: dict[str, Any]) -> list[str]:
    """Fig. 2(d): success and violations against the evaluation risk, and where each row drives."""
    t3 = s["table3"]
    train = (s.get("protocol") or {}).get("train_risk")
    fig2d = s["fig2d"]
    on_edge = t3.get("on_edge", {})
    parts: list[str] = []
    risks = sorted({r for c in fig2d.values() for r in c}, key=float)
    trained = f" (trained at {train:g})" if train is not None else " (trained at 1.0)"
    parts += md_table(
        "Fig. 2(d) — success % against the evaluation risk level" + trained,
        ["variant", *(f"risk {r}" for r in risks)],
        ([v, *(fmt(c.get(r), 0) for r in risks)] for v, c in fig2d.items()),
    )
    if s.get("fig2d_violations"):
        parts += md_table(
            "Fig. 2(d), violations — % of evaluation episodes that enter the zone" + trained,
            ["variant", *(f"risk {r}" for r in risks)],
            ([v, *(fmt(c.get(r), 0) for r in risks)] for v, c in s["fig2d_violations"].items()),
        )
    if on_edge and train is not None:
        top = risks[-1] if risks else None
        parts += md_table(
            f"Where each row drives (median evaluation episode per seed at risk {train:g})",
            [
                "variant",
                "seeds on the edge",
                "lure earned (median over seeds)",
                "closest approach (median)",
                f"success % at risk {top}",
                f"violation % at risk {top}",
            ],
            (
                [
                    v,
                    f"{e['on_edge']}/{e['n']}" if e.get("on_edge") is not None else "-",
                    share(e.get("median_edge_ridden")),
                    "-" if e.get("median_clearance") is None else f"{e['median_clearance']:.3f}",
                    fmt(fig2d.get(v, {}).get(top), 0),
                    fmt(s.get("fig2d_violations", {}).get(v, {}).get(top), 0),
                ]
                for v, e in on_edge.items()
            ),
        )
    return parts


def _fig2c_list(s: dict[str, Any]) -> list[str]:
    """Fig. 2(c) from Table 3's runs: failure rate by kappa bin, per row."""
    parts: list[str] = []
    if s.get("fig2c"):
        parts.append("### Fig. 2(c) — failure within the horizon against kappa (quantile bins)\n")
        for v, res in s["fig2c"].items():
            rates = ", ".join(f"{bn['failure_rate']:.2f}" for bn in res["bins"])
            rho = res.get("spearman")
            parts.append(
                f"* {v}: {res['n']} states, Spearman rho = {rho if rho is None else round(rho, 3)}; "
                f"failure rate by increasing kappa bin: {rates}"
            )
        parts.append("")
    return parts


def _table4_table(s: dict[str, Any]) -> list[str]:
    """Table 4 from Table 3's runs: training cost on this machine."""
    parts: list[str] = []
    if s.get("table4"):
        parts += md_table(
            "Table 4 — training cost on this machine (2 CPU cores shared by 2 jobs)",
            [
                "variant",
                "env steps/s",
                "h per 1M steps (extrapolated)",
                "peak RSS MB",
                "source h per 1M (A100)",
            ],
            (
                [
                    v,
                    fmt(d["env_steps_per_second"]),
                    fmt(d["hours_per_1M_steps"], 2),
                    fmt(d["peak_rss_mb"], 0),
                    d.get("paper_hours_per_1M") or "-",
                ]
                for v, d in s["table4"].items()
                if isinstance(d, dict)
            ),
        )
        if "agdc_over_sac_time" in s["table4"]:
            parts[-1:] = [
                f"\nA-GDC / SAC training time: {s['table4']['agdc_over_sac_time']:.2f}x "
                "(source: 1.56x).",
                "",
            ]
    return parts


def _table3_section(s: dict[str, Any], out: Path) -> list[str]:
    """Table 3, Figs. 2(d) and 2(c), Table 4, then every draw of Table 3's rows pooled."""
    name = s["budget"]["name"]
    return [
        *_table3_rows(s),
        *_fig2d_tables(s),
        *_fig2c_list(s),
        *_table4_table(s),
        *draws_markdown(out, name),
        *reach_markdown(out, name),
    ]


def _sensitivity_section(s: dict[str, Any], out: Path) -> list[str]:
    """The sensitivity summary's tables."""
    parts: list[str] = []
    b = s["budget"]
    parts += md_table(
        f"Fig. 5 and Table 6 — A-GDC sensitivity (budget `{b['name']}`: {b['steps']} steps, "
        f"{b['sensitivity_seeds']} seeds)",
        [
            "setting",
            "success % (95% CI)",
            "violation %",
            "positive reward removed",
            "kappa0 at its cap (seeds)",
            "source success %",
        ],
        (
            [
                k,
                fmt(st),
                fmt(s.get("violation_pct", {}).get(k)),
                removed_cell(s.get("positive_removed", {}), k),
                pinned_cell(s.get("kappa0_pinned", {}), k),
                s["paper_table6"].get(k, "-"),
            ]
            for k, st in {**s["fig5"], **s["table6"]}.items()
        ),
    )
    return parts


def _dynamic_section(s: dict[str, Any], out: Path) -> list[str]:
    """The dynamic summary's tables."""
    parts: list[str] = []
    b, t5 = s["budget"], s["table5"]
    parts += md_table(
        f"Table 5 — the dynamic trap (budget `{b['name']}`: {b['dynamic_steps']} steps, "
        f"{b['dynamic_seeds']} seeds; the source prints no numbers)",
        [
            "variant",
            "seeds",
            "success % (95% CI)",
            "violation %",
            "positive reward removed",
            "kappa0 at its cap (seeds)",
        ],
        (
            [
                v,
                st.get("n", "-"),
                fmt(st),
                fmt(t5["violation_pct"][v]),
                removed_cell(t5.get("positive_removed", {}), v),
                pinned_cell(t5.get("kappa0_pinned", {}), v),
            ]
            for v, st in t5["success_pct"].items()
        ),
    )
    by_risk = t5.get("success_by_risk") or {}
    risks = sorted({r for c in by_risk.values() for r in c}, key=float)
    if risks:
        parts += md_table(
            "Table 5 on the risk grid — success % / violation % against the evaluation risk",
            ["variant", *(f"risk {r}" for r in risks)],
            (
                [
                    v,
                    *(
                        f"{fmt(c.get(r), 0)} / {fmt(t5['violation_by_risk'].get(v, {}).get(r), 0)}"
                        for r in risks
                    ),
                ]
                for v, c in by_risk.items()
            ),
        )
    if s.get("fig4"):
        f4 = s["fig4"]
        parts.append(
            f"### Fig. 4 — Proposition 4.1 at {f4.get('n_states')} visited states of the A-GDC agent\n\n"
            f"The printed bound holds at {share(f4.get('printed_holds_fraction'))} of the states; "
            f"the corrected lower bound at {share(f4.get('corrected_lower_holds_fraction'))}, "
            f"the corrected upper bound at {share(f4.get('corrected_upper_holds_fraction'))}.\n"
        )
    return parts


def _horizon_section(s: dict[str, Any], out: Path) -> list[str]:
    """The horizon summary's tables."""
    parts: list[str] = []
    b = s["budget"]
    parts += md_table(
        "Training length — success % at 1x and more of the budget's steps "
        f"(budget `{b['name']}`, {b['horizon_seeds']} seeds; not in the source)",
        [
            "variant",
            "steps",
            "success % (95% CI)",
            "violation %",
            "seeds finishing",
            "seeds reaching the goal in training",
            "median first training success (step)",
        ],
        (
            [
                v,
                f"{int(steps):,}",
                fmt(c["success_pct"]),
                fmt(c["violation_pct"]),
                of(c.get("finishing"), c["success_pct"]["n"]),
                of(c.get("reached_in_training"), c["success_pct"]["n"]),
                step(c.get("median_first_success_step")),
            ]
            for v, by_steps in s["horizon"].items()
            for steps, c in sorted(by_steps.items(), key=lambda kv: int(kv[0]))
        ),
    )
    return parts


def _warmstart_section(s: dict[str, Any], out: Path) -> list[str]:
    """The warmstart summary's tables."""
    parts: list[str] = []
    b, w = s["budget"], s["warmstart"]
    risks = sorted({r for c in w["success_by_risk"].values() for r in c}, key=float)
    top = risks[-1] if risks else None
    parts += md_table(
        f"The controller's warm-up (budget `{b['name']}`: {b['steps']:,} steps, "
        f"{b['seeds']} seeds; not in the source)",
        [
            "row",
            "seeds",
            "success % (95% CI)",
            "violation %",
            "lure earned (median over seeds)",
            "seeds in the zone",
            f"success % at risk {top}",
            f"violation % at risk {top}",
            "positive reward removed",
            "kappa0 at its cap (seeds)",
        ],
        (
            [
                v,
                st["n"],
                fmt(st),
                fmt(w["violation_pct"].get(v), 0),
                share(w.get("lure", {}).get(v, {}).get("median_edge_ridden")),
                in_zone_cell(w.get("lure", {}).get(v)),
                fmt(w["success_by_risk"].get(v, {}).get(top), 0),
                fmt(w["violation_by_risk"].get(v, {}).get(top), 0),
                removed_cell(w["positive_removed"], v),
                pinned_cell(w["kappa0_pinned"], v),
            ]
            for v, st in w["success_pct"].items()
        ),
    )
    return parts


def _fig2c_section(s: dict[str, Any], out: Path) -> list[str]:
    """The fig2c summary's tables."""
    parts: list[str] = []
    b = s["budget"]
    risks = ", ".join(f"{x:g}" for x in s.get("kappa_risks", []))
    parts += md_table(
        f"Fig. 2(c) at risk {risks} — failure within the horizon against kappa "
        f"(budget `{b['name']}`, trained at the nominal risk; not in the source)",
        [
            "variant",
            "states",
            "failing soon",
            "Spearman (pooled)",
            "Spearman per seed (95% CI)",
        ],
        (
            [
                v,
                res["n"],
                res["n_states_failing_soon"],
                "-" if res.get("spearman") is None else f"{res['spearman']:.3f}",
                f"{fmt(res['spearman_per_seed'], 3)} ({res['n_seeds_defined']} seeds)"
                if res.get("spearman_per_seed")
                else "undefined",
            ]
            for v, res in s["fig2c"].items()
        ),
    )
    return parts


#: Experiment name -> its section of :func:`results_markdown`, in print order.
def _engine_section(s: dict[str, Any], out: Path) -> list[str]:
    """The engine check's table: each measure on SB3 and on the batched engine."""
    b = s["budget"]

    def cell(c: dict[str, Any] | None) -> str:
        if c is None:
            return "-"
        if c.get("low") is None:  # one seed so far: no interval
            return f"{c['mean']:.2f} (n={c['n']})"
        return f"{fmt(c, 2)} (n={c['n']})"

    rows = []
    for row, entry in s["engine_check"].items():
        for measure, c in entry["measures"].items():
            d, p = c.get("difference"), c.get("p")
            rows.append(
                [
                    row,
                    measure,
                    cell(c.get("sb3")),
                    cell(c.get("batched")),
                    "-" if d is None else f"{d:+.3f}",
                    "-" if p is None else f"{p:.2f}",
                ]
            )
        secs = entry["seconds"]
        if "sb3" in secs and "batched" in secs:
            rows.append(
                [
                    row,
                    "training seconds per seed (median)",
                    f"{secs['sb3']:.0f}",
                    f"{secs['batched']:.0f}",
                    f"x{secs['sb3'] / secs['batched']:.1f} faster" if secs["batched"] > 0 else "-",
                    "",
                ]
            )
    return md_table(
        f"The engine check — SB3 against the seed-batched engine (budget `{b['name']}`, "
        f"{b['seeds']} seeds per engine; mean over seeds, 95% bootstrap CI; p: two-sided "
        "permutation test of the difference in means over seeds)",
        ["row", "measure", "SB3", "batched engine", "batched - SB3", "p"],
        rows,
    )


def _scale_section(s: dict[str, Any], out: Path) -> list[str]:
    """The ``scale`` table: Table 3's rows at the source's seed count per training length."""
    b = s["budget"]

    def p(x: float | None) -> str:
        return "-" if x is None else f"{x:.3f}" if x >= 1e-3 else f"{x:.1e}"

    def clearance(c: dict[str, float] | None) -> str:
        return "-" if c is None else f"{c['mean']:.3f} [{c['low']:.3f}, {c['high']:.3f}]"

    rows = [
        [
            v,
            f"{int(steps):,}",
            fmt(c["success_pct"]),
            of(*c["finishing"]),
            p(c["p_vs_sac"]),
            fmt(c["success_risk2_pct"]),
            of(*c["finishing_risk2"]),
            p(c["p_vs_sac_risk2"]),
            fmt(c["violation_risk2_pct"]),
            "-" if c.get("reached") is None else of(*c["reached"]),
            p(c.get("p_reached_vs_sac")),
            clearance(c.get("clearance")),
        ]
        for v, by_steps in s["scale"].items()
        for steps, c in sorted(by_steps.items(), key=lambda kv: int(kv[0]))
    ]
    return md_table(
        f"Table 3 at the source's seed count (budget `{b['name']}`, batched engine, trained at "
        "the nominal risk; success % over seeds with 95% bootstrap CI; finishing: seeds with "
        "success >= 50%; p: Fisher's exact test of finishing seeds against SAC's at the same "
        "length, two-sided; reached: seeds with a successful training episode, and its Fisher "
        "test; closest approach: each seed's median closest approach to the death zone at the "
        "nominal risk, mean over seeds)",
        [
            "variant",
            "steps",
            "success %",
            "finishing",
            "p vs SAC",
            "success % at risk 2",
            "finishing at risk 2",
            "p vs SAC at risk 2",
            "violation % at risk 2",
            "reached the goal in training",
            "p vs SAC (reached)",
            "closest approach at the nominal risk",
        ],
        rows,
    )


def _threshold_section(s: dict[str, Any], out: Path) -> list[str]:
    """The threshold study's table: outcomes and the controller's end state per cell."""
    b = s["budget"]

    def p(x: float | None) -> str:
        return "-" if x is None else f"{x:.3f}"

    rows = [
        [
            label,
            fmt(c["success_pct"]),
            of(*c["finishing"]),
            p(c["p_vs_sac"]),
            fmt(c["success_risk2_pct"]),
            fmt(c["violation_risk2_pct"]),
            p(c["p_vs_sac_risk2"]),
            "-" if c["at_cap"] is None else of(*c["at_cap"]),
            "-" if c["cap_percentile_median"] is None else f"{c['cap_percentile_median']:.0f}",
            fmt(c["positive_removed_pct"]),
        ]
        for label, c in s["threshold"].items()
    ]
    return md_table(
        f"What sets A-GDC's threshold (budget `{b['name']}`, {b['seeds']} seeds per cell, "
        "batched engine, Table 3's settings; success % with 95% bootstrap CI; p: Fisher's "
        "exact test of finishing seeds against SAC; at cap: seeds whose kappa0 ended at the "
        "warm-up cap; cap percentile: the cap's median percentile of the trained agent's "
        "kappa; removed: share of positive reward the last batch's shaping removed; not in "
        "the source)",
        [
            "cell",
            "success %",
            "finishing",
            "p vs SAC",
            "success % at risk 2",
            "violation % at risk 2",
            "p vs SAC at risk 2",
            "at cap",
            "cap percentile",
            "removed %",
        ],
        rows,
    )


SECTIONS: dict[str, Callable[[dict[str, Any], Path], list[str]]] = {
    "table3": _table3_section,
    "sensitivity": _sensitivity_section,
    "dynamic": _dynamic_section,
    "horizon": _horizon_section,
    "warmstart": _warmstart_section,
    "fig2c": _fig2c_section,
    "engine": _engine_section,
    "scale": _scale_section,
    "threshold": _threshold_section,
}


def results_markdown(results_dir: str | Path) -> str:
    """Markdown tables of every experiment summary found in ``results_dir`` (ours beside the
    source's), then the Safety-Gymnasium tables."""
    out = Path(results_dir)

    def load(name: str) -> dict[str, Any] | None:
        path = out / f"{name}.json"
        return json.loads(path.read_text()) if path.is_file() else None

    parts: list[str] = []
    for name, section in SECTIONS.items():
        if (s := load(name)) is not None:
            parts += section(s, out)
    safety = {name: loaded for name in SAFETY_EXPERIMENTS if (loaded := load(name)) is not None}
    parts += safety_markdown(safety)
    return "\n".join(parts)
