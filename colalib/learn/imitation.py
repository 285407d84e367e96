"""Behaviour-cloning warm start for every policy (not in the paper; a time-saving design choice).

Why: A3C from a random initialization did not learn lane keeping from pixels in our CPU budget (40,000 steps,
8.5 minutes, one worker: episodes still ended in a crash or a crawl; see the issue note and notebook 01). The
paper trained 500 episodes with 12 workers on a GPU machine. So every policy here starts from one shared warm
start and is then trained by A3C / Algorithm 1 / MAML exactly as the paper says.

The warm start is mode-agnostic on purpose: the teacher is the scripted lane follower of ``colalib.sim.drivers``
with a target speed drawn per episode from ``TEACHER_SPEEDS`` (the same range in every weather), driving in
cloudy, rainy and dynamic weather in equal parts. Whatever separates the cloudy from the rainy policy (speed,
caution) must therefore come from the RL stage, not from the teacher. To cover recovery states, the executed
action is replaced by a random one with probability ``epsilon`` while the label stays the teacher's (a
one-shot DAgger-style perturbation). The actor is fitted by cross-entropy to the teacher's actions; the critic
by regression on the discounted, clipped (to [-1, 1]) returns of the recorded episodes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
from torch.nn import functional as F

from colalib.learn.nets import Actor, Critic
from colalib.sim.actions import N_ACTIONS

TEACHER_SPEEDS = (7.0, 12.0)
"""Uniform range of the teacher's target speed in m/s, identical in every weather."""


@dataclass
class ImitationConfig:
    episodes_per_mode: int = 8
    """Recorded teacher episodes in each of cloudy, rainy and dynamic weather."""
    steps: int = 400
    """Steps per recorded episode."""
    epsilon: float = 0.25
    """Probability that the executed action is random (the label stays the teacher's)."""
    epochs: int = 3
    batch_size: int = 64
    lr: float = 5e-4
    gamma: float = 0.99
    seed: int = 0


def _record(preset, mode: str, seed: int, cfg: ImitationConfig) -> dict:
    from colalib.sim.drivers import LaneFollower
    from colalib.sim.env import make_env

    env = make_env(preset, mode, horizon=cfg.steps)
    rng = np.random.default_rng(seed)
    teacher = LaneFollower(target_speed=float(rng.uniform(*TEACHER_SPEEDS)))
    obs, _ = env.reset(seed=seed)
    xs, labels, rewards = [], [], []
    done = False
    while not done:
        label = teacher.action(env)
        action = int(rng.integers(N_ACTIONS)) if rng.random() < cfg.epsilon else label
        xs.append(obs)
        labels.append(label)
        obs, r, done, _, _ = env.step(action)
        rewards.append(float(np.clip(r, -1.0, 1.0)))
    returns = np.zeros(len(rewards))
    acc = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        acc = rewards[t] + cfg.gamma * acc
        returns[t] = acc
    return {"obs": np.stack(xs), "label": np.array(labels), "returns": returns.astype(np.float32)}


def record_teacher(preset, cfg: ImitationConfig, n_jobs: int = 2) -> dict:
    """Teacher data: obs (N, 6, 84, 84) uint8, label (N,), returns (N,), mode (N,)."""
    from joblib import Parallel, delayed

    from colalib.pipeline.seeding import spawn_seeds
    from colalib.sim.weather import WEATHERS

    jobs = [(mode, seed) for m, mode in enumerate(WEATHERS)
            for seed in spawn_seeds(cfg.seed, cfg.episodes_per_mode, 4, m)]
    eps = Parallel(n_jobs=n_jobs)(delayed(_record)(preset, mode, seed, cfg) for mode, seed in jobs)
    data = {k: np.concatenate([e[k] for e in eps]) for k in ("obs", "label", "returns")}
    data["mode"] = np.concatenate([np.full(len(e["label"]), mode) for (mode, _), e in zip(jobs, eps)])
    return data


def fit(data: dict, cfg: ImitationConfig, progress: bool = True) -> tuple[Actor, Critic, list[dict]]:
    """Fit actor (cross-entropy) and critic (MSE on returns). Returns (actor, critic, per-epoch curve)."""
    from tqdm import tqdm

    torch.manual_seed(cfg.seed)
    actor, critic = Actor(), Critic()
    opt = torch.optim.Adam([*actor.parameters(), *critic.parameters()], lr=cfg.lr)
    n = len(data["label"])
    curve = []
    for epoch in range(cfg.epochs):
        order = np.random.default_rng([cfg.seed, epoch]).permutation(n)
        t0, ce, mse, hits = time.perf_counter(), [], [], 0
        for b in tqdm(range(0, n, cfg.batch_size), desc=f"imitation epoch {epoch + 1}", disable=not progress,
                      leave=False):
            idx = np.sort(order[b:b + cfg.batch_size])
            obs = torch.from_numpy(data["obs"][idx])
            logits = actor(obs)
            labels = torch.from_numpy(data["label"][idx])
            loss_a = F.cross_entropy(logits, labels)
            loss_c = F.mse_loss(critic(obs), torch.from_numpy(data["returns"][idx]))
            opt.zero_grad()
            (loss_a + 0.5 * loss_c).backward()
            opt.step()
            ce.append(loss_a.item())
            mse.append(loss_c.item())
            hits += int((logits.argmax(1) == labels).sum())
        curve.append({"epoch": epoch + 1, "cross_entropy": float(np.mean(ce)), "value_mse": float(np.mean(mse)),
                      "train_accuracy": hits / n, "seconds": time.perf_counter() - t0})
    return actor.eval(), critic.eval(), curve
