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

from colalib.learn.agents import PolicyAgent
from colalib.learn.nets import Actor
from colalib.pipeline import results
from colalib.pipeline.config import get_preset
from colalib.pipeline.seeding import cola_seeds
from colalib.sim.rollout import evaluate


def throughput(preset, spec, seeds, horizon, n_jobs, backend, tasks_per_worker=None) -> float:
    t0 = time.perf_counter()
    ep, _ = evaluate(preset, "dynamic", spec, seeds, n_jobs=n_jobs, horizon=horizon, backend=backend,
                     tasks_per_worker=tasks_per_worker)
    return float(ep["steps"].sum()) / (time.perf_counter() - t0)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=16)
    p.add_argument("--horizon", type=int, default=400)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    torch.manual_seed(0)
    preset = get_preset("default")
    spec = PolicyAgent(Actor())
    seeds = cola_seeds(preset, args.episodes)
    out = {}

    def run(backend, n_jobs, tasks_per_worker):
        if backend != "ray":
            return throughput(preset, spec, seeds, args.horizon, n_jobs, backend, tasks_per_worker)
        # "n workers" is an instance with n CPUs (and at most n_jobs tasks in flight), warmed up before the run.
        ray.init(num_cpus=n_jobs, include_dashboard=False, log_to_driver=False, configure_logging=False)
        try:
            throughput(preset, spec, seeds[:2 * n_jobs], 20, n_jobs, backend)  # warm-up: workers, imports
            return throughput(preset, spec, seeds, args.horizon, n_jobs, backend, tasks_per_worker)
        finally:
            ray.shutdown()

    def measure(backend, name=None, tasks_per_worker=None):
        if backend != "ray":
            throughput(preset, spec, seeds[:2], 20, 2, backend)  # warm-up: workers, imports
        # Alternate 1- and 2-worker runs so that drifts of the machine hit both; report medians.
        ones, twos = [], []
        for _ in range(args.repeats):
            ones.append(run(backend, 1, tasks_per_worker))
            twos.append(run(backend, 2, tasks_per_worker))
        ratios = [b / a for a, b in zip(ones, twos)]
        out[name or backend] = {"steps_per_s_1_worker": round(statistics.median(ones), 1),
                        "steps_per_s_2_workers": round(statistics.median(twos), 1),
                        "speedup": round(statistics.median(ratios), 2),
                        "speedup_min_max": [round(min(ratios), 2), round(max(ratios), 2)]}

    # The stages' split (evaluate's default): one episode per task. Before Ray starts, so that its daemons do not
    # share the cores with joblib's run.
    measure("joblib")
    # The same with about 4 tasks per worker (the split before the one-episode default): what the tail of unequal
    # chunks (an episode ends at a crash) left to one worker at the end of a run cost.
    measure("joblib", "joblib, 4 tasks per worker", tasks_per_worker=4)
    import ray

    measure("ray")
    results.write_benchmark("eval_scaling", {**out, "episodes": args.episodes, "horizon": args.horizon,
                                             "repeats": args.repeats}, args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
