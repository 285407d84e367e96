"""Stage 00's premise table and bars from the experts' episodes (``colalib.sim.experts.premise``): what each
privileged expert does in each weather, and whether the world has the paper's premise (the world issue's bars).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from colalib.report import stats


def premise_table(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per (expert, weather): episodes, mean return, crash rate and mean speed V, each with its 95 % bootstrap CI
    (10,000 resamples)."""
    rows = []
    for (role, weather), g in episodes.groupby(["expert", "weather"], sort=False):
        row = {"expert": role, "weather": weather, "episodes": len(g)}
        for col, name in (("reward", "return"), ("collided", "crash_rate"), ("mean_speed", "speed")):
            s = stats.summarize(g[col].astype(float).to_numpy())
            row |= {name: s["mean"], f"{name}_ci_lo": s["ci_lo"], f"{name}_ci_hi": s["ci_hi"]}
        rows.append(row)
    return pd.DataFrame(rows)


def _cell(episodes: pd.DataFrame, role: str, weather: str, col: str) -> np.ndarray:
    g = episodes[(episodes["expert"] == role) & (episodes["weather"] == weather)].sort_values("seed")
    return g[col].astype(float).to_numpy()


def premise_bars(episodes: pd.DataFrame) -> pd.DataFrame:
    """The world issue's bars on the premise episodes: each comparison, its value with the 95 % CI (paired over the
    seeds where two cells are compared), the bar, and whether it is met. The switch's bar asks that the mode label
    itself is worth knowing (issue 56's headroom needs it: the switch arm of the specialists can only gain what the
    switch of their experts gains)."""
    def summary(x):
        s = stats.summarize(x)
        return s["mean"], s["ci_lo"], s["ci_hi"]

    def ratio(a, b):
        r = stats.paired_ratio(a, b)
        return r["ratio"], r["ci_lo"], r["ci_hi"]

    ret, crash, speed = (lambda e, w, c=c: _cell(episodes, e, w, c) for c in ("reward", "collided", "mean_speed"))
    rows = [("cloudy expert in rain: crash rate", summary(crash("cloudy", "rainy")), ">= 0.40",
             lambda v, lo, hi: v >= 0.40),
            ("rain expert in cloudy: return / cloudy expert's (paired)", ratio(ret("rainy", "cloudy"),
                                                                               ret("cloudy", "cloudy")),
             "<= 0.80", lambda v, lo, hi: v <= 0.80),
            ("mode-aware / mode-agnostic expert, dynamic: return (paired)", ratio(ret("aware", "dynamic"),
                                                                                  ret("agnostic", "dynamic")),
             ">= 1.15", lambda v, lo, hi: v >= 1.15),
            ("mode-aware - mode-agnostic expert, dynamic: return (paired)", summary(ret("aware", "dynamic")
                                                                                    - ret("agnostic", "dynamic")),
             "CI above 0", lambda v, lo, hi: lo > 0),
            ("switch of the cloudy and rain experts by the true label - mode-agnostic expert, dynamic: return "
             "(paired)", summary(ret("switch", "dynamic") - ret("agnostic", "dynamic")), "CI above 0",
             lambda v, lo, hi: lo > 0)]
    for role, weather in (("cloudy", "cloudy"), ("rainy", "rainy"), ("aware", "dynamic")):
        rows.append((f"{role} expert in its own weather ({weather}): crash rate", summary(crash(role, weather)),
                     "<= 0.05", lambda v, lo, hi: v <= 0.05))
    rows.append(("mean speed V: cloudy expert in cloudy / rain expert in rain (paired seeds)",
                 ratio(speed("cloudy", "cloudy"), speed("rainy", "rainy")), ">= 1.15", lambda v, lo, hi: v >= 1.15))
    return pd.DataFrame([{"comparison": name, "value": v, "ci_lo": lo, "ci_hi": hi, "bar": bar,
                          "met": bool(test(v, lo, hi))} for name, (v, lo, hi), bar, test in rows])
