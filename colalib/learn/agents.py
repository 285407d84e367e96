"""A trained policy as an agent (``colalib.sim.agent``): sampling, as the paper's stochastic A3C policies act,
or greedy (argmax), for reporting."""

from __future__ import annotations

import copy

import numpy as np
import torch

from colalib.learn.nets import Actor, preprocess, sample_action
from colalib.sim.agent import BaseAgent


class PolicyAgent(BaseAgent):
    """a_t ~ pi(.|s_t; theta), drawn from a generator seeded with the episode seed (theta_base, theta_c, ...). A
    lockstep agent (``colalib.sim.agent.LockstepAgent``): ``act_batch`` draws each episode's action from its row of
    one batched forward."""

    def __init__(self, actor: Actor):
        self.actor = copy.deepcopy(actor).eval()

    def reset(self, seed: int, env=None) -> None:
        super().reset(seed, env)
        self.gen = torch.Generator().manual_seed(int(seed))

    def act(self, obs, info=None) -> int:
        return sample_action(self.actor, obs, self.gen)

    def episode(self, seed: int, env=None) -> dict:
        """One episode's state for ``act_batch``: its generator (seeded as ``reset`` seeds it) and trace."""
        return {"gen": torch.Generator().manual_seed(int(seed)), "trace": []}

    @torch.no_grad()
    def act_batch(self, states: list[dict], obs, infos=None) -> list[int]:
        probs = torch.softmax(self.actor(preprocess(np.stack(obs))), 1)
        return [int(torch.multinomial(p, 1, generator=s["gen"])) for p, s in zip(probs, states)]


class GreedyAgent(PolicyAgent):
    """a_t = argmax_a pi(a|s_t; theta)."""

    @torch.no_grad()
    def act(self, obs, info=None) -> int:
        return int(self.actor(preprocess(obs))[0].argmax())

    @torch.no_grad()
    def act_batch(self, states: list[dict], obs, infos=None) -> list[int]:
        return [int(a) for a in self.actor(preprocess(np.stack(obs))).argmax(1)]
