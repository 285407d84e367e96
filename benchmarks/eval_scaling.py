"""Evaluation throughput with 1 and 2 local workers, through the Ray backend and through joblib (goal: >= 1.8x).

The workload is the evaluation's: episodes of a stochastic policy with the paper's actor (random weights) under
dynamic weather, ``--episodes`` of at most ``--horizon`` steps on the paired evaluation seeds. An episode may end
early at a collision, so throughput counts env steps per second of wall time. The ratio 2 workers / 1 worker is
measured in one process, after a warm-up that starts the workers, so it does not depend on the machine's speed.
Writes results/benchmarks/eval_scaling.json.

    .venv/bin/python benchmarks/eval_scaling.py [--episodes 16 --horizon 400 --repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import torch

from colalib import results
from colalib.config import get_preset
from colalib.evaluate import cola_seeds, evaluate
from colalib.nets import Actor


def throughput(preset, spec, seeds, horizon, n_jobs, backend) -> float:
    t0 = time.perf_counter()
    ep, _ = evaluate(preset, "dynamic", spec, seeds, n_jobs=n_jobs, horizon=horizon, backend=backend)
    return float(ep["steps"].sum()) / (time.perf_counter() - t0)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=16)
    p.add_argument("--horizon", type=int, default=400)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    torch.manual_seed(0)
    preset = get_preset("default")
    spec = ("policy", Actor().state_dict())
    seeds = cola_seeds(preset, args.episodes)
    out = {}

    def run(backend, n_jobs):
        if backend != "ray":
            return throughput(preset, spec, seeds, args.horizon, n_jobs, backend)
        # A Ray instance runs as many tasks at once as it has CPUs, whatever n_jobs says (n_jobs only sets the
        # task count), so "n workers" is an instance with n CPUs, warmed up before the timed run.
        ray.init(num_cpus=n_jobs, include_dashboard=False, log_to_driver=False, configure_logging=False)
        try:
            throughput(preset, spec, seeds[:2 * n_jobs], 20, n_jobs, backend)  # warm-up: workers, imports
            return throughput(preset, spec, seeds, args.horizon, n_jobs, backend)
        finally:
            ray.shutdown()

    def measure(backend):
        if backend != "ray":
            throughput(preset, spec, seeds[:2], 20, 2, backend)  # warm-up: workers, imports
        # Alternate 1- and 2-worker runs so that drifts of the machine hit both; report medians.
        ones, twos = [], []
        for _ in range(args.repeats):
            ones.append(run(backend, 1))
            twos.append(run(backend, 2))
        ratios = [b / a for a, b in zip(ones, twos)]
        out[backend] = {"steps_per_s_1_worker": round(statistics.median(ones), 1),
                        "steps_per_s_2_workers": round(statistics.median(twos), 1),
                        "speedup": round(statistics.median(ratios), 2),
                        "speedup_min_max": [round(min(ratios), 2), round(max(ratios), 2)]}

    measure("joblib")  # before Ray starts, so its daemons do not share the cores with joblib's run
    import ray

    measure("ray")
    results.write_benchmark("eval_scaling", {**out, "episodes": args.episodes, "horizon": args.horizon,
                                             "repeats": args.repeats}, args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
