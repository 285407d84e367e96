"""Training throughput: env steps per second of the synchronous A2C trainer and of the asynchronous A3C, one run.

Both train from the same initial nets in dynamic weather with the default sizes of this machine kind (A2C: 16 envs
in 2 env worker processes, one batched forward per step, a gradient step every 16 steps; A3C: 2 worker processes,
a gradient step every 10 steps each), in alternating rounds in the same process; the ratio of their median rates
is the measurement (goal of issue 13: >= 2.5). Each round's first seconds (process start, imports) are excluded by
timing a warm-up run first. Writes results/benchmarks/train_throughput.json.

    .venv/bin/python benchmarks/train_throughput.py [--steps 6000] [--rounds 2]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import torch

from colalib.learn import a2c, a3c
from colalib.pipeline import results


def a2c_rate(steps: int, seed: int) -> float:
    cfg = a2c.A2CConfig(mode="dynamic", n_envs=16, workers=2, n_step=16, max_steps=steps, seed=seed)
    t0 = time.perf_counter()
    a2c.train(cfg, progress=False)
    return steps / (time.perf_counter() - t0)


def a3c_rate(steps: int, seed: int) -> float:
    cfg = a3c.A3CConfig(mode="dynamic", workers=2, max_steps=steps, seed=seed, checkpoint_every_s=1e9)
    t0 = time.perf_counter()
    a3c.train(cfg, progress=False)
    return steps / (time.perf_counter() - t0)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=6000, help="env steps per timed run")
    p.add_argument("--rounds", type=int, default=2)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    a2c_rate(512, 99)  # warm-up: page cache, imports
    rates = {"a2c": [], "a3c": []}
    for r in range(args.rounds):
        rates["a2c"].append(a2c_rate(args.steps, r))
        rates["a3c"].append(a3c_rate(args.steps, r))
    med = {k: statistics.median(v) for k, v in rates.items()}
    results.write_benchmark("train_throughput", {
        "a2c_steps_per_s": round(med["a2c"], 1), "a3c_steps_per_s": round(med["a3c"], 1),
        "ratio": round(med["a2c"] / med["a3c"], 2), "rounds": {k: [round(x, 1) for x in v] for k, v in rates.items()},
        "steps_per_run": args.steps, "a2c": {"n_envs": 16, "workers": 2, "n_step": 16}, "a3c": {"workers": 2}},
        args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
