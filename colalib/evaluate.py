"""Evaluation: run agents for episodes on paired seeds, in processes, and summarise.

An agent is described by a picklable spec so episodes can run in worker processes:
``("policy", actor_state_dict)`` samples from pi(.|s; theta) (as the paper's stochastic A3C policies act),
``("greedy", actor_state_dict)`` takes its argmax, ``("random",)`` acts uniformly, ``("constant", a)``
repeats action a. Every method sees the SAME episode seeds (start, traffic, W(0)), so differences between
methods are paired. Action sampling has its own generator seeded from the episode seed.

Episodes run in parallel processes through one of two backends with the same code path (``_chunk``): joblib on
this machine, or Ray on a cluster (``backend="ray"``, the default whenever ``RAY_ADDRESS`` is set). An episode's
result depends only on its seed, never on which worker ran it, so both backends give identical numbers (tested).
Each episode is its own task by default, so a worker that finishes early takes the next episode (episodes that
crash early are short: with a few tasks per worker the tail of unequal chunks left a core idle) and the progress
bar moves as episodes finish. A large agent object
(COLA's precomputed store) is pickled once per call to a temporary file, and each worker process loads it once,
not once per task.
"""

from __future__ import annotations

import collections
import math
import os
import pickle
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from colalib.nets import Actor, preprocess


@torch.no_grad()
def sample_action(actor: Actor, obs, generator: torch.Generator) -> int:
    """a ~ pi(.|s; theta) for one observation (6, 84, 84), drawn with ``generator``."""
    probs = torch.softmax(actor(preprocess(obs))[0], 0)
    return int(torch.multinomial(probs, 1, generator=generator))


class Agent:
    """reset(seed) at the start of an episode, then act(obs, info) -> action index."""

    def __init__(self, spec: tuple):
        self.kind = spec[0]
        if self.kind in ("policy", "greedy"):
            self.actor = Actor()
            self.actor.load_state_dict(spec[1])
            self.actor.eval()
        elif self.kind == "constant":
            self.action = int(spec[1])
        elif self.kind != "random":
            raise ValueError(f"unknown agent kind {self.kind!r}; use policy, greedy, random or constant")

    def reset(self, seed: int, env=None) -> None:
        self.gen = torch.Generator().manual_seed(int(seed))
        self.rng = np.random.default_rng(seed)

    def observe(self, reward: float) -> None:
        pass

    def act(self, obs, info=None) -> int:
        if self.kind == "random":
            return int(self.rng.integers(18))
        if self.kind == "constant":
            return self.action
        if self.kind == "greedy":
            with torch.no_grad():
                return int(self.actor(preprocess(obs))[0].argmax())
        return sample_action(self.actor, obs, self.gen)


def run_episode(env, agent, seed: int, keep_trajectory: bool = False, keep_steps: bool = False,
                timed: bool = False):
    """One episode from ``env.reset(seed)``. Returns (summary, trajectory or None, step records or None).

    ``timed`` adds the episode's wall ``seconds`` to the summary (a cost measurement; off by default because a
    time is not reproducible and the summaries are).

    The trajectory holds frames (T+1, 3, 84, 84) uint8, actions (T,), rewards (T,) and z (T+1, 3). Step records
    are one dict per step t = 0 .. T-1: the action taken at s_t, the reward it got, the mode z_t and label of s_t,
    the speed and lane flags after the step, and the agent's belief b_t (when it has one).
    """
    start = time.perf_counter()
    obs, info = env.reset(seed=seed)
    agent.reset(seed, env)
    total, steps, speed, done = 0.0, 0, 0.0, False
    frames, actions, rewards, zs = [obs[3:]], [], [], [info["z"]]
    records = []
    while not done:
        a = agent.act(obs, info)
        z_t, label_t = info["z"], info["label"]
        obs, r, done, _, info = env.step(a)
        agent.observe(r)
        if keep_steps:
            trace = getattr(agent, "trace", None)
            last = trace[-1] if trace and len(trace) == steps + 1 else {}
            records.append({"t": steps, "action": a, "reward": r, "speed": info["speed"], "clouds": z_t[0],
                            "rain": z_t[1], "puddles": z_t[2], "label": label_t, "out_of_lane": info["out_of_lane"],
                            "collided": info["collided"], "belief": last.get("belief", np.nan),
                            "step_scale": last.get("scale", np.nan)})
        total += r
        steps += 1
        speed += info["speed"]
        if keep_trajectory:
            frames.append(obs[3:])
            actions.append(a)
            rewards.append(r)
            zs.append(info["z"])
    summary = {"seed": seed, "reward": total, "steps": steps, "mean_speed": speed / max(steps, 1),
               "collided": bool(info["collided"]), "n_out": int(info["n_out"])}
    if timed:
        summary["seconds"] = time.perf_counter() - start
    traj = None
    if keep_trajectory:
        traj = {"frames": np.stack(frames), "actions": np.array(actions), "rewards": np.array(rewards, np.float32),
                "z": np.stack(zs)}
    return summary, traj, (records if keep_steps else None)


COLA_SEED_STREAM = 8
"""Spawn-key of the dynamic-weather evaluation seeds shared by stages 03 to 06 (paired across stages)."""


def cola_seeds(preset, n: int | None = None) -> list[int]:
    """The paired evaluation seeds of stages 03-06: ``n`` (default ``preset.cola_episodes``) of them."""
    from colalib.seeding import spawn_seeds

    return spawn_seeds(preset.seed, preset.cola_episodes if n is None else n, COLA_SEED_STREAM)


class _Slot:
    """The last object a worker process built for a key (one env, one agent file), rebuilt when the key changes."""

    def __init__(self, on_evict=None):
        self.key, self.value, self.on_evict = None, None, on_evict

    def get(self, key, build):
        if self.value is None or self.key != key:
            if self.value is not None and self.on_evict is not None:
                self.on_evict(self.value)
            self.key, self.value = key, build()
        return self.value


_ENV_SLOT = _Slot(on_evict=lambda env: env.close())
"""Per worker process: the environment of the last (preset, mode, horizon) (tasks of one call share it)."""
_AGENT_SLOT = _Slot()
"""Per worker process: the agent loaded from the last ``_AgentFile`` (read once per call, not once per task)."""


def _worker_env(preset, mode, horizon):
    from colalib.env import make_env

    return _ENV_SLOT.get((preset, mode, horizon),
                         lambda: make_env(preset, mode, **({} if horizon is None else {"horizon": horizon})))


def _worker_agent(spec):
    if isinstance(spec, tuple):
        return Agent(spec)
    if isinstance(spec, _AgentFile):
        return _AGENT_SLOT.get(spec.path, lambda: pickle.loads(Path(spec.path).read_bytes()))
    return spec


class _AgentFile:
    """An agent pickled to a file that each worker process reads once (instead of once per task)."""

    def __init__(self, path: str):
        self.path = path


def _chunk(preset, mode, spec, seeds, keep, horizon, keep_steps=False, timed=False):
    """Run the episodes of ``seeds`` in this process. Episodes reset the env and the agent from their own seed,
    so reusing both across tasks changes no number (tested)."""
    torch.set_num_threads(1)
    env = _worker_env(preset, mode, horizon)
    agent = _worker_agent(spec)
    if hasattr(agent, "warm_up"):  # one-time reads (D_z) before the first episode, outside its timer
        agent.warm_up()
    return [run_episode(env, agent, s, keep, keep_steps, timed) for s in seeds]


def split_tasks(seeds: list, n_jobs: int, tasks_per_worker: int | None = None) -> list[list]:
    """Contiguous chunks of ``seeds``, about ``tasks_per_worker`` per worker (at least one seed each);
    ``None``: one seed per chunk."""
    if tasks_per_worker is None:
        return [[s] for s in seeds]
    size = max(1, math.ceil(len(seeds) / (int(n_jobs) * int(tasks_per_worker))))
    return [seeds[i:i + size] for i in range(0, len(seeds), size)]


def default_backend() -> str:
    """``ray`` when a cluster address is set (``RAY_ADDRESS``), else ``joblib``."""
    return "ray" if os.environ.get("RAY_ADDRESS") else "joblib"


def _run_joblib(args_list, n_jobs, bar):
    from joblib import Parallel, delayed

    if n_jobs == 1:  # in this process: the agent object itself, no pickling
        for args in args_list:
            part = _chunk(*args)
            bar.update(len(part))
            yield part
        return
    spec = args_list[0][2]
    with tempfile.TemporaryDirectory(prefix="cola-eval-") as tmp:
        if not isinstance(spec, tuple):
            path = Path(tmp) / "agent.pkl"
            path.write_bytes(pickle.dumps(spec, protocol=pickle.HIGHEST_PROTOCOL))
            spec = _AgentFile(str(path))
        jobs = (delayed(_chunk)(a[0], a[1], spec, *a[3:]) for a in args_list)
        for part in Parallel(n_jobs=n_jobs, return_as="generator_unordered")(jobs):
            bar.update(len(part))
            yield part


def _run_ray(args_list, n_jobs, bar):
    import ray

    if not ray.is_initialized():
        address = os.environ.get("RAY_ADDRESS")
        # A cluster brings its own CPUs; locally start an instance with n_jobs CPUs.
        ray.init(address=address, **({} if address else {"num_cpus": n_jobs}), include_dashboard=False,
                 log_to_driver=False, configure_logging=False)
    task = ray.remote(num_cpus=1)(_chunk)
    # The agent (COLA's precomputed store can be ~100 MB) goes to the object store once, not once per task.
    spec_ref = ray.put(args_list[0][2])
    queue = collections.deque(args_list)
    in_flight = []
    # At most n_jobs tasks at a time (as joblib), whatever the instance's CPU count: n_jobs means workers.
    while queue or in_flight:
        while queue and len(in_flight) < n_jobs:
            a = queue.popleft()
            in_flight.append(task.remote(a[0], a[1], spec_ref, *a[3:]))
        done, in_flight = ray.wait(in_flight, num_returns=1)
        part = ray.get(done[0])
        bar.update(len(part))
        yield part


def evaluate(preset, mode: str, spec, seeds: list[int], n_jobs: int = 2, keep_trajectories: bool = False,
             horizon: int | None = None, keep_steps: bool = False, backend: str | None = None,
             tasks_per_worker: int | None = None, progress: bool = True, desc: str | None = None, timed: bool = False):
    """Run an agent on every seed in ``mode``. ``spec``: an ``Agent`` spec tuple, or an agent object (with
    ``reset(seed, env)``, ``act(obs, info)``, ``observe(reward)``; copied into each worker process).
    ``n_jobs``: parallel workers (joblib processes, or Ray tasks in flight). ``backend``: ``joblib`` | ``ray`` (default:
    ``default_backend()``). ``tasks_per_worker``: cut the seeds into about this many tasks per worker instead of one
    task per episode (the default; load balance and progress only: the numbers do not depend on it).
    ``progress``: a tqdm bar over episodes. ``timed``: each episode's wall ``seconds`` as a column (measured in the
    worker that ran it, after the agent's one-time ``warm_up``, if it has one).

    Returns (episodes DataFrame, trajectories or None), or with ``keep_steps`` (episodes, steps DataFrame).
    """
    from tqdm import tqdm

    if len(seeds) == 0:
        raise ValueError("evaluate needs at least one seed (got an empty seed list); pass e.g. "
                         "colalib.evaluate.cola_seeds(preset)")
    if int(n_jobs) < 1:
        raise ValueError(f"n_jobs must be >= 1, got {n_jobs!r}")
    if tasks_per_worker is not None and int(tasks_per_worker) < 1:
        raise ValueError(f"tasks_per_worker must be >= 1, got {tasks_per_worker!r}")
    backend = backend or default_backend()
    runners = {"joblib": _run_joblib, "ray": _run_ray}
    if backend not in runners:
        raise ValueError(f"unknown backend {backend!r}; use 'joblib' or 'ray'")
    if isinstance(preset, str):
        from colalib.config import get_preset

        preset = get_preset(preset)
    seeds = [int(s) for s in seeds]
    chunks = split_tasks(seeds, n_jobs, tasks_per_worker)
    args = [(preset, mode, spec, c, keep_trajectories, horizon, keep_steps, timed) for c in chunks]
    name = desc or f"{type(spec).__name__ if not isinstance(spec, tuple) else spec[0]} {mode}"
    with tqdm(total=len(seeds), desc=name, unit="episode", disable=not progress, leave=False,
              mininterval=5.0) as bar:
        parts = list(runners[backend](args, min(int(n_jobs), len(chunks)), bar))
    flat = {out[0]["seed"]: out for part in parts for out in part}
    ordered = [flat[s] for s in seeds]
    df = pd.DataFrame([o[0] for o in ordered])
    if keep_steps:
        steps = pd.DataFrame([{"seed": o[0]["seed"], **r} for o in ordered for r in o[2]])
        return df, steps
    return df, ([o[1] for o in ordered] if keep_trajectories else None)
