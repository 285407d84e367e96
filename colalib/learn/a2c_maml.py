"""First-order MAML on the synchronous trainer (``colalib.learn.a2c`` mode ``maml``).

Per update and per mode of Z: the inner step ``colalib.learn.maml.adapt`` on the first half of the rollout (acting
with theta), the second half acted with that mode's theta', and the mean over modes of the actor gradients at theta'
applied to theta (the first-order approximation of Finn et al. 2017). The critic learns on both halves; the
kickstarting and teacher terms act on theta.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.nn import functional as F

from colalib.learn import maml
from colalib.learn.a2c import _Run
from colalib.learn.a2c_rollout import critic_batch, returns_of, rollout
from colalib.learn.a2c_rollout import flat_group as _flat
from colalib.learn.actor_critic import descend
from colalib.learn.kickstart import kickstart_kl, kl_weight, teacher_term
from colalib.learn.nets import learn_threads, preprocess, sample_actions
from colalib.learn.vecenv import VecEnv


def maml_update(run: _Run, venv: VecEnv, obs: np.ndarray, groups: list[torch.Tensor], modes: list[str]):
    """First-order MAML (``colalib.learn.maml``): per mode, the inner step on the first half of the rollout (acting
    with theta), act with that mode's theta' in the second half, and apply the mean over modes of the actor
    gradients at theta' to theta. The critic learns on both halves; kickstarting acts on theta."""
    cfg = run.cfg
    half = cfg.n_step // 2
    support, mid = rollout(run, venv, obs, half, modes, lambda o: sample_actions(run.actor, o, run.gen))
    ret_s = returns_of(run, support, mid)
    adapted = []
    with learn_threads(cfg.learn_threads):
        for g in groups:
            x = preprocess(_flat(support["obs"], g))
            with torch.no_grad():
                adv = torch.as_tensor(_flat(ret_s, g), dtype=torch.float32) - run.critic(critic_batch(run, support, g))
            adapted.append(maml.adapt(run.actor, x, torch.as_tensor(_flat(support["act"], g)), adv,
                                      cfg.maml_alpha, cfg.entropy_coef, cfg.normalize_advantages))

    def act_adapted(o):
        out = [0] * len(o)
        for j, g in enumerate(groups):
            for i, a in zip(g.tolist(), sample_actions(adapted[j], o[g.numpy()], run.gen)):
                out[i] = a
        return out

    query, obs = rollout(run, venv, mid, cfg.n_step - half, modes, act_adapted)
    ret_q = returns_of(run, query, obs)
    with learn_threads(cfg.learn_threads):
        grads = [torch.zeros_like(p) for p in run.actor.parameters()]
        for j, g in enumerate(groups):
            x = preprocess(_flat(query["obs"], g))
            with torch.no_grad():
                adv = torch.as_tensor(_flat(ret_q, g), dtype=torch.float32) - run.critic(critic_batch(run, query, g))
            loss = maml.inner_loss(adapted[j], x, torch.as_tensor(_flat(query["act"], g)), adv, cfg.entropy_coef,
                                   cfg.normalize_advantages) / len(groups)
            for acc, gp in zip(grads, torch.autograd.grad(loss, list(adapted[j].parameters()))):
                acc += gp
        both = {k: np.concatenate([support[k], query[k]]) for k in ("obs", "act", "state") if k in support}
        returns = np.concatenate([ret_s, ret_q])
        flat_groups = [torch.cat([g + k * cfg.n_envs for k in range(cfg.n_step)]) for g in groups]
        x = critic_batch(run, both)
        ret = torch.as_tensor(returns.reshape(-1), dtype=torch.float32)
        critic_loss = sum(0.5 * F.mse_loss(run.critic(x[fg]), ret[fg]) for fg in flat_groups) / len(groups)
        descend(run.opt_c, run.critic, critic_loss, cfg.max_grad_norm)
        if run.steps > cfg.critic_warmup_steps:
            run.opt_a.zero_grad()
            for p, gp in zip(run.actor.parameters(), grads):
                p.grad = gp
            kl_w = kl_weight(cfg, run.steps)
            kick, teach = run.teacher is not None and kl_w > 0, cfg.teacher_coef > 0
            if kick or teach:  # both terms on theta, from one forward pass over the support states
                xs = preprocess(support["obs"].reshape(-1, *support["obs"].shape[2:]))
                logp = torch.log_softmax(run.actor(xs), 1)
                extra = kl_w * kickstart_kl(run.teacher, xs, logp) if kick else torch.zeros(())
                if teach:
                    lab, fol = (torch.as_tensor(support[k].reshape(-1)) for k in ("label", "following"))
                    extra = extra + cfg.teacher_coef * teacher_term(cfg, logp, lab, fol)
                if extra.requires_grad:
                    extra.backward()
            descend(run.opt_a, run.actor, None, cfg.max_grad_norm)
    run.updates += 1
    return obs
