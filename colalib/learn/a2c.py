"""Synchronous advantage actor-critic: the A2C form of the paper's A3C, and Algorithm 1 on it.

A deviation from the paper (which trains A3C with 12 asynchronous workers), made for two measured reasons: with two
asynchronous workers every run was a different draw (the claims table changed sign between runs), and a batched
synchronous update gives more env steps per second on 2 cores (steady state, ``benchmarks/train_throughput.py``:
1.73x A3C at a00e639 on a loaded machine, 1.29x at 506119c on a free one, 1.16x at 72386c6 on a free but slower
one; the steady-state rate is a difference of two timings and swings by 25 % between rounds). The same benchmark's
CPU budget (one thread: env step 3.09 ms, rollout forward 0.56 ms, this update 2.65 ms per env step at 72386c6)
bounds any synchronous trainer of these two networks on 2 cores at 1.41x A3C (1.61x with a shared trunk), and this
one reaches 82 % of that bound, so overlapping the env with the learner or computing gradients in the env workers
cannot reach the competent-policies issue's 2.5x.
The asynchronous trainer stays available (``colalib.learn.a3c``).

One update (CleanRL's ``ppo_atari`` layout without the clipped epochs; SB3's A2C):

1. ``n_step`` steps of ``n_envs`` envs in lockstep (``colalib.learn.vecenv``): one batched actor and critic forward
   per step, actions a ~ pi(.|s; theta) drawn from one seeded generator;
2. n-step returns ``R_t = r_t + gamma R_{t+1}`` with ``R_n = V(s_n)``, never bootstrapped past the end of an
   episode (H is part of the task: there is no truncation), on the training reward ``colalib.learn.objective``;
3. advantages ``R_t - V(s_t)``, normalised within each mode's samples;
4. actor loss ``-mean(log pi(a|s) A) - c_H mean(H(pi(.|s))) + beta_k mean(KL(pi_0(.|s) || pi(.|s)))`` (the last
   term, kickstarting toward the warm start pi_0 with beta annealed linearly to 0, keeps what the warm start drives
   well while RL improves it), critic loss ``mean((V(s) - R)^2) / 2``; gradient norms clipped; two Adam optimizers
   (separate actor and critic networks, as the authors' code). Optionally (``teacher_coef > 0``, kickstarting from
   the privileged teacher, Schmitt et al. 2018) ``+ c_T mean CE(pi(.|s), a_teacher(s))`` over the visited states in
   which the car ahead limits the scripted teacher's speed (``teacher_states``), the teacher labelling each state in
   the env's worker (``VecEnv.labels``): car following stays supervised while RL is free on the open road.

``mode`` is a weather (``cloudy``, ``rainy``, ``dynamic``: one stationary or the dynamic mode in every env) or
``meta``: Algorithm 1, half the envs in z_c and half in z_r, and the update is the mean over the two modes of each
mode's loss, so its gradient is the mean of the per-mode policy gradients
``theta_{k+1} = theta_k + alpha / |Z| sum_z grad J_z``; or ``maml``: first-order MAML on the same envs, whose inner
step (``colalib.learn.maml.adapt``) is taken on the first half of each rollout and evaluated on the second.
``critic_warmup_steps`` first fits the critic alone on the warm-start policy's returns, so the first actor update
does not follow critic error. ``critic_input = "privileged"`` gives the run an asymmetric critic (Pinto et al. 2018):
V reads the simulator's state (``colalib.sim.drivers.privileged_state``: speed, gap and closing speed to the car
ahead, the lane, the weather, the clock), not the camera, while the actor stays camera-only; the paper's critic sees
the camera (``camera``, the default). Such a critic exists only in training: a camera critic for the final policy is
fitted afterwards (``colalib.learn.models``). ``update = "ppo"`` replaces steps 3-4 by PPO's clipped epochs over the
rollout with GAE advantages (``colalib.learn.a2c_ppo``), a named option.

Deterministic: the parent draws every action and episode seed, so the same config gives the same weights to the
bit on one machine whatever the process timing. A checkpoint holds tensors and plain numbers only (loaded with
``weights_only=True``); each env's state is rebuilt by replaying its episode's actions from its seed, so a killed run
resumed from its checkpoint ends identical to an uninterrupted one (both tested).
"""

from __future__ import annotations

import copy
import dataclasses
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from torch.nn import functional as F

from colalib.learn.a2c_rollout import critic_batch, returns_of, rollout
from colalib.learn.actor_critic import descend
from colalib.learn.kickstart import TEACHER_STATES, kickstart_kl, kl_weight, teacher_term
from colalib.learn.nets import Actor, Critic, StateCritic, learn_threads, preprocess, sample_actions
from colalib.learn.objective import OBJECTIVES
from colalib.learn.vecenv import EnvSpec, VecEnv
from colalib.pipeline import results
from colalib.pipeline.config import DEFAULT_WORLD
from colalib.pipeline.seeding import keyed_seed
from colalib.sim.weather import ENV_MODES, MODES

BATCHED = ("meta", "maml")
"""Modes whose envs are split evenly over the modes of Z."""
A2C_MODES = (*ENV_MODES, *BATCHED)
CRITIC_INPUTS = ("camera", "privileged")
UPDATES = ("a2c", "ppo")


@dataclass
class A2CConfig:
    """One synchronous actor-critic run (fields documented in the module docstring)."""

    mode: str = "dynamic"
    """A weather (every env in it), ``meta`` (Algorithm 1: half the envs in each mode of Z) or ``maml`` (first-order
    MAML over the modes of Z, half the envs in each)."""
    objective: str = "aligned"
    """The training reward: ``aligned`` (default), ``clip`` or ``sign`` (``colalib.learn.objective``)."""
    max_steps: int = 200_000
    """Env steps in all (all envs)."""
    n_envs: int = 16
    workers: int = 2
    """Env worker processes (0: every env in this process)."""
    n_step: int = 16
    gamma: float = 0.99
    lr_actor: float = 2e-4
    lr_critic: float = 3e-4
    entropy_coef: float = 0.01
    max_grad_norm: float = 0.5
    normalize_advantages: bool = True
    kl_coef: float = 0.0
    """Initial weight of KL(pi_0 || pi) toward the initial (warm-start) actor; 0 switches it off."""
    kl_anneal_steps: int = 0
    """Env steps over which the KL weight falls linearly to 0 (0: constant)."""
    critic_warmup_steps: int = 0
    """Env steps at the start in which only the critic learns."""
    maml_alpha: float = 0.01
    """MAML's inner SGD step size (``colalib.learn.maml.adapt``), mode ``maml`` only."""
    teacher_coef: float = 0.0
    """Weight of the privileged teacher's cross-entropy on the visited states (module docstring); 0: off."""
    update: str = "a2c"
    """The step after each rollout: ``a2c`` (one gradient step on the n-step advantages) or ``ppo``: PPO's clipped
    surrogate over ``ppo_epochs`` passes of ``ppo_minibatches`` minibatches, GAE advantages (``a2c_ppo``)."""
    ppo_epochs: int = 4
    ppo_minibatches: int = 4
    clip_range: float = 0.2
    gae_lambda: float = 0.95
    critic_input: str = "camera"
    """What the critic sees: ``camera`` (the paper's: the observation, as the actor) or ``privileged``: an asymmetric
    critic (``nets.StateCritic`` on ``colalib.sim.drivers.privileged_state``: speed, the car ahead, the lane, the
    weather, the clock) while the actor stays camera-only (module docstring)."""
    teacher_states: str = "following"
    """Where the teacher term applies (``colalib.learn.kickstart.TEACHER_STATES``): ``following`` (states in which
    the car ahead limits the teacher's speed), ``braking`` (those of them in which the teacher brakes: its label's
    throttle is below 0) or ``all``."""
    horizon: int = 1200
    delta_t: float = 1.0
    n_npc: int = 6
    world: str = DEFAULT_WORLD
    """The world's setting (``colalib.pipeline.config.WORLDS``)."""
    seed: int = 0
    checkpoint_every: int = 50
    """Updates between checkpoints."""
    snapshots: int = 0
    """Keep this many snapshots of (actor, critic), after the update that crosses each ``k / snapshots`` of
    ``max_steps`` (the last one is the final weights); the caller picks one on validation seeds."""
    learn_threads: int = 2
    """torch threads of the gradient step (the env workers wait meanwhile, so the cores are free); the rollout's
    forward passes run with one thread while the workers step. Results depend on it (float reduction order)."""

    def __post_init__(self):
        if self.mode not in A2C_MODES:
            raise ValueError(f"unknown A2C mode {self.mode!r}; use one of {A2C_MODES}")
        if self.objective not in OBJECTIVES:
            raise ValueError(f"unknown objective {self.objective!r}; use one of {OBJECTIVES}")
        if self.n_envs < 1 or (self.mode in BATCHED and self.n_envs % len(MODES)):
            raise ValueError(f"n_envs must be >= 1 (a multiple of {len(MODES)} for meta), got {self.n_envs}")
        if self.n_step < (2 if self.mode == "maml" else 1):
            raise ValueError(f"n_step must be >= 1 (>= 2 for maml: its halves), got {self.n_step}")
        if self.learn_threads < 1:
            raise ValueError(f"learn_threads must be >= 1, got {self.learn_threads}")
        if self.update not in UPDATES or (self.update == "ppo" and self.mode == "maml"):
            raise ValueError(f"update must be one of {UPDATES} (ppo not with mode maml), got {self.update!r}")
        if self.update == "ppo" and not 1 <= self.ppo_minibatches <= self.n_step * self.n_envs:
            raise ValueError(f"ppo_minibatches must be in 1..n_step x n_envs, got {self.ppo_minibatches}")
        if self.critic_input not in CRITIC_INPUTS:
            raise ValueError(f"critic_input must be one of {CRITIC_INPUTS}, got {self.critic_input!r}")
        if self.teacher_states not in TEACHER_STATES:
            raise ValueError(f"teacher_states must be one of {TEACHER_STATES}, got {self.teacher_states!r}")

    def env_modes(self) -> list[str]:
        if self.mode in BATCHED:
            return [MODES[i * len(MODES) // self.n_envs] for i in range(self.n_envs)]
        return [self.mode] * self.n_envs


CRITICS = {"camera": Critic, "privileged": StateCritic}
"""The critic class of each ``A2CConfig.critic_input``."""


def make_critic(cfg: A2CConfig) -> Critic | StateCritic:
    """A fresh critic of the kind ``cfg.critic_input`` names."""
    return CRITICS[cfg.critic_input]()


def losses(cfg: A2CConfig, actor: Actor, critic: Critic | StateCritic, teacher: Actor | None, x: torch.Tensor,
           actions: torch.Tensor, returns: torch.Tensor, groups: list[torch.Tensor], kl_weight: float,
           labels: torch.Tensor | None = None, following: torch.Tensor | None = None,
           critic_x: torch.Tensor | None = None):
    """Actor and critic losses of one batch (module docstring, step 4): the mean over ``groups`` (index tensors,
    one per mode) of each group's loss. x (B, 6, 84, 84) float; actions, returns (B,); labels and following (B,):
    the privileged teacher's label of each state (``teacher_coef > 0`` only); critic_x: the critic's input when it
    is not x (the privileged state, (B, features))."""
    logits, values = actor(x), critic(x if critic_x is None else critic_x)
    logp_all = torch.log_softmax(logits, 1)
    logp = logp_all.gather(1, actions[:, None])[:, 0]
    entropy = -(logp_all.exp() * logp_all).sum(1)
    adv = returns - values.detach()
    actor_loss = critic_loss = 0.0
    for g in groups:
        a = adv[g]
        if cfg.normalize_advantages and len(g) > 1:
            a = (a - a.mean()) / (a.std() + 1e-8)
        actor_loss = actor_loss + (-(logp[g] * a).mean() - cfg.entropy_coef * entropy[g].mean()) / len(groups)
        critic_loss = critic_loss + 0.5 * F.mse_loss(values[g], returns[g]) / len(groups)
    kl = torch.zeros(())
    if teacher is not None and kl_weight > 0:
        kl = kickstart_kl(teacher, x, logp_all)
        actor_loss = actor_loss + kl_weight * kl
    imitation = teacher_term(cfg, logp_all, labels, following)
    actor_loss = actor_loss + cfg.teacher_coef * imitation
    return actor_loss, critic_loss, {"entropy": float(entropy.detach().mean()), "value": float(values.detach().mean()),
                                     "kl": float(kl.detach()), "teacher_ce": float(imitation.detach())}


class _Run:
    """The whole state of a run: nets, optimizers, sampling generator, counters, per-env episodes, curve."""

    def __init__(self, cfg: A2CConfig, init: tuple[Actor, Critic | StateCritic | None] | None):
        torch.manual_seed(cfg.seed)
        self.cfg = cfg
        self.actor = copy.deepcopy(init[0]) if init else Actor()
        self.critic = copy.deepcopy(init[1]) if init and init[1] is not None else make_critic(cfg)
        kind = CRITICS[cfg.critic_input]
        if type(self.critic) is not kind:
            raise ValueError(f"critic_input={cfg.critic_input!r} needs a {kind.__name__} critic, "
                             f"init gave a {type(self.critic).__name__}; pass a2c.make_critic(cfg)")
        self.teacher = copy.deepcopy(self.actor).eval() if cfg.kl_coef > 0 else None
        self.opt_a = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr_actor)
        self.opt_c = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr_critic)
        self.gen = torch.Generator().manual_seed(keyed_seed(cfg.seed, 10_000, 0))
        self.steps = self.updates = 0
        self.curve: list[dict] = []
        self.snapshots: list[dict] = []
        n = cfg.n_envs
        self.episode = [0] * n
        self.actions: list[list[int]] = [[] for _ in range(n)]
        self.stats = [[0.0, 0.0, 0.0] for _ in range(n)]  # evaluation return, training return, speed sum
        self.seconds = 0.0  # wall time of the training up to the last checkpoint, over every resumed call

    def state_dict(self) -> dict:
        return {"cfg": asdict(self.cfg), "actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
                "teacher": None if self.teacher is None else self.teacher.state_dict(),
                "opt_a": self.opt_a.state_dict(), "opt_c": self.opt_c.state_dict(), "gen": self.gen.get_state(),
                "steps": self.steps, "updates": self.updates, "curve": self.curve, "episode": self.episode,
                "actions": self.actions, "stats": self.stats, "snapshots": self.snapshots, "seconds": self.seconds}

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        if self.teacher is not None:
            self.teacher.load_state_dict(state["teacher"])
        self.opt_a.load_state_dict(state["opt_a"])
        self.opt_c.load_state_dict(state["opt_c"])
        self.gen.set_state(state["gen"])
        for k in ("steps", "updates", "curve", "episode", "actions", "stats", "snapshots", "seconds"):
            setattr(self, k, state[k])


def _checkpoint(run: _Run, path: Path | None, since: tuple[float, float]) -> None:
    """Save ``run``, its ``seconds`` brought up to now (``since``: its seconds at this call's start, and the
    ``perf_counter`` then)."""
    run.seconds = since[0] + time.perf_counter() - since[1]
    if path is not None:
        with results.atomic_path(path) as tmp:
            torch.save(run.state_dict(), tmp)


class TrainResult(NamedTuple):
    actor: Actor
    critic: Critic | StateCritic
    curve: list[dict]
    """One dict per finished episode: evaluation return, training return, length, mean speed, crash flag, mode and
    the env steps so far."""
    snapshots: list[dict]
    """``cfg.snapshots`` dicts: steps, updates, actor and critic state dicts."""
    seconds: float
    """Wall time of the training, summed over a killed run's calls (each counted up to its last checkpoint)."""


def fit_camera_critic(cfg: A2CConfig, actor: Actor, critic: Critic, steps: int, checkpoint: Path | None = None,
                      progress: bool = True) -> Critic:
    """A camera critic for ``actor``: a copy of ``critic`` trained alone for ``steps`` env steps on ``actor``'s returns
    (``cfg``'s envs and objective; every step a critic warm-up step, so the actor does not change; episode seeds of
    its own). What a privileged-critic run gives the stages that need V(s) from the camera (COLA, Q-mix)."""
    fit = dataclasses.replace(cfg, critic_input="camera", max_steps=int(steps), critic_warmup_steps=int(steps),
                              snapshots=0, kl_coef=0.0, kl_anneal_steps=0, teacher_coef=0.0,
                              seed=keyed_seed(cfg.seed, 10_001, 0))
    return train(fit, checkpoint=checkpoint, init=(actor, critic), progress=progress).critic


def _snapshot_due(run: _Run) -> bool:
    cfg = run.cfg
    k = len(run.snapshots) + 1
    return k <= cfg.snapshots and run.steps * cfg.snapshots >= k * cfg.max_steps


def train(cfg: A2CConfig, checkpoint: Path | None = None, init: tuple | None = None, progress: bool = True,
          stop_after_updates: int | None = None) -> TrainResult:
    """Train and return the final (actor, critic), the learning curve and the snapshots (``TrainResult``).

    ``init``: copies of (actor, critic); critic None: a fresh one of ``cfg.critic_input``'s kind, seeded by
    ``cfg.seed``. ``checkpoint``: resume from / save to this file (not another configuration's).
    ``stop_after_updates`` ends this call early (a simulated kill in tests).
    """
    from tqdm import tqdm

    run = _Run(cfg, init)
    state = None
    if checkpoint is not None and Path(checkpoint).exists():
        state = torch.load(checkpoint, weights_only=True)
        if state["cfg"] != asdict(cfg):
            state = None
    if state is not None:
        run.load_state_dict(state)
    since = (run.seconds, time.perf_counter())
    modes = cfg.env_modes()
    groups = [torch.as_tensor([i for i in range(cfg.n_envs) if modes[i] == m]) for m in dict.fromkeys(modes)]
    from colalib.learn.dagger import default_teacher

    teach = default_teacher() if cfg.teacher_coef > 0 else None
    specs = [EnvSpec(m, cfg.horizon, cfg.delta_t, cfg.n_npc, teach, world=cfg.world) for m in modes]
    bar = tqdm(total=cfg.max_steps, initial=run.steps, desc=f"a2c {cfg.mode}", disable=not progress, leave=False,
               mininterval=2.0)
    this_call = 0
    with VecEnv(specs, cfg.workers) as venv:
        # env i's e-th episode has the seed keyed by (i, e)
        seeds = {i: keyed_seed(cfg.seed, i, run.episode[i]) for i in range(cfg.n_envs)}
        start = venv.replay({i: (seeds[i], run.actions[i]) for i in range(cfg.n_envs)})
        obs = np.stack([start[i] for i in range(cfg.n_envs)])
        while run.steps < cfg.max_steps and (stop_after_updates is None or this_call < stop_after_updates):
            obs = _update(run, venv, obs, groups, modes)
            this_call += 1
            if _snapshot_due(run):
                run.snapshots.append({"steps": run.steps, "updates": run.updates,
                                      "actor": copy.deepcopy(run.actor.state_dict()),
                                      "critic": copy.deepcopy(run.critic.state_dict())})
            bar.update(cfg.n_step * cfg.n_envs)
            if run.updates % cfg.checkpoint_every == 0:
                _checkpoint(run, checkpoint, since)
    bar.close()
    _checkpoint(run, checkpoint, since)
    return TrainResult(run.actor.eval(), run.critic.eval(), run.curve, run.snapshots, run.seconds)


def _update(run: _Run, venv: VecEnv, obs: np.ndarray, groups: list[torch.Tensor], modes: list[str]) -> np.ndarray:
    """One rollout of ``n_step`` steps and one gradient step; returns the observations after the rollout."""
    cfg = run.cfg
    if cfg.mode == "maml":
        from colalib.learn.a2c_maml import maml_update  # it builds on this module's rollout

        return maml_update(run, venv, obs, groups, modes)
    if cfg.update == "ppo":
        from colalib.learn.a2c_ppo import ppo_update  # it builds on this module's rollout

        return ppo_update(run, venv, obs, groups, modes)
    buf, obs = rollout(run, venv, obs, cfg.n_step, modes, lambda o: sample_actions(run.actor, o, run.gen))
    returns = returns_of(run, buf, obs)
    with learn_threads(cfg.learn_threads):
        _gradient_step(run, buf, returns, groups)
    run.updates += 1
    return obs


def _gradient_step(run: _Run, buf: dict, returns: np.ndarray, groups: list[torch.Tensor]) -> None:
    cfg, n = run.cfg, run.cfg.n_envs
    # Flatten step-major; group g's samples are its envs at every step.
    x = preprocess(buf["obs"].reshape(-1, *buf["obs"].shape[2:]))
    flat_groups = [torch.cat([g + k * n for k in range(cfg.n_step)]) for g in groups]
    labels = {k: torch.as_tensor(buf[k].reshape(-1)) for k in ("label", "following") if k in buf}
    actor_loss, critic_loss, _ = losses(cfg, run.actor, run.critic, run.teacher, x,
                                        torch.as_tensor(buf["act"].reshape(-1)),
                                        torch.as_tensor(returns.reshape(-1), dtype=torch.float32), flat_groups,
                                        kl_weight(cfg, run.steps), labels.get("label"), labels.get("following"),
                                        critic_batch(run, buf) if cfg.critic_input == "privileged" else None)
    descend(run.opt_c, run.critic, critic_loss, cfg.max_grad_norm)
    if run.steps > cfg.critic_warmup_steps:
        descend(run.opt_a, run.actor, actor_loss, cfg.max_grad_norm)
