"""Learning: the networks, the trained policies as agents, their trainers, the weather classifier and D_z.

nets (actor, critic, Q network) < agents (a policy as an agent) < actor_critic (the shared rollout/update core)
< a3c (the asynchronous trainer), meta (Algorithm 1), maml (first-order MAML); imitation (the warm start from
the scripted teacher), qlearning (Q_c, Q_r), classifier (the weather classifier), trajectories (the D_z store)
< models (stage 01's model registry and cache). Imports ``colalib.sim`` and below.
"""

from colalib.learn.agents import GreedyAgent, PolicyAgent
from colalib.learn.nets import Actor, Critic, QNetwork, preprocess

__all__ = ["Actor", "Critic", "GreedyAgent", "PolicyAgent", "QNetwork", "preprocess"]
