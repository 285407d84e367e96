"""Asynchronous advantage actor-critic (paper Appendix "Training Details") and meta training (Algorithm 1).

Global actor and critic live in shared memory; each worker process owns its environment(s), copies the
global weights at the start of an n-step segment, computes the gradient of the segment's loss locally and
applies it to the global weights through a shared Adam (A3C, Mnih et al. 2016):

    actor loss  = -mean_t[ log pi(a_t|s_t) * (R_t - V(s_t)) ] - beta * mean_t[ H(pi(.|s_t)) ]
    critic loss = smooth_l1(V(s_t), R_t),  R_t = sum_{k<n-t} gamma^k r_{t+k} + gamma^(n-t) V(s_n)

with rewards clipped to [-1, 1] for learning, no bootstrap past the end of an episode (H is part of the
task), an update every ``n_step = 10`` steps, gamma 0.99, Adam at lr 1e-4 dropped to 1e-5 and 1e-6 when
the mean episode reward stops improving (``LrPlateau``).

Algorithm 1 (``mode="meta"``): each update draws the batch of modes Z^k = {z_c, z_r}; the worker rolls an
n-step segment in each mode's env with the current theta_k, computes each mode's policy gradient, and
applies their average (``mean_gradients``), i.e. theta_{k+1} = theta_k + alpha / |Z^k| sum_z grad J_z.

Determinism and resume: with one worker, training runs in the calling process and is deterministic (same
seed, identical weights). Checkpoints hold the weights, the optimizer, counters, the learning curve, the
RNG state and the pickled envs, so a killed run started again resumes exactly where the checkpoint was
taken. With several workers the interleaving of updates is up to the OS (as in any A3C); a resumed run
continues but is not bit-identical.
"""

from __future__ import annotations

import copy
import pickle
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from colalib import results
from colalib.nets import Actor, Critic, preprocess

META_MODES = ("cloudy", "rainy")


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
    seed: int = 0
    checkpoint_every_s: float = 60.0
    maml_alpha: float = 0.01
    """MAML inner step size: theta' = theta - alpha * grad of the K-step policy-gradient loss (plain SGD)."""


# ----------------------------------------------------------------------------------------------------------
# Pure pieces (tested against hand-computed values)
# ----------------------------------------------------------------------------------------------------------


def n_step_returns(rewards, bootstrap: float, gamma: float) -> np.ndarray:
    """R_t = r_t + gamma R_{t+1}, R_n = bootstrap (0 when the episode ended). rewards (n,) -> (n,)."""
    out = np.zeros(len(rewards))
    acc = float(bootstrap)
    for t in range(len(rewards) - 1, -1, -1):
        acc = float(rewards[t]) + gamma * acc
        out[t] = acc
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


def mean_gradients(grads: list[list[torch.Tensor | None]]) -> list[torch.Tensor | None]:
    """Algorithm 1's average over the mode batch: per parameter, (1/|Z|) sum_z g_z."""
    if len(grads) == 1:  # one mode: the average is the gradient itself (no copy)
        return list(grads[0])
    out = []
    for per_param in zip(*grads):
        present = [g for g in per_param if g is not None]
        if not present:
            out.append(None)
            continue
        total = present[0] + present[1] if len(present) > 1 else present[0].clone()
        for g in present[2:]:
            total += g
        out.append(total.div_(len(per_param)))
    return out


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


def episode_seed(root: int, worker: int, mode_index: int, episode: int) -> int:
    """Seed of one episode: a SeedSequence child keyed by (worker, mode, episode)."""
    return int(np.random.SeedSequence(root, spawn_key=(worker, mode_index, episode)).generate_state(1)[0] % 2**31)


@dataclass
class _Stream:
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


class Worker:
    """Rolls n-step segments and applies their gradients to the global nets."""

    def __init__(self, cfg: A3CConfig, worker_id: int, actor: Actor, critic: Critic, opt_actor, opt_critic,
                 env_factory=None):
        from colalib.env import DynamicWeatherDriving

        if env_factory is None:
            def env_factory(mode):
                return DynamicWeatherDriving(mode=mode, horizon=cfg.horizon, delta_t=cfg.delta_t, n_npc=cfg.n_npc)

        self.cfg, self.id = cfg, worker_id
        self.g_actor, self.g_critic, self.opt_actor, self.opt_critic = actor, critic, opt_actor, opt_critic
        self.actor, self.critic = copy.deepcopy(actor), copy.deepcopy(critic)
        modes = META_MODES if cfg.mode in ("meta", "maml") else (cfg.mode,)
        self.streams = [_Stream(m, i, env_factory(m)) for i, m in enumerate(modes)]
        self.gen = torch.Generator().manual_seed(episode_seed(cfg.seed, worker_id, 99, 0))
        self.steps = 0

    def _reset(self, s: _Stream) -> None:
        s.obs, _ = s.env.reset(seed=episode_seed(self.cfg.seed, self.id, s.mode_index, s.episode))
        s.ep_reward, s.ep_len, s.ep_speed, s.ep_start = 0.0, 0, 0.0, time.perf_counter()

    def _segment(self, s: _Stream, finished: list) -> tuple[list, list]:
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

    def _maml_segment(self, s: _Stream, finished: list) -> tuple[list, list]:
        """First-order MAML on one mode: adapt on one segment, take the gradient at theta' on the next."""
        g1_actor, g1_critic = self._segment(s, finished)
        with torch.no_grad():
            for p, g in zip(self.actor.parameters(), g1_actor):
                p -= self.cfg.maml_alpha * g
        g2_actor, g2_critic = self._segment(s, finished)
        self.actor.load_state_dict(self.g_actor.state_dict())  # next mode adapts from theta again
        return g2_actor, mean_gradients([g1_critic, g2_critic])

    def update(self, lr: float) -> list[dict]:
        """One update of the global nets (one segment per mode of the batch). Returns finished episodes."""
        self.actor.load_state_dict(self.g_actor.state_dict())
        self.critic.load_state_dict(self.g_critic.state_dict())
        finished: list[dict] = []
        segment = self._maml_segment if self.cfg.mode == "maml" else self._segment
        per_mode = [segment(s, finished) for s in self.streams]
        g_actor = mean_gradients([g[0] for g in per_mode])
        g_critic = mean_gradients([g[1] for g in per_mode])
        for net, grads, opt in ((self.g_actor, g_actor, self.opt_actor), (self.g_critic, g_critic, self.opt_critic)):
            for p, g in zip(net.parameters(), grads):
                p.grad = g
            nn.utils.clip_grad_norm_(net.parameters(), self.cfg.max_grad_norm)
            for group in opt.param_groups:
                group["lr"] = lr
            opt.step()
        return finished


# ----------------------------------------------------------------------------------------------------------
# Training driver
# ----------------------------------------------------------------------------------------------------------


def _new_state(cfg: A3CConfig, actor: Actor | None = None, critic: Critic | None = None):
    torch.manual_seed(cfg.seed)
    actor = actor if actor is not None else Actor()
    critic = critic if critic is not None else Critic()
    actor.share_memory()
    critic.share_memory()
    return actor, critic, SharedAdam(actor.parameters(), cfg.lr_schedule[0]), SharedAdam(critic.parameters(),
                                                                                        cfg.lr_schedule[0])


def _save(path: Path, payload: dict) -> None:
    with results.atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            pickle.dump(payload, f, protocol=pickle.HIGHEST_PROTOCOL)


def _done(cfg: A3CConfig, steps: int, episodes: int) -> bool:
    return steps >= cfg.max_steps or (cfg.max_episodes is not None and episodes >= cfg.max_episodes)


def train(cfg: A3CConfig, checkpoint: Path | None = None, init: tuple[Actor, Critic] | None = None,
          progress: bool = True, stop_after_updates: int | None = None, env_factory=None):
    """Train and return (actor, critic, curve). ``curve`` is a list of finished-episode dicts.

    ``init``: warm-start from (actor, critic) copies. ``checkpoint``: resume from / save to this file.
    ``stop_after_updates`` ends this call early (a time slice, or a simulated kill in tests).
    ``env_factory(mode) -> env`` replaces the driving env (one worker only; used by the learning test).
    """
    if cfg.workers < 1:
        raise ValueError(f"workers must be >= 1, got {cfg.workers}")
    if cfg.mode not in ("cloudy", "rainy", "dynamic", "meta", "maml"):
        raise ValueError(f"unknown training mode {cfg.mode!r}; use cloudy, rainy, dynamic, meta or maml")
    if cfg.workers == 1:
        return _train_inline(cfg, checkpoint, init, progress, stop_after_updates, env_factory)
    if env_factory is not None:
        raise ValueError("env_factory needs workers=1")
    return _train_processes(cfg, checkpoint, init, progress)


def _train_inline(cfg, checkpoint, init, progress, stop_after_updates, env_factory):
    from tqdm import tqdm

    state = pickle.loads(Path(checkpoint).read_bytes()) if checkpoint and Path(checkpoint).exists() else None
    if state is not None and state["cfg"] != asdict(cfg):
        state = None  # a checkpoint of another configuration is not resumed
    if state is None:
        init = (copy.deepcopy(init[0]), copy.deepcopy(init[1])) if init else (None, None)
        actor, critic, opt_a, opt_c = _new_state(cfg, *init)
        worker = Worker(cfg, 0, actor, critic, opt_a, opt_c, env_factory)
        curve, plateau, elapsed = [], LrPlateau(cfg.lr_schedule, cfg.plateau_window, cfg.plateau_patience), 0.0
    else:
        worker, curve, elapsed = state["worker"], state["curve"], state["elapsed"]
        plateau = LrPlateau(cfg.lr_schedule, cfg.plateau_window, cfg.plateau_patience)
        plateau.load_state_dict(state["plateau"])
        actor, critic = worker.g_actor, worker.g_critic
    t0, last_ckpt, updates = time.perf_counter(), time.perf_counter(), 0
    bar = tqdm(total=cfg.max_steps, initial=worker.steps, desc=f"a3c {cfg.mode}", disable=not progress,
               leave=False, mininterval=2.0)

    def snapshot():
        _save(checkpoint, {"cfg": asdict(cfg), "worker": worker, "curve": curve, "plateau": plateau.state_dict(),
                           "elapsed": elapsed + time.perf_counter() - t0})

    while not _done(cfg, worker.steps, len(curve)):
        before = worker.steps
        for ep in worker.update(plateau.lr):
            curve.append({**ep, "episode": len(curve) + 1, "steps": worker.steps, "lr": plateau.lr,
                          "wall_s": elapsed + time.perf_counter() - t0})
            plateau.observe(ep["reward"])
        bar.update(worker.steps - before)
        updates += 1
        if checkpoint and time.perf_counter() - last_ckpt > cfg.checkpoint_every_s:
            snapshot()
            last_ckpt = time.perf_counter()
        if stop_after_updates is not None and updates >= stop_after_updates:
            break
    bar.close()
    if checkpoint:
        snapshot()
    return actor, critic, curve


def _worker_main(cfg, worker_id, actor, critic, opt_a, opt_c, counter, episodes, lr, queue, stop):
    torch.set_num_threads(1)
    worker = Worker(cfg, worker_id, actor, critic, opt_a, opt_c)
    while not stop.is_set():
        before = worker.steps
        finished = worker.update(lr.value)
        with counter.get_lock():
            counter.value += worker.steps - before
        for ep in finished:
            with episodes.get_lock():
                episodes.value += 1
            queue.put(ep)
        if _done(cfg, counter.value, episodes.value):
            stop.set()


def _train_processes(cfg, checkpoint, init, progress):
    import torch.multiprocessing as mp
    from tqdm import tqdm

    state = torch.load(checkpoint, weights_only=False) if checkpoint and Path(checkpoint).exists() else None
    if state is not None and state["cfg"] != asdict(cfg):
        state = None
    # Copies: the global nets are trained in place, and the caller's warm start must stay what it was.
    init = (copy.deepcopy(init[0]), copy.deepcopy(init[1])) if init and state is None else (None, None)
    actor, critic, opt_a, opt_c = _new_state(cfg, *init)
    plateau = LrPlateau(cfg.lr_schedule, cfg.plateau_window, cfg.plateau_patience)
    curve, steps0, elapsed = [], 0, 0.0
    if state is not None:
        actor.load_state_dict(state["actor"])
        critic.load_state_dict(state["critic"])
        opt_a.load_state_dict(state["opt_actor"])
        opt_c.load_state_dict(state["opt_critic"])
        plateau.load_state_dict(state["plateau"])
        curve, steps0, elapsed = state["curve"], state["steps"], state["elapsed"]
        cfg_run = A3CConfig(**{**asdict(cfg), "seed": cfg.seed + 1000 * len(curve)})  # fresh episode seeds
    else:
        cfg_run = cfg
    ctx = mp.get_context("spawn")
    counter, episodes = ctx.Value("l", steps0), ctx.Value("l", len(curve))
    lr, queue, stop = ctx.Value("d", plateau.lr), ctx.Queue(), ctx.Event()
    procs = [ctx.Process(target=_worker_main, args=(cfg_run, w, actor, critic, opt_a, opt_c, counter, episodes, lr,
                                                    queue, stop), daemon=True) for w in range(cfg.workers)]
    for p in procs:
        p.start()
    t0, last_ckpt = time.perf_counter(), time.perf_counter()
    bar = tqdm(total=cfg.max_steps, initial=steps0, desc=f"a3c {cfg.mode} x{cfg.workers}", disable=not progress,
               leave=False, mininterval=2.0)
    seen = steps0

    def snapshot():
        with results.atomic_path(checkpoint) as tmp:
            torch.save({"cfg": asdict(cfg), "actor": actor.state_dict(), "critic": critic.state_dict(),
                        "opt_actor": opt_a.state_dict(), "opt_critic": opt_c.state_dict(),
                        "plateau": plateau.state_dict(), "curve": curve, "steps": counter.value,
                        "elapsed": elapsed + time.perf_counter() - t0}, tmp)

    try:
        while not stop.is_set() or not queue.empty():
            try:
                ep = queue.get(timeout=0.5)
            except Exception:  # queue.Empty
                ep = None
            if ep is not None:
                curve.append({**ep, "episode": len(curve) + 1, "steps": counter.value, "lr": plateau.lr,
                              "wall_s": elapsed + time.perf_counter() - t0})
                lr.value = plateau.observe(ep["reward"])
            bar.update(counter.value - seen)
            seen = counter.value
            if checkpoint and time.perf_counter() - last_ckpt > cfg.checkpoint_every_s:
                snapshot()
                last_ckpt = time.perf_counter()
            if not any(p.is_alive() for p in procs) and queue.empty():
                break
    finally:
        stop.set()
        for p in procs:
            p.join(timeout=30)
            if p.is_alive():
                p.terminate()
        bar.close()
    if any(p.exitcode not in (0, None) for p in procs):
        raise RuntimeError(f"an A3C worker failed (exit codes {[p.exitcode for p in procs]})")
    if checkpoint:
        snapshot()
    return actor, critic, curve
