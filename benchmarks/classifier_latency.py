"""Per-frame latency of the weather classifier and the belief update on one thread (goal: <= 3 ms).

The baseline, timed in the same process, is a batch-1 forward of a CNN with the paper's actor structure
(conv 32 k8 s4, 64 k3 s2, 64 k3 s1, linear 3136-512-18); the ratio classifier / actor is printed too.
Writes results/benchmarks/classifier_latency.json.

    .venv/bin/python benchmarks/classifier_latency.py [--reps 300]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np
import torch
from torch import nn

from colalib.adapt.belief import BayesFilter
from colalib.learn.classifier import WeatherClassifier
from colalib.pipeline import results


def paper_actor() -> nn.Module:
    return nn.Sequential(
        nn.Conv2d(6, 32, 8, 4), nn.ReLU(), nn.Conv2d(32, 64, 3, 2), nn.ReLU(), nn.Conv2d(64, 64, 3, 1), nn.ReLU(),
        nn.Flatten(), nn.Linear(3136, 512), nn.ReLU(), nn.Linear(512, 18),
    ).eval()


def median_ms(fn, reps: int) -> float:
    for _ in range(20):
        fn()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=300)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (3, 84, 84), dtype=np.uint8)
    obs = torch.from_numpy(rng.integers(0, 256, (1, 6, 84, 84), dtype=np.uint8)).float() / 127.5 - 1
    clf, actor, bf = WeatherClassifier().eval(), paper_actor(), BayesFilter()

    def step():
        bf.update(clf.predict_proba(frame))

    with torch.no_grad():
        t_actor = median_ms(lambda: actor(obs), args.reps)
    t_clf = median_ms(lambda: clf.predict_proba(frame), args.reps)
    t_step = median_ms(step, args.reps)
    out = {"classifier_ms_per_frame": round(t_clf, 3), "classifier_plus_bayes_filter_ms": round(t_step, 3),
           "paper_actor_forward_ms": round(t_actor, 3), "ratio_classifier_to_actor": round(t_clf / t_actor, 2),
           "threads": torch.get_num_threads()}
    results.write_benchmark("classifier_latency", out, args)
    return out


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
