"""The synchronous trainer's rollout (``colalib.learn.a2c``, steps 1-2): ``n_step`` lockstep steps of the vector
env with the run's actions, the buffers they fill, the critic's inputs and the n-step returns bootstrapped from it.
Shared by the A2C, MAML and PPO updates."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch

from colalib.learn.actor_critic import n_step_returns
from colalib.learn.nets import preprocess
from colalib.learn.objective import training_reward
from colalib.learn.vecenv import VecEnv
from colalib.pipeline.seeding import keyed_seed
from colalib.sim.drivers import PRIVILEGED_FEATURES

if TYPE_CHECKING:
    from colalib.learn.a2c import _Run as Run


def critic_batch(run: Run, buf: dict, g: torch.Tensor | None = None) -> torch.Tensor:
    """The critic's input for a rollout's samples, flattened step-major (all envs, or group g's): the preprocessed
    observations, or the privileged states (``critic_input``)."""
    privileged = run.cfg.critic_input == "privileged"
    arr = buf["state" if privileged else "obs"]
    flat = arr.reshape(-1, *arr.shape[2:]) if g is None else flat_group(arr, g)
    return torch.as_tensor(flat) if privileged else preprocess(flat)


def bootstrap_values(run: Run, buf: dict, obs: np.ndarray) -> np.ndarray:
    """The critic's values (n,) of the states after a rollout: at ``obs``, or at the rollout's ``last_state`` for
    the privileged critic."""
    with torch.no_grad():
        after = torch.as_tensor(buf["last_state"]) if run.cfg.critic_input == "privileged" else preprocess(obs)
        return run.critic(after).numpy()


def returns_of(run: Run, buf: dict, obs: np.ndarray) -> np.ndarray:
    """n-step returns of a rollout, bootstrapped from the critic after it (``bootstrap_values``)."""
    return n_step_returns(buf["rew"], bootstrap_values(run, buf, obs), run.cfg.gamma, dones=buf["done"])


def rollout(run: Run, venv: VecEnv, obs: np.ndarray, steps: int, modes: list[str], act) -> tuple[dict, np.ndarray]:
    """``steps`` lockstep steps with actions ``act(obs)``; records the curve's finished episodes and resets them.
    Returns the buffers (obs, act, rew = training reward, done; each (steps, n, ...); with the privileged critic
    also state (steps, n, features) and last_state (n, features), the states after the rollout) and the last
    observations."""
    cfg, n = run.cfg, run.cfg.n_envs
    buf = {"obs": np.zeros((steps, n, *obs.shape[1:]), np.uint8), "act": np.zeros((steps, n), np.int64),
           "rew": np.zeros((steps, n)), "done": np.zeros((steps, n))}
    if cfg.teacher_coef > 0:
        buf["label"], buf["following"] = np.zeros((steps, n), np.int64), np.zeros((steps, n), bool)
    privileged = cfg.critic_input == "privileged"
    if privileged:
        buf["state"] = np.zeros((steps, n, len(PRIVILEGED_FEATURES)), np.float32)
    for k in range(steps):
        if privileged:
            buf["state"][k] = venv.states()
        if cfg.teacher_coef > 0:
            buf["label"][k], buf["following"][k] = venv.labels()
        actions = act(obs)
        nxt, rewards, dones, infos = venv.step(actions)
        buf["obs"][k], buf["act"][k], buf["done"][k] = obs, actions, dones
        for i in range(n):
            r_eval = float(rewards[i])
            r_train = training_reward(cfg.objective, r_eval, infos[i])
            buf["rew"][k, i] = r_train
            run.actions[i].append(int(actions[i]))
            st = run.stats[i]
            st[0] += r_eval
            st[1] += r_train
            st[2] += float(infos[i]["speed"])
        run.steps += n
        ended = [i for i in range(n) if dones[i]]
        for i in ended:
            st, length = run.stats[i], len(run.actions[i])
            run.curve.append({"mode": modes[i], "env": i, "reward": float(st[0]), "train_return": float(st[1]),
                              "length": length, "speed": float(st[2] / length),
                              "collided": bool(infos[i]["collided"]), "steps": run.steps, "update": run.updates})
            run.episode[i] += 1
            run.actions[i], run.stats[i] = [], [0.0, 0.0, 0.0]
        if ended:
            fresh = venv.reset({i: keyed_seed(cfg.seed, i, run.episode[i]) for i in ended})
            for i in ended:
                nxt[i] = fresh[i]
        obs = nxt
    if privileged:
        buf["last_state"] = venv.states()
    return buf, obs


def flat_group(buf_x: np.ndarray, g: torch.Tensor) -> np.ndarray:
    """Group ``g``'s envs of a (steps, n, ...) buffer, flattened step-major."""
    return buf_x[:, g.numpy()].reshape(-1, *buf_x.shape[2:])
