"""Belief calibration (paper Sec. "Belief Calibration"): b_t over the meta-training modes Z_hat = {z_c, z_r}.

All beliefs share one interface: ``reset()`` at the start of an episode, then ``update(probs) -> belief`` once
per frame, where ``probs = [f(z_c; s_t), f(z_r; s_t)]`` is the classifier output and the returned belief is
``[b_t(z_c), b_t(z_r)]`` (float64, sums to one). Index 1 is rainy everywhere.

- ``VanillaBelief``: b_t = f(s_t), the classifier alone.
- ``BayesFilter``: eq. (bf), b_t(z) proportional to b_{t-1}(z) f(z; s_t), with the prior [0.5, 0.5] at reset.
  Without a floor the posterior of a static-mode filter converges to exactly 0 or 1 and can never follow a
  weather change; so after each update the belief is clipped to ``[floor, 1 - floor]`` (default 0.01, the
  value the authors' code uses) and renormalised. Products are formed in log space so they never underflow.
- ``SwitchingBayesFilter``: not in the paper. The standard two-state HMM filter: a prediction step through
  a symmetric switching prior, b^-(z) = (1 - rate) b_{t-1}(z) + rate b_{t-1}(z'), then the Bayes update and
  the same floor. At ``rate = 0`` it is ``BayesFilter``.
"""

from __future__ import annotations

import numpy as np

PRIOR = np.array([0.5, 0.5])


def _check_probs(probs) -> np.ndarray:
    p = np.asarray(probs, dtype=np.float64)
    if p.shape != (2,) or not np.all(np.isfinite(p)) or np.any(p < 0) or p.sum() <= 0:
        raise ValueError(f"probs must be [f(z_c; s), f(z_r; s)] with non-negative entries, got {probs!r}")
    return p / p.sum()


def _check_floor(floor: float) -> float:
    if not 0.0 <= floor < 0.5:
        raise ValueError(f"floor must be in [0, 0.5), got {floor!r}")
    return float(floor)


class VanillaBelief:
    """b_t = f(s_t)."""

    name = "classifier"

    def reset(self) -> None:
        pass

    def update(self, probs) -> np.ndarray:
        return _check_probs(probs)


class BayesFilter:
    """Eq. (bf) with a floor; see the module docstring."""

    name = "bayes"

    def __init__(self, floor: float = 0.01, prior=PRIOR):
        self.floor = _check_floor(floor)
        self.prior = _check_probs(prior)
        self.reset()

    def reset(self) -> None:
        self.belief = self.prior.copy()

    def _predict(self, b: np.ndarray) -> np.ndarray:
        return b

    def update(self, probs) -> np.ndarray:
        p = _check_probs(probs)
        prior = self._predict(self.belief)
        with np.errstate(divide="ignore"):
            log_post = np.log(prior) + np.log(p)
        if np.all(np.isneginf(log_post)):
            raise ValueError(f"the observation {probs!r} rules out every mode the prior allows")
        post = np.exp(log_post - log_post.max())
        post /= post.sum()
        if self.floor > 0:
            post = np.clip(post, self.floor, 1.0 - self.floor)
            post /= post.sum()
        self.belief = post
        return post.copy()


class SwitchingBayesFilter(BayesFilter):
    """Two-state HMM filter with switching probability ``rate`` per frame (not in the paper)."""

    name = "switching"

    def __init__(self, rate: float = 0.01, floor: float = 0.01, prior=PRIOR):
        if not 0.0 <= rate <= 0.5:
            raise ValueError(f"rate must be in [0, 0.5], got {rate!r}")
        self.rate = float(rate)
        super().__init__(floor=floor, prior=prior)

    def _predict(self, b: np.ndarray) -> np.ndarray:
        return (1.0 - self.rate) * b + self.rate * b[::-1]


def make_belief(name: str, **kwargs):
    """``classifier`` | ``bayes`` | ``switching`` -> a belief object."""
    classes = {c.name: c for c in (VanillaBelief, BayesFilter, SwitchingBayesFilter)}
    if name not in classes:
        raise ValueError(f"unknown belief {name!r}; choose one of {sorted(classes)}")
    return classes[name](**kwargs)


def run_belief(belief, probs: np.ndarray) -> np.ndarray:
    """Filter one episode: probs (T, 2) classifier outputs -> beliefs (T, 2)."""
    belief.reset()
    return np.stack([belief.update(p) for p in np.asarray(probs)])


# ----------------------------------------------------------------------------------------------------------
# Accuracy metrics of the paper's ablation (Sec. "An Ablation Study on Bayesian Filtering")
# ----------------------------------------------------------------------------------------------------------


def predicted_labels(beliefs: np.ndarray) -> np.ndarray:
    """The class with the higher probability (1 = rainy); ties go to cloudy. beliefs (..., 2) -> (...)."""
    beliefs = np.asarray(beliefs)
    return (beliefs[..., 1] > beliefs[..., 0]).astype(np.int64)


def transient_accuracy(pred: np.ndarray, true: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Accuracy at each t over episodes: pred, true, mask (N, T) -> (T,).

    ``mask[n, t]`` is False where episode n had already ended (a collision before H); those entries do not
    count, so the accuracy at t is over the episodes still running at t (NaN where none is).
    """
    pred, true = np.asarray(pred), np.asarray(true)
    if pred.shape != true.shape or pred.ndim != 2:
        raise ValueError(f"pred and true must both be (episodes, T), got {pred.shape} and {true.shape}")
    mask = np.ones_like(pred, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    hits = ((pred == true) & mask).sum(axis=0).astype(np.float64)
    alive = mask.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(alive > 0, hits / np.maximum(alive, 1), np.nan)


def episodic_accuracy(pred: np.ndarray, true: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Sum of correct (episode, t) over all counted (episode, t): the paper's sum_nu sum_t 1{...} / (N H)."""
    pred, true = np.asarray(pred), np.asarray(true)
    mask = np.ones_like(pred, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if mask.sum() == 0:
        raise ValueError("episodic_accuracy over no steps")
    return float(((pred == true) & mask).sum() / mask.sum())


def episodic_hits(pred: np.ndarray, true: np.ndarray, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per episode: (correct counted steps, counted steps), each (N,); ``episodic_accuracy`` is their sums' ratio."""
    pred, true = np.asarray(pred), np.asarray(true)
    mask = np.ones_like(pred, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    return ((pred == true) & mask).sum(axis=1), mask.sum(axis=1)


def episodic_accuracy_ci(pred: np.ndarray, true: np.ndarray, mask: np.ndarray | None = None, level: float = 0.95,
                         n_boot: int = 10_000, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap CI of ``episodic_accuracy`` (the same pooled statistic) over resampled episodes."""
    hits, counts = episodic_hits(pred, true, mask)
    idx = np.random.default_rng(seed).integers(0, len(hits), (n_boot, len(hits)))
    boots = hits[idx].sum(1) / np.maximum(counts[idx].sum(1), 1)
    lo, hi = np.quantile(boots, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


class FixedBelief:
    """b_t = b at every t, whatever the camera shows. ``FixedBelief([1, 0])`` adapts the meta policy with
    g_hat_c only and ``FixedBelief([0, 1])`` with g_hat_r only (paper Fig. rain-speed / cloudy-speed)."""

    name = "fixed"

    def __init__(self, belief):
        self.belief = _check_probs(belief)

    def reset(self) -> None:
        pass

    def update(self, probs) -> np.ndarray:
        return self.belief.copy()
