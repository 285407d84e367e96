"""Q_c and Q_r for the Q-mix baseline: Q functions under the stationary cloudy and rainy modes.

How they are fitted: n-step TD policy evaluation of each specialist on its own rollouts. For theta_z rolled
out in mode z (the rollouts of Fig. poor's diagonal cells, shared with that evaluation),

    Q_z(s_t, a_t) <- sum_{k<n} gamma^k r_{t+k} + gamma^n Q_target(s_{t+n}, a_{t+n}),

with rewards clipped to [-1, 1] as in training, the bootstrap dropped past the end of an episode, a target
network refreshed every epoch, and a Huber loss. The trunk starts from theta_z's critic (same structure), so
Q_z inherits V_z's features; the 18-way head starts at V_z's output for every action.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
from torch.nn import functional as F

from colalib.learn.nets import Critic, QNetwork
from colalib.sim.actions import N_ACTIONS


@dataclass
class QConfig:
    n_step: int = 10
    gamma: float = 0.99
    epochs: int = 4
    batch_size: int = 64
    lr: float = 1e-4
    seed: int = 0


def _obs(frames: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Observations s_idx of one episode from its frames (T+1, 3, 84, 84): concat(frame_{t-1}, frame_t)."""
    return np.concatenate([frames[np.maximum(idx - 1, 0)], frames[idx]], axis=1)


def n_step_targets_parts(rewards: np.ndarray, n: int, gamma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each t: (discounted n-step reward sum, gamma^n or 0, index of the bootstrap state or -1).

    rewards (T,) clipped. The bootstrap is dropped (factor 0) when t + n >= T: the episode ended.
    """
    T = len(rewards)
    sums, factors, boot = np.zeros(T), np.zeros(T), np.full(T, -1)
    for t in range(T):
        k = min(n, T - t)
        sums[t] = float(np.sum(rewards[t:t + k] * gamma ** np.arange(k)))
        if t + n < T:
            factors[t], boot[t] = gamma ** n, t + n
    return sums, factors, boot


def fit_q(trajectories: list[dict], critic: Critic, cfg: QConfig, progress: bool = True):
    """Fit Q on trajectories (frames, actions, rewards). Returns (QNetwork, per-epoch curve)."""
    from tqdm import tqdm

    torch.manual_seed(cfg.seed)
    q = QNetwork()
    q.trunk.load_state_dict(critic.trunk.state_dict())
    with torch.no_grad():
        q.head.weight.copy_(critic.head.weight.repeat(N_ACTIONS, 1))
        q.head.bias.copy_(critic.head.bias.repeat(N_ACTIONS))
    rows = []  # (episode, t, sum, factor, boot)
    for e, tr in enumerate(trajectories):
        r = np.clip(tr["rewards"], -1.0, 1.0)
        sums, factors, boot = n_step_targets_parts(r, cfg.n_step, cfg.gamma)
        rows.extend((e, t, sums[t], factors[t], boot[t]) for t in range(len(r)))
    rows = np.array(rows, dtype=np.float64)
    opt = torch.optim.Adam(q.parameters(), lr=cfg.lr)
    curve = []
    for epoch in range(cfg.epochs):
        target = QNetwork()
        target.load_state_dict(q.state_dict())
        target.eval()
        order = np.random.default_rng([cfg.seed, epoch]).permutation(len(rows))
        t0, losses = time.perf_counter(), []
        for b in tqdm(range(0, len(rows), cfg.batch_size), desc=f"Q epoch {epoch + 1}", disable=not progress,
                      leave=False):
            batch = rows[np.sort(order[b:b + cfg.batch_size])]
            ep, t = batch[:, 0].astype(int), batch[:, 1].astype(int)
            obs = np.stack([_obs(trajectories[e]["frames"], np.array([s]))[0] for e, s in zip(ep, t)])
            acts = np.array([trajectories[e]["actions"][s] for e, s in zip(ep, t)])
            y = torch.as_tensor(batch[:, 2], dtype=torch.float32)
            has_boot = batch[:, 4] >= 0
            if has_boot.any():
                bidx = batch[has_boot, 4].astype(int)
                bobs = np.stack([_obs(trajectories[e]["frames"], np.array([s]))[0] for e, s in zip(ep[has_boot], bidx)])
                bact = np.array([trajectories[e]["actions"][s] for e, s in zip(ep[has_boot], bidx)])
                with torch.no_grad():
                    qb = target(torch.from_numpy(bobs)).gather(1, torch.from_numpy(bact)[:, None])[:, 0]
                y[torch.from_numpy(has_boot)] += torch.as_tensor(batch[has_boot, 3], dtype=torch.float32) * qb
            pred = q(torch.from_numpy(obs)).gather(1, torch.from_numpy(acts)[:, None])[:, 0]
            loss = F.smooth_l1_loss(pred, y)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
        curve.append({"epoch": epoch + 1, "td_loss": float(np.mean(losses)), "seconds": time.perf_counter() - t0})
    return q.eval(), curve
