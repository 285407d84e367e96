"""Learning: the networks, the trained policies as agents, their trainers, the weather classifier and D_z.

nets (actor, critic, Q network) < agents (a policy as an agent) < objective (the training reward), vecenv (envs in
lockstep), maml (the first-order MAML inner step), meta (Algorithm 1's mean of gradients) < a2c (the synchronous
trainer: a weather or Algorithm 1; a2c_maml: MAML on it), actor_critic + a3c (the paper's asynchronous trainer, an
option); dagger (the warm start distilled from the scripted teacher), qlearning (Q_c, Q_r), classifier (the
weather classifier), trajectories (the D_z store) < models (stage 01's model registry and cache). Imports
``colalib.sim`` and below.
"""

from colalib.learn.agents import GreedyAgent, PolicyAgent
from colalib.learn.nets import Actor, Critic, QNetwork, preprocess

__all__ = ["Actor", "Critic", "GreedyAgent", "PolicyAgent", "QNetwork", "preprocess"]
