"""First-order MAML over {z_c, z_r} (a baseline of the paper; Finn et al. 2017, first-order variant).

The inner step ``adapt`` is one plain SGD step of the policy-gradient loss on a batch of the policy's own steps,

    theta' = theta - alpha * grad_theta [ -mean_t( log pi(a_t|s_t; theta) A_t ) - c_H mean_t H(pi(.|s_t; theta)) ],

with the advantages A_t from the critic (normalised within the batch). It is the one inner step of both uses:
meta-training (``colalib.learn.a2c`` mode ``maml``: per mode, adapt on the first half of each rollout, act with
theta' in the second half and apply the gradient at theta' to theta, the first-order approximation) and the
online baseline (``colalib.adapt.baselines.MAMLAgent``, which adapts theta_MAML on its own recent steps).

``first_order_gradients`` is the asynchronous A3C trainer's variant (``colalib.learn.a3c``, mode ``maml``): the
worker adapts its copy on one n-step segment and takes the actor gradient at theta' on the next.
"""

from __future__ import annotations

import copy

import torch

from colalib.learn import meta
from colalib.learn.nets import Actor


def inner_loss(actor: Actor, x: torch.Tensor, actions: torch.Tensor, advantages: torch.Tensor, entropy_coef: float,
               normalize: bool = True) -> torch.Tensor:
    """The policy-gradient loss of the inner step (module docstring) on x (B, 6, 84, 84) float, actions and
    advantages (B,)."""
    logp_all = torch.log_softmax(actor(x), 1)
    logp = logp_all.gather(1, actions[:, None])[:, 0]
    entropy = -(logp_all.exp() * logp_all).sum(1)
    a = advantages
    if normalize and len(a) > 1:
        a = (a - a.mean()) / (a.std() + 1e-8)
    return -(logp * a).mean() - entropy_coef * entropy.mean()


def adapt(actor: Actor, x: torch.Tensor, actions: torch.Tensor, advantages: torch.Tensor, alpha: float,
          entropy_coef: float, normalize: bool = True) -> Actor:
    """theta' = theta - alpha * grad inner_loss(theta): a new actor (``actor`` is unchanged)."""
    adapted = copy.deepcopy(actor)
    grads = torch.autograd.grad(inner_loss(adapted, x, actions, advantages, entropy_coef, normalize),
                                list(adapted.parameters()))
    with torch.no_grad():
        for p, g in zip(adapted.parameters(), grads):
            p -= alpha * g
    return adapted


def first_order_gradients(worker, s, finished: list) -> tuple[list, list]:
    """First-order MAML on one mode (A3C): adapt on one segment, take the gradient at theta' on the next."""
    g1_actor, g1_critic = worker.segment_gradients(s, finished)
    with torch.no_grad():
        for p, g in zip(worker.actor.parameters(), g1_actor):
            p -= worker.cfg.maml_alpha * g
    g2_actor, g2_critic = worker.segment_gradients(s, finished)
    worker.actor.load_state_dict(worker.g_actor.state_dict())  # next mode adapts from theta again
    return g2_actor, meta.mean_gradients([g1_critic, g2_critic])
