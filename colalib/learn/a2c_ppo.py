"""PPO's clipped update on the synchronous trainer (``colalib.learn.a2c`` with ``update = "ppo"``; Schulman et al.
2017, in CleanRL's ``ppo_atari`` layout).

A named option next to the A2C step, off by default: built because A2C takes one gradient step per rollout (300k env
steps are a few thousand small steps); measured in a theta_c probe, it drove slower than A2C and was no better on
validation seeds (``colalib.learn.models``' docstring). Per update:

1. one rollout of ``n_step`` steps of the ``n_envs`` envs acting with theta_old (``a2c_rollout.rollout``);
2. log pi_old(a|s) and V_old(s) of every sample, GAE(``gae_lambda``) advantages bootstrapped from the critic and never
   past the end of an episode (``actor_critic.gae_advantages``), returns ``R = A + V_old``; advantages normalised
   within each mode's samples;
3. ``ppo_epochs`` passes over the rollout, each in ``ppo_minibatches`` minibatches of a permutation drawn from the
   run's generator: actor loss ``-mean min(rho A, clip(rho, 1 - eps, 1 + eps) A) - c_H mean H(pi)`` with
   ``rho = pi(a|s) / pi_old(a|s)``, ``eps = clip_range``, plus the kickstarting and teacher terms as A2C's
   (``colalib.learn.kickstart``); critic loss ``mean((V - R)^2) / 2``; each term the mean over the modes present of
   the mode's mean (Algorithm 1's average in mode ``meta``); gradient norms clipped; actor steps only after
   ``critic_warmup_steps``.

Deterministic and resumable as the A2C step (the permutations come from the checkpointed generator).
"""

from __future__ import annotations

import numpy as np
import torch
from torch.nn import functional as F

from colalib.learn.a2c import _Run
from colalib.learn.a2c_rollout import bootstrap_values, critic_batch, rollout
from colalib.learn.actor_critic import descend, gae_advantages
from colalib.learn.kickstart import kickstart_kl, kl_weight, teacher_term
from colalib.learn.nets import learn_threads, preprocess, sample_actions
from colalib.learn.vecenv import VecEnv


def mode_mean(values: torch.Tensor, mode: torch.Tensor, n_modes: int) -> torch.Tensor:
    """The mean over the modes present in ``mode`` (one index per sample) of each mode's mean of ``values``."""
    means = [values[mode == m].mean() for m in range(n_modes) if bool((mode == m).any())]
    return torch.stack(means).mean()


def clipped_surrogate(logp: torch.Tensor, old_logp: torch.Tensor, adv: torch.Tensor, clip_range: float) -> torch.Tensor:
    """Per sample ``-min(rho A, clip(rho, 1 - eps, 1 + eps) A)``, ``rho = exp(logp - old_logp)``."""
    ratio = torch.exp(logp - old_logp)
    return -torch.min(ratio * adv, torch.clamp(ratio, 1.0 - clip_range, 1.0 + clip_range) * adv)


def ppo_update(run: _Run, venv: VecEnv, obs: np.ndarray, groups: list[torch.Tensor], modes: list[str]) -> np.ndarray:
    """One rollout and ``ppo_epochs`` x ``ppo_minibatches`` clipped steps (module docstring); returns the
    observations after the rollout."""
    cfg, n = run.cfg, run.cfg.n_envs
    buf, obs = rollout(run, venv, obs, cfg.n_step, modes, lambda o: sample_actions(run.actor, o, run.gen))
    with learn_threads(cfg.learn_threads):
        x = preprocess(buf["obs"].reshape(-1, *buf["obs"].shape[2:]))
        cx = critic_batch(run, buf) if cfg.critic_input == "privileged" else x
        acts = torch.as_tensor(buf["act"].reshape(-1))
        with torch.no_grad():
            old_logp = torch.log_softmax(run.actor(x), 1).gather(1, acts[:, None])[:, 0]
            values = run.critic(cx)
        adv = gae_advantages(buf["rew"], values.numpy().reshape(cfg.n_step, n), bootstrap_values(run, buf, obs),
                             cfg.gamma, cfg.gae_lambda, buf["done"])
        adv = torch.as_tensor(adv.reshape(-1), dtype=torch.float32)
        ret = adv + values
        env_mode = torch.zeros(n, dtype=torch.long)
        for m, g in enumerate(groups):
            env_mode[g] = m
        mode = env_mode.repeat(cfg.n_step)  # step-major, as the flattened buffers
        if cfg.normalize_advantages:
            for m in range(len(groups)):
                sel = mode == m
                if int(sel.sum()) > 1:
                    adv[sel] = (adv[sel] - adv[sel].mean()) / (adv[sel].std() + 1e-8)
        labels = {k: torch.as_tensor(buf[k].reshape(-1)) for k in ("label", "following") if k in buf}
        kl_w = kl_weight(cfg, run.steps)
        for _ in range(cfg.ppo_epochs):
            perm = torch.randperm(len(acts), generator=run.gen)
            for idx in torch.tensor_split(perm, cfg.ppo_minibatches):
                logp_all = torch.log_softmax(run.actor(x[idx]), 1)
                logp = logp_all.gather(1, acts[idx][:, None])[:, 0]
                entropy = -(logp_all.exp() * logp_all).sum(1)
                per_sample = clipped_surrogate(logp, old_logp[idx], adv[idx], cfg.clip_range)
                actor_loss = mode_mean(per_sample - cfg.entropy_coef * entropy, mode[idx], len(groups))
                if run.teacher is not None and kl_w > 0:
                    actor_loss = actor_loss + kl_w * kickstart_kl(run.teacher, x[idx], logp_all)
                if labels:
                    actor_loss = actor_loss + cfg.teacher_coef * teacher_term(
                        cfg, logp_all, labels["label"][idx], labels["following"][idx])
                v = run.critic(cx[idx])
                critic_loss = mode_mean(0.5 * F.mse_loss(v, ret[idx], reduction="none"), mode[idx], len(groups))
                descend(run.opt_c, run.critic, critic_loss, cfg.max_grad_norm)
                if run.steps > cfg.critic_warmup_steps:
                    descend(run.opt_a, run.actor, actor_loss, cfg.max_grad_norm)
    run.updates += 1
    return obs
