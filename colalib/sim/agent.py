"""The agent protocol: what the episode runner (``colalib.sim.rollout``) needs of anything that drives the car.

Every driver of the paper's experiments implements it: the trained policies (``colalib.learn.agents``), COLA and
the four baselines (``colalib.adapt.baselines``), the privileged scripted drivers (``colalib.sim.drivers``) and
the sanity baselines below. One episode is

    agent.warm_up()                  # once per worker process, before its first episode (outside any timer)
    agent.reset(seed, env)           # after env.reset(seed): the agent's own randomness comes from ``seed``
    repeat: a = agent.act(obs, info) # the action at s_t (info is the env's info of s_t)
            obs, r, ... = env.step(a)
            agent.observe(r)         # the reward of that action
            agent.diagnostics(t)     # what the agent reports of step t (belief b_t, step size), {} if nothing

``BaseAgent`` gives the no-op defaults, so an agent overrides only what it uses. Agents are pickled into the
evaluation workers, so they hold plain data and torch modules, never an open env.

A *lockstep* agent (``LockstepAgent``) also runs a batch of episodes at once, one network forward for all of them
per step (``colalib.sim.rollout.run_lockstep``, which ``evaluate`` uses for such an agent): ``episode(seed)`` is one
episode's own state (what ``reset`` keeps on the agent: its generator, belief, adapted parameters, and a ``trace``
list for its diagnostics), and ``act_batch(states, obs, infos)`` the actions of the live episodes, each drawn as
``act`` would draw it in that episode. A batched forward sums in another order than a one-image one, so an action
can differ only where a draw falls within ~1e-7 of a boundary of the cumulative probabilities (tested: the same
episodes).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Agent(Protocol):
    """Structural type of an agent (SB3's ``PolicyPredictor`` is the model): any object with these methods."""

    def warm_up(self) -> None: ...

    def reset(self, seed: int, env) -> None: ...

    def act(self, obs: np.ndarray, info: dict) -> int: ...

    def observe(self, reward: float) -> None: ...

    def diagnostics(self, t: int) -> dict: ...


@runtime_checkable
class LockstepAgent(Protocol):
    """An agent that also acts for a batch of episodes at once (module docstring)."""

    def episode(self, seed: int, env) -> dict: ...

    def act_batch(self, states: list[dict], obs: list[np.ndarray], infos: list[dict]) -> list[int]: ...


def can_lockstep(agent) -> bool:
    """Whether ``agent`` runs batches of episodes: a ``LockstepAgent`` whose ``LOCKSTEP`` is not False (a subclass
    whose episodes need what ``act_batch`` does not do, like MAML's per-step adaptation, opts out with it)."""
    return isinstance(agent, LockstepAgent) and bool(getattr(agent, "LOCKSTEP", True))


class BaseAgent:
    """Defaults of the protocol. ``trace`` holds one dict per diagnostic record; ``diagnostics(t)`` reports the
    newest one when the agent recorded exactly one per step so far (an agent that records only at some steps,
    like the oracle at its replanning steps, reports its first record only), else nothing."""

    def warm_up(self) -> None:
        pass

    def reset(self, seed: int, env=None) -> None:
        self.trace: list[dict] = []

    def act(self, obs: np.ndarray, info: dict | None = None) -> int:
        raise NotImplementedError(f"{type(self).__name__} must implement act(obs, info)")

    def observe(self, reward: float) -> None:
        pass

    def diagnostics(self, t: int) -> dict:
        return self.trace[-1] if len(self.trace) == t + 1 else {}


class RandomAgent(BaseAgent):
    """Uniform over the 18 actions, drawn from a generator seeded with the episode seed."""

    def __init__(self, n_actions: int):
        self.n_actions = int(n_actions)

    def reset(self, seed: int, env=None) -> None:
        super().reset(seed, env)
        self.rng = np.random.default_rng(seed)

    def act(self, obs, info=None) -> int:
        return int(self.rng.integers(self.n_actions))


class ConstantAgent(BaseAgent):
    """Repeats one action (e.g. Forward)."""

    def __init__(self, action: int):
        self.action = int(action)

    def act(self, obs, info=None) -> int:
        return self.action
