"""A trained policy as an agent (``colalib.sim.agent``): sampling, as the paper's stochastic A3C policies act,
or greedy (argmax), for reporting."""

from __future__ import annotations

import copy

import torch

from colalib.learn.nets import Actor, preprocess, sample_action
from colalib.sim.agent import BaseAgent


class PolicyAgent(BaseAgent):
    """a_t ~ pi(.|s_t; theta), drawn from a generator seeded with the episode seed (theta_base, theta_c, ...)."""

    def __init__(self, actor: Actor):
        self.actor = copy.deepcopy(actor).eval()

    def reset(self, seed: int, env=None) -> None:
        super().reset(seed, env)
        self.gen = torch.Generator().manual_seed(int(seed))

    def act(self, obs, info=None) -> int:
        return sample_action(self.actor, obs, self.gen)


class GreedyAgent(PolicyAgent):
    """a_t = argmax_a pi(a|s_t; theta)."""

    @torch.no_grad()
    def act(self, obs, info=None) -> int:
        return int(self.actor(preprocess(obs))[0].argmax())
