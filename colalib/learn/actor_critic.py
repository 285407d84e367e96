"""The actor-critic core shared by A3C, Algorithm 1 and first-order MAML (paper Appendix "Training Details").

A ``Worker`` owns its environment(s) (one ``Stream`` per mode of its batch), copies the global actor and critic
at the start of an update, rolls an n-step segment per stream, and applies the mean of the streams' gradients to
the global weights (A3C, Mnih et al. 2016):

    actor loss  = -mean_t[ log pi(a_t|s_t) * (R_t - V(s_t)) ] - beta * mean_t[ H(pi(.|s_t)) ]
    critic loss = smooth_l1(V(s_t), R_t),  R_t = sum_{k<n-t} gamma^k r_{t+k} + gamma^(n-t) V(s_n)

with rewards clipped to [-1, 1] for learning, no bootstrap past the end of an episode (H is part of the
task), an update every ``n_step = 10`` steps, gamma 0.99, Adam at lr 1e-4 dropped to 1e-5 and 1e-6 when
the mean episode reward stops improving (``LrPlateau``).

What each algorithm adds: ``colalib.learn.a3c`` runs workers (one in this process, or several asynchronous
processes) and checkpoints; ``colalib.learn.meta`` is Algorithm 1's batch of modes and its average;
``colalib.learn.maml`` is the first-order MAML gradient of one stream.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from colalib.learn import maml, meta
from colalib.learn.nets import Actor, Critic, preprocess
from colalib.pipeline.config import DEFAULT_WORLD
from colalib.pipeline.seeding import keyed_seed


@dataclass
class A3CConfig:
    """One A3C / meta-training run."""

    mode: str = "dynamic"
    """Weather: cloudy | rainy | dynamic for plain A3C, ``meta`` for Algorithm 1 over {cloudy, rainy}, or
    ``maml`` for first-order MAML over {cloudy, rainy} (inner step on one n-step segment)."""
    max_steps: int = 100_000
    """Stop after this many env steps (all workers, all modes)."""
    max_episodes: int | None = None
    """Also stop after this many finished episodes (the paper: 500)."""
    workers: int = 2
    n_step: int = 10
    gamma: float = 0.99
    lr_schedule: tuple = (1e-4, 1e-5, 1e-6)
    """Adam learning rates; the next one is used when the mean reward stops improving."""
    plateau_window: int = 20
    """Episodes in the moving mean that the plateau test watches."""
    plateau_patience: int = 60
    """Episodes without a new best moving mean before the learning rate drops."""
    entropy_beta: float = 0.01
    max_grad_norm: float = 40.0
    horizon: int = 1200
    delta_t: float = 1.0
    n_npc: int = 6
    world: str = DEFAULT_WORLD
    seed: int = 0
    checkpoint_every_s: float = 60.0
    maml_alpha: float = 0.01
    """MAML inner step size: theta' = theta - alpha * grad of the K-step policy-gradient loss (plain SGD)."""


# ----------------------------------------------------------------------------------------------------------
# Pure pieces (tested against hand-computed values)
# ----------------------------------------------------------------------------------------------------------


def n_step_returns(rewards, bootstrap, gamma: float, dones=None) -> np.ndarray:
    """R_t = r_t + gamma (1 - done_t) R_{t+1}, R_n = bootstrap, for one segment (rewards (n,), bootstrap a number:
    0 when the episode ended, A3C) or for N envs side by side (rewards and dones (n, N), bootstrap (N,), A2C).
    ``dones=None``: no episode ends inside the segment."""
    rewards = np.asarray(rewards, dtype=np.float64)
    out = np.zeros_like(rewards)
    acc = np.asarray(bootstrap, dtype=np.float64)
    for t in range(len(rewards) - 1, -1, -1):
        acc = rewards[t] + gamma * (acc if dones is None else (1.0 - dones[t]) * acc)
        out[t] = acc
    return out


def gae_advantages(rewards, values, bootstrap, gamma: float, lam: float, dones=None) -> np.ndarray:
    """Generalised advantage estimates (Schulman et al. 2016) of N envs side by side: rewards, values and dones
    (n, N), bootstrap (N,) the value after the segment;
    ``A_t = delta_t + gamma lam (1 - done_t) A_{t+1}``, ``delta_t = r_t + gamma (1 - done_t) V_{t+1} - V_t``,
    ``V_n = bootstrap``. lam = 1 gives the n-step return minus V, lam = 0 the one-step TD error."""
    rewards, values = np.asarray(rewards, np.float64), np.asarray(values, np.float64)
    dones = np.zeros_like(rewards) if dones is None else np.asarray(dones, np.float64)
    out = np.zeros_like(rewards)
    acc = np.zeros_like(rewards[0])
    nxt = np.asarray(bootstrap, np.float64)
    for t in range(len(rewards) - 1, -1, -1):
        live = 1.0 - dones[t]
        acc = rewards[t] + gamma * live * nxt - values[t] + gamma * lam * live * acc
        out[t] = acc
        nxt = values[t]
    return out


def segment_losses(actor: Actor, critic: Critic, obs: torch.Tensor, actions: torch.Tensor, returns: torch.Tensor,
                   entropy_beta: float) -> tuple[torch.Tensor, torch.Tensor, dict]:
    """Actor and critic losses of one segment. obs (n, 6, 84, 84) float, actions (n,), returns (n,)."""
    values = critic(obs)
    advantages = returns - values.detach()
    dist = actor.dist(obs)
    entropy = dist.entropy().mean()
    actor_loss = -(dist.log_prob(actions) * advantages).mean() - entropy_beta * entropy
    critic_loss = F.smooth_l1_loss(values, returns)
    return actor_loss, critic_loss, {"entropy": entropy.item(), "value": values.mean().item()}


class LrPlateau:
    """Steps through ``schedule`` when the moving mean episode reward has not improved for ``patience``."""

    def __init__(self, schedule, window: int, patience: int):
        self.schedule, self.window, self.patience = tuple(schedule), window, patience
        self.index, self.rewards, self.best, self.since_best = 0, [], -np.inf, 0

    @property
    def lr(self) -> float:
        return self.schedule[self.index]

    def observe(self, episode_reward: float) -> float:
        self.rewards.append(float(episode_reward))
        if len(self.rewards) >= self.window:
            mean = float(np.mean(self.rewards[-self.window:]))
            if mean > self.best + 1e-6 * abs(self.best if np.isfinite(self.best) else 0):
                self.best, self.since_best = mean, 0
            else:
                self.since_best += 1
                if self.since_best >= self.patience and self.index < len(self.schedule) - 1:
                    self.index += 1
                    self.since_best = 0
        return self.lr

    def state_dict(self) -> dict:
        return dict(self.__dict__)

    def load_state_dict(self, state: dict) -> None:
        self.__dict__.update(state)


class SharedAdam(torch.optim.Adam):
    """Adam whose moment estimates live in shared memory (so every worker updates the same optimizer).

    ``fused=True``: torch's one-pass CPU kernel (2.8 ms vs 12.3 ms per step of the actor's 1.7 M parameters on
    this machine; the per-tensor loop was 15 % of an A3C update). Same Adam update, up to float rounding.
    """

    def __init__(self, params, lr: float):
        super().__init__(params, lr=lr, fused=True)
        for group in self.param_groups:
            for p in group["params"]:
                state = self.state[p]
                state["step"] = torch.zeros(())
                state["exp_avg"] = torch.zeros_like(p.data)
                state["exp_avg_sq"] = torch.zeros_like(p.data)
                for v in state.values():
                    v.share_memory_()


# ----------------------------------------------------------------------------------------------------------
# Worker
# ----------------------------------------------------------------------------------------------------------


@dataclass
class Stream:
    """One env the worker drives, with its running episode."""

    mode: str
    mode_index: int
    env: object
    obs: np.ndarray | None = None
    episode: int = 0
    ep_reward: float = 0.0
    ep_len: int = 0
    ep_speed: float = 0.0
    ep_start: float = field(default_factory=time.perf_counter)
    actions: list = field(default_factory=list)
    """The running episode's actions (a checkpoint rebuilds the env by replaying them from the episode's seed)."""


class Worker:
    """Rolls n-step segments and applies their gradients to the global nets."""

    def __init__(self, cfg: A3CConfig, worker_id: int, actor: Actor, critic: Critic, opt_actor, opt_critic,
                 env_factory=None):
        from colalib.sim.env import DynamicWeatherDriving

        if env_factory is None:
            def env_factory(mode):
                return DynamicWeatherDriving(mode=mode, horizon=cfg.horizon, delta_t=cfg.delta_t, n_npc=cfg.n_npc,
                                             world=cfg.world)

        self.cfg, self.id = cfg, worker_id
        self.g_actor, self.g_critic, self.opt_actor, self.opt_critic = actor, critic, opt_actor, opt_critic
        self.actor, self.critic = copy.deepcopy(actor), copy.deepcopy(critic)
        modes = meta.modes_of(cfg.mode)
        self.streams = [Stream(m, i, env_factory(m)) for i, m in enumerate(modes)]
        self.gen = torch.Generator().manual_seed(keyed_seed(cfg.seed, worker_id, 99, 0))
        self.steps = 0

    def _reset(self, s: Stream) -> None:
        # an episode's seed: keyed by (worker, mode, episode)
        s.obs, _ = s.env.reset(seed=keyed_seed(self.cfg.seed, self.id, s.mode_index, s.episode))
        s.ep_reward, s.ep_len, s.ep_speed, s.ep_start = 0.0, 0, 0.0, time.perf_counter()
        s.actions = []

    def state_dict(self) -> dict:
        """Plain data (no env, no pickle): the sampling generator, the step count and each stream's running
        episode; ``load_state_dict`` rebuilds each env by replaying the episode's actions from its seed."""
        return {"gen": self.gen.get_state(), "steps": self.steps,
                "streams": [{"episode": s.episode, "started": s.obs is not None, "actions": list(s.actions),
                             "ep_reward": s.ep_reward, "ep_len": s.ep_len, "ep_speed": s.ep_speed}
                            for s in self.streams]}

    def load_state_dict(self, state: dict) -> None:
        self.gen.set_state(state["gen"])
        self.steps = state["steps"]
        for s, st in zip(self.streams, state["streams"]):
            s.episode, s.obs = st["episode"], None
            if st["started"]:
                self._reset(s)
                for a in st["actions"]:
                    s.obs, *_ = s.env.step(a)
                s.actions = list(st["actions"])
            s.ep_reward, s.ep_len, s.ep_speed = st["ep_reward"], st["ep_len"], st["ep_speed"]

    def segment_gradients(self, s: Stream, finished: list) -> tuple[list, list]:
        """Roll up to n steps in stream s; returns the actor and critic gradients of its loss."""
        if s.obs is None:
            self._reset(s)
        obs, actions, rewards = [], [], []
        done = False
        for _ in range(self.cfg.n_step):
            x = preprocess(s.obs)
            with torch.no_grad():
                probs = torch.softmax(self.actor(x), dim=1)[0]
            a = int(torch.multinomial(probs, 1, generator=self.gen))
            s.obs, r, done, _, info = s.env.step(a)
            s.actions.append(a)
            obs.append(x[0])
            actions.append(a)
            rewards.append(float(np.clip(r, -1.0, 1.0)))
            s.ep_reward += r
            s.ep_len += 1
            s.ep_speed += info.get("speed", 0.0)
            self.steps += 1
            if done:
                finished.append({"mode": s.mode, "reward": s.ep_reward, "length": s.ep_len,
                                 "speed": s.ep_speed / s.ep_len, "collided": bool(info.get("collided", False)),
                                 "worker": self.id, "seconds": time.perf_counter() - s.ep_start})
                s.episode += 1
                s.obs = None
                break
        if done:
            bootstrap = 0.0
        else:
            with torch.no_grad():
                bootstrap = float(self.critic(preprocess(s.obs))[0])
        returns = torch.as_tensor(n_step_returns(rewards, bootstrap, self.cfg.gamma), dtype=torch.float32)
        actor_loss, critic_loss, _ = segment_losses(self.actor, self.critic, torch.stack(obs),
                                                    torch.as_tensor(actions), returns, self.cfg.entropy_beta)
        self.actor.zero_grad()
        self.critic.zero_grad()
        actor_loss.backward()
        critic_loss.backward()
        # zero_grad() above sets the grads to None, so the next backward allocates new ones: no copy needed here.
        return [p.grad for p in self.actor.parameters()], [p.grad for p in self.critic.parameters()]

    def update(self, lr: float) -> list[dict]:
        """One update of the global nets (one segment per mode of the batch). Returns finished episodes."""
        self.actor.load_state_dict(self.g_actor.state_dict())
        self.critic.load_state_dict(self.g_critic.state_dict())
        finished: list[dict] = []
        if self.cfg.mode == "maml":
            per_mode = [maml.first_order_gradients(self, s, finished) for s in self.streams]
        else:
            per_mode = [self.segment_gradients(s, finished) for s in self.streams]
        g_actor = meta.mean_gradients([g[0] for g in per_mode])
        g_critic = meta.mean_gradients([g[1] for g in per_mode])
        for net, grads, opt in ((self.g_actor, g_actor, self.opt_actor), (self.g_critic, g_critic, self.opt_critic)):
            for p, g in zip(net.parameters(), grads):
                p.grad = g
            nn.utils.clip_grad_norm_(net.parameters(), self.cfg.max_grad_norm)
            for group in opt.param_groups:
                group["lr"] = lr
            opt.step()
        return finished


def descend(opt: torch.optim.Optimizer, net: nn.Module, loss: torch.Tensor | None, max_grad_norm: float) -> None:
    """One optimizer step of ``net`` on ``loss`` (None: on the gradients already in ``.grad``), its gradient norm
    clipped to ``max_grad_norm``."""
    if loss is not None:
        opt.zero_grad()
        loss.backward()
    nn.utils.clip_grad_norm_(net.parameters(), max_grad_norm)
    opt.step()
