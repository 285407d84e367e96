"""Q_c and Q_r for the Q-mix baseline: Q-learning of the optimal action values under each stationary mode.

Q-mix acts greedily on ``sum_z b(z) Q_z(s, a)``, so each Q_z must rank every action, not only evaluate the actions
its specialist took. This module fits them by **fitted Q iteration** (Ernst et al. 2005; Riedmiller 2005) on the
replay of theta_z rolled out in mode z (the rollouts of Fig. poor's diagonal cells), with n-step targets that take a
max over actions at the bootstrap state, as n-step Q-learning does (the DQN family; Hessel et al. 2018):

    y_t = sum_{k<n} gamma^k r_{t+k} + gamma^n max_a Q_target(s_{t+n}, a)      (no bootstrap past the episode's end),

r the training rewards of the specialists' objective (``colalib.learn.objective``, stored with each rollout), a
Huber loss, and the target network frozen for one iteration (one pass over the replay) and then refreshed. A share
of the episodes is held out; the iterations stop when the held-out TD error against the current target has not
improved for ``patience`` iterations (or at ``iterations``), keeping the best iteration's weights. The trunk starts
from theta_z's critic (same structure) and every action's head output from V_z.

**The max runs over the actions the replay supports** (batch-constrained Q-learning for discrete actions,
"BCQ", Fujimoto, Conti, Ghavamzadeh & Pineau 2019): at the bootstrap state s' only actions with
``pi_z(a|s') / max_a' pi_z(a'|s') > support_threshold`` enter the max, pi_z the specialist that generated the
replay. BCQ fits pi_z (an imitation head); here it is known exactly, so Q_z's model file carries it and Q-mix
applies the same rule at every state it meets (``colalib.adapt.baselines.QMixAgent``). A deviation from plain
fitted Q iteration, measured: the first default run fitted Q_c / Q_r with the max over all 18 actions on the
specialists' on-policy rollouts, and Q-mix then chose Emergency Brake on 88 % of its steps (crash rate 0.75; stage
03's ``action_histogram.csv`` and ``summary.csv`` at commit ``8b504ea``): actions the specialists never take are
never corrected by data, and the max picks their extrapolated values. ``support_threshold = 0`` is the plain
algorithm (kept as an option).

``fitted_q_iteration`` is the algorithm on any Q network and observation function (a toy MDP with a known Q* tests
it); ``fit_q`` applies it to camera rollouts.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from colalib.learn.nets import Actor, Critic, QNetwork
from colalib.sim.actions import N_ACTIONS


@dataclass
class QConfig:
    n_step: int = 10
    gamma: float = 0.99
    iterations: int = 4
    """Most fitted-Q iterations (one pass over the replay each, the target refreshed after each)."""
    patience: int = 2
    """Stop when the held-out TD error has not improved for this many iterations."""
    val_fraction: float = 0.15
    """Share of the episodes held out for the stopping rule."""
    batch_size: int = 64
    lr: float = 1e-4
    objective: str = "aligned"
    """The training rewards the Q values are of (the specialists' training objective)."""
    support_threshold: float = 0.3
    """BCQ's threshold (module docstring; Fujimoto et al. 2019 use 0.3): the max over actions at a bootstrap state,
    and Q-mix's argmax, run over the actions whose behaviour probability is above this share of the most likely
    action's. 0: every action (plain fitted Q iteration)."""
    seed: int = 0

    def __post_init__(self):
        if not 0.0 <= self.support_threshold < 1.0:
            raise ValueError(f"support_threshold={self.support_threshold!r}: use a share in [0, 1) "
                             "(0 = max over every action)")


def supported(probs: torch.Tensor, threshold: float) -> torch.Tensor:
    """The actions BCQ's max may take (module docstring): ``probs / probs.max(-1) > threshold``, a bool tensor of
    ``probs``' shape (every action when ``threshold`` is 0; the most likely action always)."""
    if threshold <= 0:
        return torch.ones_like(probs, dtype=torch.bool)
    return probs / probs.max(-1, keepdim=True).values > threshold


def constrained_max(values: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """max over the last axis of ``values`` where ``mask`` (same shape, bool) holds; every action if None."""
    if mask is None:
        return values.max(-1).values
    return values.masked_fill(~mask, -torch.inf).max(-1).values


def _obs(frames: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Observations s_idx of one episode from its frames (T+1, 3, 84, 84): concat(frame_{t-1}, frame_t)."""
    return np.concatenate([frames[np.maximum(idx - 1, 0)], frames[idx]], axis=1)


def n_step_targets_parts(rewards: np.ndarray, n: int, gamma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each t: (discounted n-step reward sum, gamma^n or 0, index of the bootstrap state or -1).

    The bootstrap is dropped (factor 0) when t + n >= T: the episode ended (a crash or t = H, both terminal).
    """
    T = len(rewards)
    sums, factors, boot = np.zeros(T), np.zeros(T), np.full(T, -1)
    for t in range(T):
        k = min(n, T - t)
        sums[t] = float(np.sum(rewards[t:t + k] * gamma ** np.arange(k)))
        if t + n < T:
            factors[t], boot[t] = gamma ** n, t + n
    return sums, factors, boot


def fitted_q_iteration(q: nn.Module, obs_of: Callable[[np.ndarray], torch.Tensor], data: dict, cfg: QConfig,
                       progress: bool = True) -> tuple[nn.Module, list[dict]]:
    """Fitted Q iteration (module docstring) of ``q`` (a copy; obs -> (B, actions) values).

    ``data``: one entry per transition: ``state`` (index for ``obs_of``), ``action``, ``ret`` (discounted n-step
    reward sum), ``factor`` (gamma^n, 0 without bootstrap), ``boot`` (the bootstrap state's index, -1 without) and
    ``val`` (held out); optionally ``support``, a bool array (states, actions) indexed like ``obs_of``: the actions
    the max at a bootstrap state may take (``supported``; absent: every action). ``obs_of(indices)`` gives the
    network's input. Returns the best iteration's network and the per-iteration curve (train loss, held-out TD
    error)."""
    from tqdm import tqdm

    q = copy.deepcopy(q).train()
    opt = torch.optim.Adam(q.parameters(), lr=cfg.lr)
    tr, va = np.flatnonzero(~data["val"]), np.flatnonzero(data["val"])

    def targets(target: nn.Module, idx: np.ndarray) -> torch.Tensor:
        y = torch.as_tensor(data["ret"][idx], dtype=torch.float32)
        has = data["boot"][idx] >= 0
        if has.any():
            with torch.no_grad():
                at = data["boot"][idx][has]
                mask = torch.as_tensor(data["support"][at]) if "support" in data else None
                best = constrained_max(target(obs_of(at)), mask)
            y[torch.from_numpy(has)] += torch.as_tensor(data["factor"][idx][has], dtype=torch.float32) * best
        return y

    def td_loss(net: nn.Module, target: nn.Module, idx: np.ndarray) -> torch.Tensor:
        pred = net(obs_of(data["state"][idx])).gather(1, torch.as_tensor(data["action"][idx])[:, None])[:, 0]
        return F.smooth_l1_loss(pred, targets(target, idx), reduction="sum")

    best, best_state, since, curve = np.inf, copy.deepcopy(q.state_dict()), 0, []
    for it in range(cfg.iterations):
        target = copy.deepcopy(q).eval()
        order = tr[np.random.default_rng([cfg.seed, it]).permutation(len(tr))]
        t0, losses = time.perf_counter(), []
        for b in tqdm(range(0, len(order), cfg.batch_size), desc=f"Q iteration {it + 1}", disable=not progress,
                      leave=False):
            idx = np.sort(order[b:b + cfg.batch_size])
            loss = td_loss(q, target, idx) / len(idx)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
        with torch.no_grad():
            held = (sum(float(td_loss(q, target, va[b:b + 256])) for b in range(0, len(va), 256)) / len(va)
                    if len(va) else float("nan"))
        curve.append({"iteration": it + 1, "td_loss": float(np.mean(losses)), "val_td_error": held,
                      "seconds": time.perf_counter() - t0})
        if not len(va) or held < best - 1e-6:
            best, best_state, since = held, copy.deepcopy(q.state_dict()), 0
        else:
            since += 1
            if since >= cfg.patience:
                break
    q.load_state_dict(best_state)
    return q.eval(), curve


def fit_q(trajectories: list[dict], critic: Critic, cfg: QConfig, progress: bool = True, actor: Actor | None = None):
    """Fit Q_z on rollouts (``colalib.sim.rollout`` trajectories: frames, actions, rewards, out_of_lane, terminal) of
    the specialist ``actor``: its probabilities at the replay's states give the targets' supported actions (BCQ,
    needed when ``cfg.support_threshold > 0``). Returns (QNetwork, per-iteration curve, the support's statistics or
    None when unconstrained)."""
    if cfg.support_threshold > 0 and actor is None:
        raise ValueError(f"support_threshold={cfg.support_threshold}: pass the actor that generated the rollouts "
                         "(its probabilities give the supported actions), or use support_threshold=0")
    from colalib.learn.objective import training_rewards

    torch.manual_seed(cfg.seed)
    q = QNetwork()
    q.trunk.load_state_dict(critic.trunk.state_dict())
    with torch.no_grad():
        q.head.weight.copy_(critic.head.weight.repeat(N_ACTIONS, 1))
        q.head.bias.copy_(critic.head.bias.repeat(N_ACTIONS))
    starts = np.cumsum([0] + [len(tr["actions"]) for tr in trajectories])
    n_val = int(round(cfg.val_fraction * len(trajectories))) if len(trajectories) > 1 else 0
    held = set(np.random.default_rng([cfg.seed, 1]).permutation(len(trajectories))[:n_val].tolist())
    parts = {k: [] for k in ("state", "action", "ret", "factor", "boot", "val")}
    for e, tr in enumerate(trajectories):
        r = training_rewards(cfg.objective, tr["rewards"], tr["out_of_lane"], tr["terminal"])
        sums, factors, boot = n_step_targets_parts(r, cfg.n_step, cfg.gamma)
        T = len(r)
        parts["state"].append(starts[e] + np.arange(T))
        parts["action"].append(np.asarray(tr["actions"], np.int64))
        parts["ret"].append(sums)
        parts["factor"].append(factors)
        parts["boot"].append(np.where(boot >= 0, starts[e] + boot, -1))
        parts["val"].append(np.full(T, e in held))
    data = {k: np.concatenate(v) for k, v in parts.items()}
    episode_of = np.repeat(np.arange(len(trajectories)), np.diff(starts))

    def obs_of(idx: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.stack([_obs(trajectories[e]["frames"], np.array([i - starts[e]]))[0]
                                          for e, i in zip(episode_of[idx], idx)]))

    stats = None
    if cfg.support_threshold > 0:
        probs = torch.from_numpy(behaviour_probs(actor, obs_of, int(starts[-1])))
        data["support"] = supported(probs, cfg.support_threshold).numpy()
        stats = {"states": int(starts[-1]), "mean_supported_actions": float(data["support"].sum(1).mean())}
    q, curve = fitted_q_iteration(q, obs_of, data, cfg, progress)
    return q, curve, stats


@torch.no_grad()
def behaviour_probs(actor: Actor, obs_of: Callable[[np.ndarray], torch.Tensor], n: int, batch: int = 256) -> np.ndarray:
    """pi(.|s) of ``actor`` at the states ``0..n-1`` of ``obs_of``: (n, actions) float32."""
    actor = actor.eval()
    out = [torch.softmax(actor(obs_of(np.arange(b, min(b + batch, n)))), 1) for b in range(0, n, batch)]
    return torch.cat(out).numpy() if out else np.zeros((0, N_ACTIONS), np.float32)
