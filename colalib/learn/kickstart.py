"""The terms of the synchronous trainer's actor loss that keep RL near a teacher (``colalib.learn.a2c``, step 4).

- **Kickstarting** toward the warm start pi_0 (Schmitt et al. 2018): ``beta_k mean KL(pi_0(.|s) || pi(.|s))``, the
  weight ``kl_coef`` falling linearly to 0 over ``kl_anneal_steps`` (constant when 0);
- **the privileged teacher's cross-entropy** ``c_T mean CE(pi(.|s), a_teacher(s))`` over the visited states that
  ``teacher_states`` selects (``teacher_coef > 0``): the car-following states, only those of them in which the
  teacher brakes (a one-sided term: it teaches where to brake and leaves the speed elsewhere to RL), or all.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from colalib.learn.nets import Actor
from colalib.sim.actions import ACTIONS

TEACHER_STATES = ("following", "braking", "all")
"""Where the teacher's cross-entropy applies (``A2CConfig.teacher_states``, ``teacher_term``)."""
BRAKES = torch.as_tensor(ACTIONS[:, 0] < 0)
"""Which discrete actions brake (throttle below 0), by action index."""

if TYPE_CHECKING:
    from colalib.learn.a2c import A2CConfig


def kl_weight(cfg: A2CConfig, steps: int) -> float:
    """The kickstarting weight after ``steps`` env steps."""
    if cfg.kl_coef == 0 or cfg.kl_anneal_steps <= 0:
        return float(cfg.kl_coef)
    return float(cfg.kl_coef) * max(0.0, 1.0 - steps / cfg.kl_anneal_steps)


def teacher_term(cfg: A2CConfig, logp_all: torch.Tensor, labels: torch.Tensor | None,
                 following: torch.Tensor | None) -> torch.Tensor:
    """Mean cross-entropy of the policy's log-probabilities to the privileged teacher's labels over the states
    ``cfg.teacher_states`` selects (``TEACHER_STATES``; 0 when there are none, or the term is off)."""
    if cfg.teacher_coef == 0 or labels is None:
        return torch.zeros(())
    if cfg.teacher_states == "all":
        mask = torch.ones_like(following)
    elif cfg.teacher_states == "braking":
        mask = following & BRAKES[labels]
    else:
        mask = following
    if not bool(mask.any()):
        return torch.zeros(())
    return -logp_all[mask].gather(1, labels[mask][:, None]).mean()


def kickstart_kl(teacher: Actor, x: torch.Tensor, logp_all: torch.Tensor) -> torch.Tensor:
    """mean KL(pi_0(.|s) || pi(.|s)) over the batch x, from the policy's log-probabilities ``logp_all`` on x."""
    with torch.no_grad():
        logq = torch.log_softmax(teacher(x), 1)
    return (logq.exp() * (logq - logp_all)).sum(1).mean()
