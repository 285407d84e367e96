"""Summary statistics the paper reports (mean +- std) and the confidence intervals we add."""

from __future__ import annotations

import numpy as np


def mean_std(x) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof=1; 0 for a single value), as the paper's "a +- b"."""
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        raise ValueError("mean_std of an empty sample")
    return float(x.mean()), float(x.std(ddof=1)) if x.size > 1 else 0.0


def bootstrap_ci(x, level: float = 0.95, n_boot: int = 10_000, seed: int = 0, stat=np.mean) -> tuple[float, float]:
    """Percentile bootstrap CI of ``stat`` over a 1-D sample (seeded, so reproducible)."""
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        raise ValueError("bootstrap_ci of an empty sample")
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    if x.size == 1:
        return float(x[0]), float(x[0])
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(n_boot, x.size))
    boots = stat(x[idx], axis=1)
    lo, hi = np.quantile(boots, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def summarize(x, level: float = 0.95, seed: int = 0) -> dict:
    """n, mean, std, and the bootstrap CI of the mean."""
    m, s = mean_std(x)
    lo, hi = bootstrap_ci(x, level, seed=seed)
    return {"n": int(np.size(x)), "mean": m, "std": s, "ci_lo": lo, "ci_hi": hi}


def paired_difference(a, b, level: float = 0.95, seed: int = 0) -> dict:
    """Summary of a - b over paired samples (same episode seeds)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired samples need equal shapes, got {a.shape} and {b.shape}")
    return summarize(a - b, level, seed)


def cumulative_rewards(steps, seeds, horizon: int):
    """Per-episode cumulative reward sum_{t' <= t} r_t' for t = 0 .. horizon-1, held constant after the episode
    ended (no reward is earned after a collision). ``steps``: DataFrame with seed, t, reward. -> (len(seeds), H)."""
    out = np.zeros((len(seeds), horizon))
    for i, s in enumerate(seeds):
        g = steps[steps["seed"] == s].sort_values("t")
        r = np.zeros(horizon)
        n = min(len(g), horizon)
        r[:n] = g["reward"].to_numpy()[:n]
        out[i] = np.cumsum(r)
    return out


def regret(cum_oracle: np.ndarray, cum_method: np.ndarray, level: float = 0.95, n_boot: int = 2000, seed: int = 0):
    """Reg(T) = E[sum_{t<=T} r_oracle - sum_{t<=T} r_method] over paired episodes, with a bootstrap band.

    cum_*: (episodes, H) cumulative rewards on the same seeds. Returns (reg, lo, hi), each (H,).
    """
    diff = np.asarray(cum_oracle) - np.asarray(cum_method)
    if diff.ndim != 2 or diff.shape[0] < 1:
        raise ValueError(f"need (episodes, H) arrays, got {diff.shape}")
    reg = diff.mean(axis=0)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, diff.shape[0], (n_boot, diff.shape[0]))
    boots = diff[idx].mean(axis=1)
    lo, hi = np.quantile(boots, [(1 - level) / 2, (1 + level) / 2], axis=0)
    return reg, lo, hi


def growth_exponent(reg: np.ndarray, t0: int = 10) -> float:
    """Least-squares slope beta of log Reg(T) on log T over T >= t0 with Reg(T) > 0 (Reg ~ T^beta; beta < 1 is
    sub-linear). NaN when fewer than 3 such points."""
    T = np.arange(1, len(reg) + 1)
    sel = (T >= t0) & (np.asarray(reg) > 0)
    if sel.sum() < 3:
        return float("nan")
    return float(np.polyfit(np.log(T[sel]), np.log(np.asarray(reg)[sel]), 1)[0])
