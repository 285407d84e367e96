"""Episodes of one camera policy in lockstep: in each worker process a batch of envs and one batched actor forward
per step (the synchronous trainer's batching, applied to evaluation).

``evaluate_policy(preset, mode, actor, seeds)`` returns the episodes table of
``colalib.sim.rollout.evaluate(preset, mode, PolicyAgent(actor), seeds)`` (``GreedyAgent`` with ``greedy=True``):
each episode resets the env from its own seed and draws its action at each step from a generator seeded with that
seed, on its own row of the batched forward, as ``PolicyAgent`` draws it (``torch.multinomial`` on the softmax).
A batched convolution sums in another order than a one-image one, so the probabilities differ in the last bits
and an action could differ only where a draw falls within ~1e-7 of a boundary of the cumulative probabilities;
the tests check that both give the same episodes.

Why: one camera actor forward costs ~1.1 ms on one observation and ~0.6 ms per observation in a batch of 16, beside
~2.4 ms for the env step (one process, this machine kind), so evaluating 30 episodes on 2 workers runs 1.5x as
many env steps per second in lockstep (``benchmarks/eval_lockstep.py``, results/benchmarks/eval_lockstep.json).
Stage 01's snapshot validation (snapshots x validation seeds x weathers, its largest evaluation) and its
evaluation of the RL policies use it; ``colalib.sim.rollout.evaluate`` batches every lockstep agent the same way
(``colalib.sim.agent.LockstepAgent``: the policies, COLA, Q-mix and the switch arms), with per-step records.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import torch

from colalib.learn.nets import Actor, preprocess
from colalib.pipeline.parallel import ray_init, split_tasks

BATCH = 16
"""Envs per worker process stepped in lockstep (the forward's batch)."""


def _start(env, seed: int) -> dict:
    obs, _ = env.reset(seed=int(seed))
    return {"seed": int(seed), "gen": torch.Generator().manual_seed(int(seed)), "obs": obs, "reward": 0.0,
            "steps": 0, "speed": 0.0}


def run_lockstep(preset, mode: str, state: dict, seeds: list[int], horizon: int | None = None,
                 greedy: bool = False, batch: int = BATCH) -> list[dict]:
    """The episodes of ``seeds`` in this process, ``batch`` envs at a time in lockstep (an env whose episode ends
    takes the next seed): one summary per seed, in the order of ``seeds`` (the columns of
    ``colalib.sim.rollout.run_episode``'s summary)."""
    from colalib.sim.env import make_env
    from colalib.sim.rollout import episode_summary

    torch.set_num_threads(1)
    actor = Actor()
    actor.load_state_dict(state)
    actor.eval()
    queue = [int(s) for s in seeds]
    kwargs = {} if horizon is None else {"horizon": horizon}
    envs = [make_env(preset, mode, **kwargs) for _ in range(min(int(batch), len(queue)))]
    live = {j: _start(env, queue.pop(0)) for j, env in enumerate(envs)}
    done_eps = {}
    while live:
        idx = sorted(live)
        with torch.no_grad():
            logits = actor(preprocess(np.stack([live[j]["obs"] for j in idx])))
        probs = torch.softmax(logits, 1)
        for row, j in enumerate(idx):
            ep = live[j]
            a = int(logits[row].argmax()) if greedy else int(torch.multinomial(probs[row], 1, generator=ep["gen"]))
            ep["obs"], r, done, _, info = envs[j].step(a)
            ep["reward"] += r
            ep["steps"] += 1
            ep["speed"] += info["speed"]
            if done:
                done_eps[ep["seed"]] = episode_summary(ep["seed"], ep["reward"], ep["steps"], ep["speed"], info)
                if queue:
                    live[j] = _start(envs[j], queue.pop(0))
                else:
                    del live[j]
    for env in envs:
        env.close()
    return [done_eps[int(s)] for s in seeds]


def evaluate_policy(preset, mode: str, actor: Actor, seeds: list[int], n_jobs: int = 2, horizon: int | None = None,
                    greedy: bool = False, batch: int = BATCH, backend: str | None = None, progress: bool = True,
                    desc: str | None = None) -> pd.DataFrame:
    """``actor`` on every seed in ``mode``, sampled (or ``greedy``) as ``PolicyAgent`` acts: the episodes table
    (one row per seed, in order) of ``colalib.sim.rollout.evaluate``. The seeds are cut into ``n_jobs`` x k
    contiguous chunks of at most ``batch`` (processes: joblib here, Ray tasks with ``backend="ray"``)."""
    from tqdm import tqdm

    from colalib.sim.rollout import check_run

    preset, seeds, backend = check_run(preset, seeds, n_jobs, backend, "evaluate_policy")
    if int(batch) < 1:
        raise ValueError(f"batch must be >= 1, got batch={batch!r}")
    # As many chunks per worker as keep each within ``batch`` episodes.
    chunks = split_tasks(seeds, n_jobs, math.ceil(len(seeds) / (int(n_jobs) * int(batch))))
    state = {k: v.detach().clone() for k, v in actor.state_dict().items()}
    jobs = [(preset, mode, state, c, horizon, greedy, batch) for c in chunks]
    parts = []
    with tqdm(total=len(seeds), desc=desc or f"lockstep {mode}", unit="episode", disable=not progress, leave=False,
              mininterval=5.0) as bar:
        if backend == "ray":
            import ray

            ray_init(int(n_jobs))
            task = ray.remote(num_cpus=1)(run_lockstep)
            refs = [task.remote(*job) for job in jobs]
            for ref in refs:
                parts.append(ray.get(ref))
                bar.update(len(parts[-1]))
        elif min(int(n_jobs), len(chunks)) == 1:
            for job in jobs:
                parts.append(run_lockstep(*job))
                bar.update(len(parts[-1]))
        else:
            from joblib import Parallel, delayed

            for part in Parallel(n_jobs=min(int(n_jobs), len(chunks)), return_as="generator")(
                    delayed(run_lockstep)(*job) for job in jobs):
                parts.append(part)
                bar.update(len(part))
    return pd.DataFrame([row for part in parts for row in part])
