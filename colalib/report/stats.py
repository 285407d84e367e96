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


def paired_ratio(a, b, level: float = 0.95, n_boot: int = 10_000, seed: int = 0) -> dict:
    """mean(a) / mean(b) over paired samples (the same episode seeds), with the percentile bootstrap CI of the ratio:
    each resample draws the same episodes for both."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1 or a.size == 0:
        raise ValueError(f"paired samples need equal non-empty 1-D shapes, got {a.shape} and {b.shape}")
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    idx = np.random.default_rng(seed).integers(0, a.size, size=(n_boot, a.size))
    with np.errstate(divide="ignore", invalid="ignore"):
        boots = a[idx].mean(axis=1) / b[idx].mean(axis=1)
        ratio = float(a.mean() / b.mean())
    lo, hi = np.quantile(boots, [(1 - level) / 2, (1 + level) / 2]) if a.size > 1 else (ratio, ratio)
    return {"n": int(a.size), "ratio": ratio, "ci_lo": float(lo), "ci_hi": float(hi)}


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


def regret(cum_oracle: np.ndarray, cum_method: np.ndarray, level: float = 0.95, n_boot: int = 10_000, seed: int = 0):
    """Reg(T) = E[sum_{t<=T} r_oracle - sum_{t<=T} r_method] over paired episodes, with a bootstrap band.

    cum_*: (episodes, H) cumulative rewards on the same seeds. Returns (reg, lo, hi), each (H,).
    """
    diff = _paired_curves(cum_oracle, cum_method)
    lo, hi = np.quantile(_resampled_means(diff, n_boot, seed), [(1 - level) / 2, (1 + level) / 2], axis=0)
    return diff.mean(axis=0), lo, hi


def _paired_curves(cum_oracle, cum_method) -> np.ndarray:
    diff = np.asarray(cum_oracle, dtype=np.float64) - np.asarray(cum_method, dtype=np.float64)
    if diff.ndim != 2 or diff.shape[0] < 1:
        raise ValueError(f"need (episodes, H) arrays, got {diff.shape}")
    return diff


def _resampled_means(diff: np.ndarray, n_boot: int, seed: int, chunk: int = 1000) -> np.ndarray:
    """Mean curves (n_boot, H) of ``diff`` (episodes, H) over episodes resampled with replacement, ``chunk``
    resamples at a time (all at once would hold n_boot x episodes x H values: 1.9 GB at the default preset)."""
    idx = np.random.default_rng(seed).integers(0, diff.shape[0], (n_boot, diff.shape[0]))
    return np.concatenate([diff[i].mean(axis=1) for i in np.array_split(idx, max(1, n_boot // chunk))])


def slope_change(reg: np.ndarray) -> np.ndarray:
    """s2 - s1 of Reg(T) (..., H): the least-squares slope of Reg(T) on T over the second half of the horizon
    (T > H/2) minus the slope over the first half (T <= H/2), every T included whatever the sign of Reg. Negative:
    regret grows more slowly later (sub-linear); 0: linear; positive: faster (super-linear)."""
    reg = np.asarray(reg, dtype=np.float64)
    H = reg.shape[-1]
    if H < 4:
        raise ValueError(f"the slope change needs a horizon of at least 4 steps, got {H}")
    half = H // 2

    def slope(y, T):
        Tc = T - T.mean()
        return (y - y.mean(-1, keepdims=True)) @ Tc / (Tc @ Tc)

    T = np.arange(1, H + 1, dtype=np.float64)
    return slope(reg[..., half:], T[half:]) - slope(reg[..., :half], T[:half])


def regret_slope_change(cum_oracle: np.ndarray, cum_method: np.ndarray, level: float = 0.95, n_boot: int = 10_000,
                        seed: int = 0) -> dict:
    """The regret rule: ``slope_change`` of Reg(T) over paired episodes (cum_*: (episodes, H)), with its percentile
    bootstrap CI over episodes (resampled jointly for every T). A CI below 0 says Reg(T) is sub-linear."""
    diff = _paired_curves(cum_oracle, cum_method)
    point = float(slope_change(diff.mean(0)))
    lo, hi = np.quantile(slope_change(_resampled_means(diff, n_boot, seed)), [(1 - level) / 2, (1 + level) / 2])
    return {"mean": point, "ci_lo": float(lo), "ci_hi": float(hi)}
