"""The episode runner: agents for episodes on paired seeds, in worker processes, summarised.

An agent is any object of the ``colalib.sim.agent.Agent`` protocol (``reset(seed, env)``, ``act(obs, info)``,
``observe(reward)``, ``warm_up()``, ``diagnostics(t)``). Every method sees the SAME episode seeds (start, traffic,
W(0)), so differences between methods are paired; an agent's own randomness (action sampling) comes from the
episode seed it is reset with.

Episodes run in parallel processes through one of two backends with the same code path (``_chunk``): joblib on
this machine, or Ray on a cluster (``backend="ray"``, the default whenever ``RAY_ADDRESS`` is set; see
``colalib.pipeline.parallel``). An episode's result depends only on its seed, never on which worker ran it, so
both backends give identical numbers (tested). Each episode is its own task by default, so a worker that finishes
early takes the next episode (episodes that crash early are short: with a few tasks per worker the tail of
unequal chunks left a core idle) and the progress bar moves as episodes finish. The agent is pickled once per
call to a temporary file (COLA's precomputed store can be ~100 MB), and each worker process loads it once, not
once per task.
"""

from __future__ import annotations

import collections
import math
import pickle
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from colalib.pipeline.parallel import default_backend, ray_init, split_tasks
from colalib.sim.agent import Agent, can_lockstep

TERMINAL_TERMS = ("f_smr", "f_cp", "f_dts", "collided", "out_of_lane")
"""The last step's info entries a trajectory keeps (the reward terms of the terminal step)."""


def episode_summary(seed: int, reward: float, steps: int, speed_sum: float, info: dict) -> dict:
    """An episode's row of the episodes table: its seed, return, length, mean speed (``speed_sum`` over the steps),
    and from the last step's ``info`` whether it ended in a collision and how many steps were out of the lane."""
    return {"seed": int(seed), "reward": reward, "steps": steps, "mean_speed": speed_sum / max(steps, 1),
            "collided": bool(info["collided"]), "n_out": int(info["n_out"])}


def check_run(preset, seeds, n_jobs, backend: str | None, caller: str):
    """The checked arguments of a batch of episodes (``evaluate``, ``colalib.learn.lockstep.evaluate_policy``):
    (the preset object, the seeds as ints, the backend). Bad input names the value and the fix."""
    if len(seeds) == 0:
        raise ValueError(f"{caller} needs at least one seed (got an empty seed list); pass e.g. "
                         "colalib.pipeline.seeding.cola_seeds(preset)")
    if int(n_jobs) < 1:
        raise ValueError(f"n_jobs must be >= 1, got {n_jobs!r}")
    backend = backend or default_backend()
    if backend not in ("joblib", "ray"):
        raise ValueError(f"unknown backend {backend!r}; use 'joblib' or 'ray'")
    if isinstance(preset, str):
        from colalib.pipeline.config import get_preset

        preset = get_preset(preset)
    return preset, [int(s) for s in seeds], backend


def run_episode(env, agent, seed: int, keep_trajectory: bool = False, keep_steps: bool = False,
                timed: bool = False):
    """One episode from ``env.reset(seed)``. Returns (summary, trajectory or None, step records or None).

    ``timed`` adds the episode's wall ``seconds`` to the summary (a cost measurement; off by default because a
    time is not reproducible and the summaries are).

    The trajectory holds frames (T+1, 3, 84, 84) uint8, actions (T,), rewards (T,), z (T+1, 3), out_of_lane (T,)
    bool and ``terminal``, the reward terms of the last step's info (what ``colalib.learn.objective`` needs to turn
    the rewards into training rewards). Step records
    are one dict per step t = 0 .. T-1: the action taken at s_t, the reward it got, the mode z_t and label of s_t,
    the speed and lane flags after the step, the agent's belief b_t and COLA's KL(pi_t || pi_meta) at s_t (when it has
    them).
    """
    start = time.perf_counter()
    obs, info = env.reset(seed=seed)
    agent.reset(seed, env)
    total, steps, speed, done = 0.0, 0, 0.0, False
    frames, actions, rewards, zs, out = [obs[3:]], [], [], [info["z"]], []
    records = []
    while not done:
        a = agent.act(obs, info)
        z_t, label_t = info["z"], info["label"]
        obs, r, done, _, info = env.step(a)
        agent.observe(r)
        if keep_steps:
            records.append(_step_record(steps, a, r, z_t, label_t, info, agent.diagnostics(steps)))
        total += r
        steps += 1
        speed += info["speed"]
        if keep_trajectory:
            frames.append(obs[3:])
            actions.append(a)
            rewards.append(r)
            zs.append(info["z"])
            out.append(bool(info["out_of_lane"]))
    summary = episode_summary(seed, total, steps, speed, info)
    if timed:
        summary["seconds"] = time.perf_counter() - start
    traj = None
    if keep_trajectory:
        traj = {"frames": np.stack(frames), "actions": np.array(actions), "rewards": np.array(rewards, np.float32),
                "z": np.stack(zs), "out_of_lane": np.array(out, bool),
                "terminal": {k: info[k] for k in TERMINAL_TERMS if k in info}}
    return summary, traj, (records if keep_steps else None)


LOCKSTEP_BATCH = 16
"""Episodes a worker process steps in lockstep for a ``LockstepAgent`` (the batch of its forwards)."""


def _step_record(t: int, a: int, r: float, z, label, info: dict, last: dict) -> dict:
    """One step's record (``run_episode``'s ``keep_steps``): the action at s_t, its reward, z_t and the label of
    s_t, the speed and lane flags after the step, and the agent's diagnostics of step t."""
    return {"t": t, "action": a, "reward": r, "speed": info["speed"], "clouds": z[0], "rain": z[1], "puddles": z[2],
            "label": label, "out_of_lane": info["out_of_lane"], "collided": info["collided"],
            "belief": last.get("belief", np.nan), "step_scale": last.get("scale", np.nan),
            "kl": last.get("kl", np.nan)}


def run_lockstep(envs: list, agent, seeds: list[int], keep_steps: bool = False) -> list[tuple]:
    """The episodes of ``seeds`` with a ``LockstepAgent``, ``len(envs)`` at a time in lockstep (an env whose episode
    ends takes the next seed): ``run_episode``'s (summary, None, step records or None) per seed, in seed order."""
    queue, live, out = [int(s) for s in seeds], {}, {}

    def start(j):
        seed = queue.pop(0)
        obs, info = envs[j].reset(seed=seed)
        live[j] = {"seed": seed, "state": agent.episode(seed, envs[j]), "obs": obs, "info": info, "reward": 0.0,
                   "steps": 0, "speed": 0.0, "records": []}

    for j in range(min(len(envs), len(queue))):
        start(j)
    while live:
        idx = sorted(live)
        eps = [live[j] for j in idx]
        actions = agent.act_batch([e["state"] for e in eps], [e["obs"] for e in eps], [e["info"] for e in eps])
        for j, e, a in zip(idx, eps, actions):
            z, label = e["info"]["z"], e["info"]["label"]
            e["obs"], r, done, _, info = envs[j].step(int(a))
            if keep_steps:
                trace = e["state"]["trace"]
                last = trace[-1] if len(trace) == e["steps"] + 1 else {}
                e["records"].append(_step_record(e["steps"], int(a), r, z, label, info, last))
            e["info"] = info
            e["reward"] += r
            e["steps"] += 1
            e["speed"] += info["speed"]
            if done:
                summary = episode_summary(e["seed"], e["reward"], e["steps"], e["speed"], info)
                out[e["seed"]] = (summary, None, e["records"] if keep_steps else None)
                del live[j]
                if queue:
                    start(j)
    return [out[int(s)] for s in seeds]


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


def _worker_env(preset, mode, horizon, observe=True):
    from colalib.sim.env import make_env

    kwargs = ({} if horizon is None else {"horizon": horizon}) | ({} if observe else {"observe": False})
    return _ENV_SLOT.get((preset, mode, horizon, observe), lambda: make_env(preset, mode, **kwargs))


_ENVS_SLOT = _Slot(on_evict=lambda envs: [env.close() for env in envs])
"""Per worker process: the lockstep envs of the last (preset, mode, horizon, observe), grown as a call needs more."""


def _worker_envs(preset, mode, horizon, observe, n: int) -> list:
    """``n`` envs for lockstep episodes, kept across this worker's tasks (make_env takes ~0.2 s; every episode
    resets its env from its own seed, so reuse changes no number)."""
    envs = _ENVS_SLOT.get((preset, mode, horizon, observe), list)
    while len(envs) < n:
        from colalib.sim.env import make_env

        kwargs = ({} if horizon is None else {"horizon": horizon}) | ({} if observe else {"observe": False})
        envs.append(make_env(preset, mode, **kwargs))
    return envs[:n]


def _worker_agent(agent):
    if isinstance(agent, _AgentFile):
        return _AGENT_SLOT.get(agent.path, lambda: pickle.loads(Path(agent.path).read_bytes()))
    return agent


class _AgentFile:
    """An agent pickled to a file that each worker process reads once (instead of once per task)."""

    def __init__(self, path: str):
        self.path = path


def _chunk(preset, mode, agent, seeds, keep, horizon, keep_steps=False, timed=False, observe=True, lockstep=0):
    """Run the episodes of ``seeds`` in this process: one at a time, or with ``lockstep`` > 0 that many at a time
    (``run_lockstep``). Episodes reset the env and the agent from their own seed, so reusing both across tasks
    changes no number (tested)."""
    torch.set_num_threads(1)
    agent = _worker_agent(agent)
    agent.warm_up()  # one-time reads (D_z) before the first episode, outside its timer
    if lockstep:
        return run_lockstep(_worker_envs(preset, mode, horizon, observe, min(int(lockstep), len(seeds))), agent,
                            seeds, keep_steps)
    env = _worker_env(preset, mode, horizon, observe)
    return [run_episode(env, agent, s, keep, keep_steps, timed) for s in seeds]


def _run_joblib(args_list, n_jobs, bar):
    from joblib import Parallel, delayed

    if n_jobs == 1:  # in this process: the agent object itself, no pickling
        for args in args_list:
            part = _chunk(*args)
            bar.update(len(part))
            yield part
        return
    with tempfile.TemporaryDirectory(prefix="cola-eval-") as tmp:
        path = Path(tmp) / "agent.pkl"
        path.write_bytes(pickle.dumps(args_list[0][2], protocol=pickle.HIGHEST_PROTOCOL))
        agent = _AgentFile(str(path))
        jobs = (delayed(_chunk)(a[0], a[1], agent, *a[3:]) for a in args_list)
        for part in Parallel(n_jobs=n_jobs, return_as="generator_unordered")(jobs):
            bar.update(len(part))
            yield part


def _run_ray(args_list, n_jobs, bar):
    import ray

    ray_init(n_jobs)  # a cluster brings its own CPUs; locally an instance with n_jobs CPUs
    task = ray.remote(num_cpus=1)(_chunk)
    # The agent (COLA's precomputed store can be ~100 MB) goes to the object store once, not once per task.
    agent_ref = ray.put(args_list[0][2])
    queue = collections.deque(args_list)
    in_flight = []
    # At most n_jobs tasks at a time (as joblib), whatever the instance's CPU count: n_jobs means workers.
    while queue or in_flight:
        while queue and len(in_flight) < n_jobs:
            a = queue.popleft()
            in_flight.append(task.remote(a[0], a[1], agent_ref, *a[3:]))
        done, in_flight = ray.wait(in_flight, num_returns=1)
        part = ray.get(done[0])
        bar.update(len(part))
        yield part


def evaluate(preset, mode: str, agent: Agent, seeds: list[int], n_jobs: int = 2, keep_trajectories: bool = False,
             horizon: int | None = None, keep_steps: bool = False, backend: str | None = None,
             tasks_per_worker: int | None = None, progress: bool = True, desc: str | None = None, timed: bool = False,
             observe: bool = True, lockstep: int | None = None):
    """Run ``agent`` (a ``colalib.sim.agent.Agent``; copied into each worker process) on every seed in ``mode``.
    ``n_jobs``: parallel workers (joblib processes, or Ray tasks in flight). ``backend``: ``joblib`` | ``ray`` (default:
    ``default_backend()``). ``tasks_per_worker``: cut the seeds into about this many tasks per worker instead of one
    task per episode (the default; load balance and progress only: the numbers do not depend on it).
    ``progress``: a tqdm bar over episodes. ``timed``: each episode's wall ``seconds`` as a column (measured in the
    worker that ran it, after the agent's one-time ``warm_up``, if it has one). ``observe=False``: the env renders
    no camera (black observations, the same dynamics), for agents that read the simulator state (scripted drivers).
    ``lockstep``: episodes per worker stepped at once (``run_lockstep``); default ``LOCKSTEP_BATCH`` for a
    ``LockstepAgent`` (unless ``keep_trajectories`` or ``timed``, which run one episode at a time), 0 for one at a
    time. Each worker then gets contiguous chunks of at most that many seeds.

    Returns (episodes DataFrame, trajectories or None), or with ``keep_steps`` (episodes, steps DataFrame).
    """
    from tqdm import tqdm

    preset, seeds, backend = check_run(preset, seeds, n_jobs, backend, "evaluate")
    if not isinstance(agent, Agent):
        raise TypeError(f"evaluate needs an agent with reset, act, observe, warm_up and diagnostics, got "
                        f"{type(agent).__name__}; derive it from colalib.sim.agent.BaseAgent")
    if tasks_per_worker is not None and int(tasks_per_worker) < 1:
        raise ValueError(f"tasks_per_worker must be >= 1, got {tasks_per_worker!r}")
    if lockstep is None:
        lockstep = LOCKSTEP_BATCH if can_lockstep(agent) and not (keep_trajectories or timed) else 0
    if lockstep and not can_lockstep(agent):
        raise ValueError(f"lockstep={lockstep!r} needs an agent with episode and act_batch "
                         f"(colalib.sim.agent.LockstepAgent); {type(agent).__name__} has not: use lockstep=0")
    if lockstep and (keep_trajectories or timed):
        raise ValueError("lockstep episodes keep no trajectories and no per-episode times: use lockstep=0")
    runners = {"joblib": _run_joblib, "ray": _run_ray}
    if lockstep:  # as many chunks per worker as keep each within ``lockstep`` episodes
        tasks_per_worker = math.ceil(len(seeds) / (int(n_jobs) * int(lockstep)))
    chunks = split_tasks(seeds, n_jobs, tasks_per_worker)
    args = [(preset, mode, agent, c, keep_trajectories, horizon, keep_steps, timed, observe, int(lockstep))
            for c in chunks]
    name = desc or f"{type(agent).__name__} {mode}"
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
