"""The headroom table: how much return knowing the mode can buy over the meta policy, on stage 01's paired seeds.

Per weather, a policy that knows the mode against theta_meta (``ROWS``): in cloudy and in rain the mode's own
specialist; in dynamic weather the switch arm (theta_c while the true label is cloudy, theta_r while rainy:
``colalib.adapt.baselines.SwitchAgent``) and the mode-aware camera policy theta_aware. Each row is the paired return
difference with its 95 % bootstrap CI (10,000 resamples).

A claim that needs adaptation to matter (``colalib.report.claims.NEEDS_HEADROOM``) is untested at a run whose
``GATE`` row (switch - theta_meta in dynamic weather) does not have its whole CI above 0: there the best a mode
estimate can do with these specialists is not measurably better than not adapting, so "COLA beats X" or "COLA is
close to the oracle" would say nothing about adaptation.
"""

from __future__ import annotations

import pandas as pd

from colalib.report import stats

ROWS = (("cloudy", "theta_c", "theta_meta"), ("rainy", "theta_r", "theta_meta"),
        ("dynamic", "switch", "theta_meta"), ("dynamic", "theta_aware", "theta_meta"))
"""(weather, policy, reference) of each row."""
GATE = ("dynamic", "switch", "theta_meta")
"""The row whose CI must lie above 0 for the claims of ``NEEDS_HEADROOM`` to be tested."""


def headroom_table(episodes: pd.DataFrame, seeds: list[int]) -> pd.DataFrame:
    """One row per ``ROWS`` entry evaluated in ``episodes`` (columns policy, mode, seed, reward): the means of both,
    the paired difference policy - reference with its CI, ``above_zero`` (the CI's lower end > 0) and ``gate`` (the
    row is ``GATE``)."""
    ep = episodes.set_index(["policy", "mode", "seed"]).sort_index()["reward"]
    present = set(zip(episodes["policy"], episodes["mode"]))
    rows = []
    for mode, policy, ref in ROWS:
        if (policy, mode) not in present or (ref, mode) not in present:
            continue
        a, b = ep.loc[(policy, mode)].loc[seeds].to_numpy(), ep.loc[(ref, mode)].loc[seeds].to_numpy()
        d = stats.paired_difference(a, b)
        rows.append({"mode": mode, "policy": policy, "reference": ref, "episodes": len(seeds),
                     "policy_return": float(a.mean()), "reference_return": float(b.mean()),
                     "difference": d["mean"], "ci_lo": d["ci_lo"], "ci_hi": d["ci_hi"],
                     "above_zero": bool(d["ci_lo"] > 0), "gate": (mode, policy, ref) == GATE})
    return pd.DataFrame(rows)


def has_headroom(table: pd.DataFrame | None) -> bool | None:
    """Whether the ``GATE`` row's CI lies above 0; None when the table has no such row (a run from before the
    table)."""
    if table is None or table.empty or not table["gate"].astype(bool).any():
        return None
    return bool(table.loc[table["gate"].astype(bool), "above_zero"].astype(bool).all())
