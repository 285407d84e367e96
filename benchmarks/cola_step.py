"""Per-frame latency of the whole online COLA step (classifier + belief + adaptation + action), one thread.

Paths: fast (precomputed d_{z,t}, G_t; head), exact (online CG on the head), exact-all (online CG on all 1.68 M
actor parameters, the analytic Fisher product), and the naive reference (double-backprop KL Fisher products,
10 CG iterations, all parameters). K = 10 and 8 stored trajectories per mode (synthetic frames: latency does not
depend on the weights). Prints ms per frame and the speed-up of the fast path over the naive reference
(goals: fast <= 10 ms, >= 100x). Writes results/benchmarks/cola_step.json.

    .venv/bin/python benchmarks/cola_step.py [--frames 30]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from colalib.adapt import trpo
from colalib.adapt.baselines import COLAAgent
from colalib.adapt.belief import BayesFilter
from colalib.adapt.cola import COLAConfig, ExactCOLA, FastCOLA
from colalib.learn.classifier import WeatherClassifier
from colalib.learn.nets import Actor, Critic
from colalib.learn.trajectories import DzStore, write_episode, write_index
from colalib.pipeline import results


class NaiveCOLA(ExactCOLA):
    """The reference: the textbook KL double-backprop Fisher product inside CG, on all parameters."""

    def fvp(self, batch):
        x = batch.all_inputs
        params = trpo.select(self.module, "all")
        return lambda v: trpo.kl_fisher_vector_product(self.module, params, x, v, self.cfg.damping)


def synthetic_store(root: Path, episodes: int, T: int) -> DzStore:
    rng = np.random.default_rng(0)
    for mode in ("cloudy", "rainy"):
        for i in range(episodes):
            write_episode(root, mode, i, rng.integers(0, 256, (T + 1, 3, 84, 84), dtype=np.uint8),
                          rng.integers(0, 18, T), rng.normal(0.2, 0.3, T), rng.uniform(0, 80, (T + 1, 3)),
                          rng.normal(0.01, 0.02, T))
    write_index(root)
    return DzStore(root, cache_episodes=2 * episodes)


def per_frame_ms(agent, frames: int) -> float:
    obs = np.random.default_rng(1).integers(0, 256, (frames, 6, 84, 84), dtype=np.uint8)
    agent.reset(0)
    times = []
    for i in range(frames):
        t0 = time.perf_counter()
        agent.act(obs[i])
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--naive-frames", type=int, default=3)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    actor, critic, clf = Actor(), Critic(), WeatherClassifier().eval()
    with tempfile.TemporaryDirectory() as tmp:
        store = synthetic_store(Path(tmp), episodes=8, T=args.frames + 12)
        out = {}
        fast = FastCOLA(actor, store, COLAConfig(K=10, params="head"), critic)
        t0 = time.perf_counter()
        fast.precompute(args.frames, progress=False)
        out["fast_precompute_s_per_step"] = round((time.perf_counter() - t0) / (args.frames + 1), 4)
        out["fast_store_mb_per_1201_steps"] = round(fast.nbytes() / (args.frames + 1) * 1201 / 1e6, 1)
        agents = {
            "fast_head": fast,
            "exact_head": ExactCOLA(actor, store, COLAConfig(K=10, params="head"), critic),
            "exact_all": ExactCOLA(actor, store, COLAConfig(K=10, params="all"), critic),
            "naive_all": NaiveCOLA(actor, store, COLAConfig(K=10, params="all"), critic),
        }
        for name, cola in agents.items():
            n = args.naive_frames if name in ("naive_all", "exact_all") else args.frames
            out[f"{name}_ms_per_frame"] = round(per_frame_ms(COLAAgent(cola, clf, BayesFilter()), n), 3)
    out["speedup_fast_vs_naive"] = round(out["naive_all_ms_per_frame"] / out["fast_head_ms_per_frame"], 1)
    results.write_benchmark("cola_step", out, args)
    return out


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
