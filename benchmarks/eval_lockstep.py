"""Policy evaluation in lockstep vs one episode at a time: episodes per second of ``colalib.learn.lockstep`` and of
``colalib.sim.rollout.evaluate`` with ``PolicyAgent``, in one run on this machine's 2 worker processes.

Both evaluate the same camera actor (seeded, untrained: the cost of a forward does not depend on the weights; the
untrained actor's episodes are shorter than a driving policy's, so both are timed on the same seeds and the rate is
env steps per second) in rainy weather on the same seeds, in alternating rounds in the same process, and the ratio
of their median rates is the measurement. The two give the same episodes (checked here on every round, and by
tests/test_evaluate.py). Writes results/benchmarks/eval_lockstep.json.

    .venv/bin/python benchmarks/eval_lockstep.py [--episodes 30] [--horizon 600] [--rounds 2]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import pandas as pd
import torch

from colalib.learn.agents import PolicyAgent
from colalib.learn.lockstep import BATCH, evaluate_policy
from colalib.learn.nets import Actor
from colalib.pipeline import results
from colalib.pipeline.config import get_preset
from colalib.pipeline.seeding import cola_seeds
from colalib.sim.rollout import evaluate


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--horizon", type=int, default=600)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    preset, actor = get_preset("default"), Actor().eval()
    seeds = cola_seeds(preset, args.episodes)
    kw = dict(horizon=args.horizon, progress=False)
    rates = {"one_at_a_time": [], "lockstep": []}
    for _ in range(args.rounds):
        t0 = time.perf_counter()
        ref, _ = evaluate(preset, "rainy", PolicyAgent(actor), seeds, lockstep=0, **kw)
        rates["one_at_a_time"].append(ref["steps"].sum() / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        got = evaluate_policy(preset, "rainy", actor, seeds, **kw)
        rates["lockstep"].append(got["steps"].sum() / (time.perf_counter() - t0))
        pd.testing.assert_frame_equal(got, ref, check_dtype=False)
    med = {k: statistics.median(v) for k, v in rates.items()}
    out = {"episodes": args.episodes, "horizon": args.horizon, "batch": BATCH, "workers": 2,
           "one_at_a_time_steps_per_s": round(med["one_at_a_time"], 1),
           "lockstep_steps_per_s": round(med["lockstep"], 1),
           "ratio": round(med["lockstep"] / med["one_at_a_time"], 2), "same_episodes": True}
    results.write_benchmark("eval_lockstep", out, args)
    return out


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
