"""Training throughput: env steps per second of the synchronous A2C trainer and of the asynchronous A3C, one run.

Both train from the same initial nets in dynamic weather with the default sizes of this machine kind (A2C: 16 envs
in 2 env worker processes, one batched forward per step, a gradient step every 16 steps; A3C: 2 worker processes,
a gradient step every 10 steps each), in alternating rounds in the same process; the ratio of their median rates
is the measurement (goal of issue 13: >= 2.5). A rate is steady-state: each round times a short and a long run of a
trainer and divides the extra steps by the extra seconds, so the fixed costs of a run (spawning the worker
processes, imports, building the envs), which a training run of 10^5 steps never feels, cancel; the end-to-end
rate of the long run is recorded beside it. The same vector env stepped alone with random actions (no forward, no
update) is timed the same way: the ceiling of any trainer on these envs and cores, and so of the ratio.

The CPU budget (``cpu_budget``) says where a synchronous trainer's time goes and what any one could reach: in this
process, one thread, CPU seconds (``time.process_time``, so another process's load does not enter them) per env
step of (a) the env step (one env, dynamic weather, random actions, reset at episode ends), (b) the rollout's
batched actor forward (batch 16, no gradient), (c) the update's share (the trainer's own gradient step,
``a2c._gradient_step``, on a rollout of 16 steps x 16 envs: actor and critic forward and backward, two Adam steps),
and (d) the same step of the actor alone, what one network with both heads on a shared trunk would cost (the
authors' code has two). Two cores can give a trainer at most 2 / (a + b + c) env steps per second, whatever it
overlaps or batches (zero communication, both cores always busy): that ceiling, over the measured A3C rate, bounds
the ratio that any synchronous trainer of the paper's two networks on this env reaches here; 2 / (a + b + d) is the
bound with a shared trunk. Writes results/benchmarks/train_throughput.json.

    .venv/bin/python benchmarks/train_throughput.py [--steps 8192] [--short 2048] [--rounds 2]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import torch

from colalib.learn import a2c, a3c
from colalib.pipeline import results


def a2c_seconds(steps: int, seed: int) -> float:
    cfg = a2c.A2CConfig(mode="dynamic", n_envs=16, workers=2, n_step=16, max_steps=steps, seed=seed)
    t0 = time.perf_counter()
    a2c.train(cfg, progress=False)
    return time.perf_counter() - t0


def a3c_seconds(steps: int, seed: int) -> float:
    cfg = a3c.A3CConfig(mode="dynamic", workers=2, max_steps=steps, seed=seed, checkpoint_every_s=1e9)
    t0 = time.perf_counter()
    a3c.train(cfg, progress=False)
    return time.perf_counter() - t0


def env_only_seconds(steps: int, seed: int) -> float:
    """The A2C run's vector env alone (16 envs in 2 worker processes, stepped in lockstep with uniformly random
    actions, episodes reset as the trainer resets them): the ceiling of any trainer on these envs and cores."""
    import numpy as np

    from colalib.learn.vecenv import EnvSpec, VecEnv
    from colalib.pipeline.seeding import keyed_seed

    cfg = a2c.A2CConfig(mode="dynamic", n_envs=16, workers=2, n_step=16, max_steps=steps, seed=seed)
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    specs = [EnvSpec(m, cfg.horizon, cfg.delta_t, cfg.n_npc, world=cfg.world) for m in cfg.env_modes()]
    with VecEnv(specs, cfg.workers) as venv:
        episode = [0] * cfg.n_envs
        venv.reset({i: keyed_seed(seed, i, 0) for i in range(cfg.n_envs)})
        for _ in range(steps // cfg.n_envs):
            _, _, dones, _ = venv.step(rng.integers(0, 18, cfg.n_envs))
            ended = [i for i in range(cfg.n_envs) if dones[i]]
            for i in ended:
                episode[i] += 1
            if ended:
                venv.reset({i: keyed_seed(seed, i, episode[i]) for i in ended})
    return time.perf_counter() - t0


def cpu_budget(seed: int, env_steps: int = 600, updates: int = 3) -> dict:
    """CPU milliseconds per env step of the env, the rollout forward, the A2C update and an actor-only update (module
    docstring), one thread in this process."""
    import numpy as np

    from colalib.learn.nets import Actor, sample_actions
    from colalib.sim.env import DynamicWeatherDriving

    cfg = a2c.A2CConfig(mode="dynamic", n_envs=16, workers=0, n_step=16, seed=seed, learn_threads=1)
    rng = np.random.default_rng(seed)
    env = DynamicWeatherDriving(mode="dynamic", horizon=cfg.horizon, delta_t=cfg.delta_t, n_npc=cfg.n_npc,
                                world=cfg.world)
    obs, _ = env.reset(seed=seed)
    frames = [obs]
    c0 = time.process_time()
    for k in range(env_steps):
        obs, _, done, _, _ = env.step(int(rng.integers(0, 18)))
        if done:
            obs, _ = env.reset(seed=seed + k + 1)
        if len(frames) < cfg.n_envs * cfg.n_step:
            frames.append(obs)
    env_ms = (time.process_time() - c0) / env_steps * 1e3
    env.close()
    batch = np.stack(frames[:cfg.n_envs * cfg.n_step]).reshape(cfg.n_step, cfg.n_envs, *frames[0].shape)
    run = a2c._Run(cfg, None)
    gen = torch.Generator().manual_seed(seed)
    sample_actions(run.actor, batch[0], gen)  # warm-up
    c0 = time.process_time()
    for k in range(cfg.n_step):
        sample_actions(run.actor, batch[k], gen)
    forward_ms = (time.process_time() - c0) / (cfg.n_step * cfg.n_envs) * 1e3
    shape = (cfg.n_step, cfg.n_envs)
    buf = {"obs": batch, "act": rng.integers(0, 18, shape), "done": np.zeros(shape)}
    returns = rng.normal(size=shape)
    groups = [torch.arange(cfg.n_envs)]
    run.steps = cfg.critic_warmup_steps + 1  # past the warm-up: the actor learns too
    a2c._gradient_step(run, buf, returns, groups)  # warm-up
    c0 = time.process_time()
    for _ in range(updates):
        a2c._gradient_step(run, buf, returns, groups)
    update_ms = (time.process_time() - c0) / (updates * cfg.n_step * cfg.n_envs) * 1e3
    actor, x = Actor(), torch.as_tensor(batch.reshape(-1, *batch.shape[2:]))
    opt = torch.optim.Adam(actor.parameters(), lr=cfg.lr_actor)
    act = torch.as_tensor(buf["act"].reshape(-1))

    def actor_step():
        opt.zero_grad()
        logp = torch.log_softmax(actor(x), 1)
        (-(logp.gather(1, act[:, None])[:, 0]).mean()).backward()
        opt.step()

    actor_step()
    c0 = time.process_time()
    for _ in range(updates):
        actor_step()
    actor_ms = (time.process_time() - c0) / (updates * len(x)) * 1e3
    return {"env_ms": round(env_ms, 3), "rollout_forward_ms": round(forward_ms, 3), "update_ms": round(update_ms, 3),
            "actor_only_update_ms": round(actor_ms, 3)}


def steady_rate(seconds, short: int, long: int, seed: int) -> tuple[float, float]:
    """(steady-state steps/s from a short and a long run, end-to-end steps/s of the long run)."""
    t_short, t_long = seconds(short, seed), seconds(long, seed)
    return (long - short) / (t_long - t_short), long / t_long


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=8192, help="env steps of the long timed run")
    p.add_argument("--short", type=int, default=2048, help="env steps of the short timed run")
    p.add_argument("--rounds", type=int, default=2)
    args = p.parse_args(argv)
    if not 0 < args.short < args.steps:
        raise SystemExit(f"--short {args.short} must be > 0 and below --steps {args.steps}")
    torch.set_num_threads(1)
    a2c_seconds(512, 99)  # warm-up: page cache, imports
    rates = {"a2c": [], "a3c": [], "env_only": []}
    end_to_end = {"a2c": [], "a3c": [], "env_only": []}
    for r in range(args.rounds):
        for name, seconds in (("a2c", a2c_seconds), ("a3c", a3c_seconds), ("env_only", env_only_seconds)):
            steady, whole = steady_rate(seconds, args.short, args.steps, r)
            rates[name].append(steady)
            end_to_end[name].append(whole)
    budgets = [cpu_budget(r) for r in range(args.rounds)]
    budget = {k: statistics.median(b[k] for b in budgets) for k in budgets[0]}
    med = {k: statistics.median(v) for k, v in rates.items()}
    ceiling = 2e3 / (budget["env_ms"] + budget["rollout_forward_ms"] + budget["update_ms"])
    ceiling_shared = 2e3 / (budget["env_ms"] + budget["rollout_forward_ms"] + budget["actor_only_update_ms"])
    whole = {k: statistics.median(v) for k, v in end_to_end.items()}
    results.write_benchmark("train_throughput", {
        "a2c_steps_per_s": round(med["a2c"], 1), "a3c_steps_per_s": round(med["a3c"], 1),
        "ratio": round(med["a2c"] / med["a3c"], 2), "env_only_steps_per_s": round(med["env_only"], 1),
        "env_only_ratio": round(med["env_only"] / med["a3c"], 2),
        "rounds": {k: [round(x, 1) for x in v] for k, v in rates.items()},
        "end_to_end_steps_per_s": {k: round(v, 1) for k, v in whole.items()},
        "end_to_end_ratio": round(whole["a2c"] / whole["a3c"], 2),
        "steps_per_run": {"short": args.short, "long": args.steps},
        "a2c": {"n_envs": 16, "workers": 2, "n_step": 16}, "a3c": {"workers": 2},
        "cpu_ms_per_env_step": budget, "cpu_budget_rounds": budgets,
        "ceiling_steps_per_s": round(ceiling, 1), "ceiling_ratio": round(ceiling / med["a3c"], 2),
        "ceiling_shared_trunk_steps_per_s": round(ceiling_shared, 1),
        "ceiling_shared_trunk_ratio": round(ceiling_shared / med["a3c"], 2)},
        args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
