"""Stage 05's step sweep: per step setting, how far adaptation moves the policy and what it does to the driving.

Per (method, setting) over the paired evaluation episodes: the return (mean, 95 % CI), the mean speed V with its
CI, the mean per-step KL(pi(.|s_t; theta_t) || pi(.|s_t; theta)) over the visited states (COLA's step records:
``colalib.adapt.cola.COLABase.act``; none for MAML), and the paired speed and return differences to the method's
unadapted row (``UNADAPTED``: COLA at step 0 is theta_meta, MAML at alpha = 0 is theta_MAML), with ``moves_speed``:
the speed difference's CI excludes 0.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from colalib.report import stats

UNADAPTED = {"COLA": "(= theta_meta)", "MAML": "alpha=0.0"}
"""How each method's unadapted setting ends."""


def sweep_table(episodes: pd.DataFrame, seeds: list[int]) -> pd.DataFrame:
    """One row per (method, setting) of ``episodes`` (columns method, setting, seed, reward, mean_speed and, for
    COLA, mean_kl), in the order they first appear."""
    ep = episodes.set_index(["method", "setting", "seed"]).sort_index()
    settings = list(dict.fromkeys(zip(episodes["method"], episodes["setting"])))
    rows = []
    for method, setting in settings:
        g = ep.loc[(method, setting)].loc[seeds]
        ret, speed = stats.summarize(g["reward"].to_numpy()), stats.summarize(g["mean_speed"].to_numpy())
        kl = g["mean_kl"].to_numpy(dtype=float) if "mean_kl" in g else np.full(len(g), np.nan)
        row = {"method": method, "setting": setting, **ret, "mean_speed": speed["mean"],
               "speed_ci_lo": speed["ci_lo"], "speed_ci_hi": speed["ci_hi"],
               "mean_kl": float(np.mean(kl)) if np.isfinite(kl).all() else np.nan,
               "crash_rate": float(g["collided"].mean())}
        ref = [s for m, s in settings if m == method and s.endswith(UNADAPTED.get(method, "\0"))]
        if ref:
            r = ep.loc[(method, ref[0])].loc[seeds]
            ds = stats.paired_difference(g["mean_speed"].to_numpy(), r["mean_speed"].to_numpy())
            dr = stats.paired_difference(g["reward"].to_numpy(), r["reward"].to_numpy())
            row |= {"unadapted": ref[0], "speed_minus_unadapted": ds["mean"], "speed_diff_ci_lo": ds["ci_lo"],
                    "speed_diff_ci_hi": ds["ci_hi"], "return_minus_unadapted": dr["mean"],
                    "return_diff_ci_lo": dr["ci_lo"], "return_diff_ci_hi": dr["ci_hi"],
                    "moves_speed": bool(ds["ci_lo"] > 0 or ds["ci_hi"] < 0)}
        rows.append(row)
    return pd.DataFrame(rows)
