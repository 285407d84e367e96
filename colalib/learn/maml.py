"""First-order MAML over {z_c, z_r} (a baseline of the paper; Finn et al. 2017, first-order variant).

For each mode of the batch the worker adapts its copy of theta by one plain SGD step on one n-step segment
(theta' = theta - alpha * grad of the segment's actor loss, ``A3CConfig.maml_alpha``), then takes the actor
gradient at theta' on the next segment; the global update is the mean over modes of those gradients (the critic
gets the mean of both segments' gradients). Online (``colalib.adapt.baselines.MAMLAgent``) theta_MAML is adapted
from the agent's own past K steps.
"""

from __future__ import annotations

import torch

from colalib.learn import meta


def first_order_gradients(worker, s, finished: list) -> tuple[list, list]:
    """First-order MAML on one mode: adapt on one segment, take the gradient at theta' on the next."""
    g1_actor, g1_critic = worker.segment_gradients(s, finished)
    with torch.no_grad():
        for p, g in zip(worker.actor.parameters(), g1_actor):
            p -= worker.cfg.maml_alpha * g
    g2_actor, g2_critic = worker.segment_gradients(s, finished)
    worker.actor.load_state_dict(worker.g_actor.state_dict())  # next mode adapts from theta again
    return g2_actor, meta.mean_gradients([g1_critic, g2_critic])
