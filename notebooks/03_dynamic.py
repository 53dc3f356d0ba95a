# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.7
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Table 5 and Fig. 4 — the dynamic trap
#
# A-GDC against GDC-Dynamic on `GDC/DynamicOptimalTrap-v0` (random boundary
# motion). GDC-Dynamic fits a boundary-velocity predictor (MAE loss, Laplace
# uncertainty calibrated by temperature scaling) on rollouts, then schedules the
# curvature weight `c(t) = c0 (1 + alpha ||B'|| + beta Unc)` per sample from
# `[s, s']`. Fig. 4 checks Proposition 4.1, as printed and corrected, at the
# states an A-GDC agent visits.

# %%
import os
from pathlib import Path

import pandas as pd
from IPython.display import Image, display

from gdc_wrappers.lab.experiments import budget_from_env, run_experiment

BUDGET = budget_from_env("small")
RESULTS = Path(
    os.environ.get("GDC_RESULTS", "../results" if Path.cwd().name == "notebooks" else "results")
)
summary = run_experiment("dynamic", BUDGET, RESULTS, progress=False)
print(summary["command"], "-", summary["n_jobs"], "jobs,", summary["n_cached"], "from cache")

# %%
t5 = summary["table5"]
display(
    pd.DataFrame(
        {
            v: {
                "success %": s["mean"],
                "CI low": s["low"],
                "CI high": s["high"],
                "violation %": t5["violation_pct"][v]["mean"],
                "seeds": s["n"],
            }
            for v, s in t5["success_pct"].items()
        }
    ).T.round(2)
)

# %% [markdown]
# ## The boundary predictor's calibration (held-out rollouts)

# %%
for cal in summary["predictor_calibration"]:
    if cal:
        print("MAE", cal["mae"], "zero-velocity MAE", cal["mae_zero"], "coverage", cal["coverage"])

# %% [markdown]
# ## Fig. 4: the safety-margin bounds against the measured distance to failure

# %%
print(summary["fig4"])
if (RESULTS / "fig4.png").is_file():
    display(Image(filename=str(RESULTS / "fig4.png")))
