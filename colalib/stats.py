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
