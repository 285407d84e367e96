"""Actor, critic and Q network (paper Appendix "Training Details", REFERENCE section 2).

Input: the observation ``uint8 (B, 6, 84, 84)`` (previous and current RGB frames, channel-first), scaled to
[-1, 1]. Trunk: Conv(6->32, k8, s4) ReLU, Conv(32->64, k3, s2) ReLU, Conv(64->64, k3, s1) ReLU, flatten
(3136), Linear(3136->512) ReLU. Heads: 18 action logits (actor, a Categorical policy), one value (critic),
18 action values (Q network, the critic's structure with 18 outputs, for Q-mix). Actor and critic are
separate networks, as in the authors' code. The actor has 1,683,122 parameters.
"""

from __future__ import annotations

import torch
from torch import nn

from colalib.sim.actions import N_ACTIONS

OBS_SHAPE = (6, 84, 84)


def preprocess(obs) -> torch.Tensor:
    """uint8 (B, 6, 84, 84) (numpy or tensor) -> float32 in [-1, 1], in channels-last memory order (the same
    values and shape; the convolutions run faster on it on CPU: a gradient step of actor, critic and kickstart
    teacher on 256 samples took 188 ms instead of 309 ms on this machine, batch-1 and batch-16 forwards the same)."""
    x = torch.as_tensor(obs)
    if x.ndim == 3:
        x = x[None]
    if x.shape[1:] != OBS_SHAPE:
        raise ValueError(f"observations must be (B, 6, 84, 84), got {tuple(x.shape)}")
    return (x.float() / 127.5 - 1.0).contiguous(memory_format=torch.channels_last)


class Trunk(nn.Sequential):
    """(B, 6, 84, 84) float -> (B, 512)."""

    def __init__(self):
        super().__init__(
            nn.Conv2d(6, 32, 8, stride=4), nn.ReLU(),
            nn.Conv2d(32, 64, 3, stride=2), nn.ReLU(),
            nn.Conv2d(64, 64, 3, stride=1), nn.ReLU(),
            nn.Flatten(), nn.Linear(3136, 512), nn.ReLU(),
        )


class _Net(nn.Module):
    def __init__(self, outputs: int):
        super().__init__()
        self.trunk = Trunk()
        self.head = nn.Linear(512, outputs)

    def forward(self, obs) -> torch.Tensor:
        """obs uint8 (B, 6, 84, 84) or preprocessed float -> (B, outputs)."""
        x = obs if torch.is_tensor(obs) and obs.is_floating_point() else preprocess(obs)
        return self.head(self.trunk(x))


class Actor(_Net):
    """pi(a | s; theta): 18 logits."""

    def __init__(self):
        super().__init__(N_ACTIONS)

    def dist(self, obs) -> torch.distributions.Categorical:
        return torch.distributions.Categorical(logits=self(obs))


class Critic(_Net):
    """V(s): one value (squeezed to (B,))."""

    def __init__(self):
        super().__init__(1)

    def forward(self, obs) -> torch.Tensor:
        return super().forward(obs).squeeze(-1)


class StateCritic(nn.Module):
    """V(s) from the simulator's privileged state instead of the camera (``colalib.sim.drivers.privileged_state``):
    an MLP ``n_features -> hidden -> hidden -> 1`` with ReLUs. The asymmetric critic of ``colalib.learn.a2c``
    (``critic_input = "privileged"``): it exists only at training time, since no policy reads the state."""

    def __init__(self, n_features: int | None = None, hidden: int = 256):
        super().__init__()
        if n_features is None:
            from colalib.sim.drivers import PRIVILEGED_FEATURES

            n_features = len(PRIVILEGED_FEATURES)
        self.net = nn.Sequential(nn.Linear(n_features, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                                 nn.Linear(hidden, 1))

    def forward(self, state) -> torch.Tensor:
        """state (B, n_features) float -> (B,)."""
        return self.net(torch.as_tensor(state, dtype=torch.float32)).squeeze(-1)


class QNetwork(_Net):
    """Q_z(s, a): 18 action values."""

    def __init__(self):
        super().__init__(N_ACTIONS)


def n_params(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


@torch.no_grad()
def sample_action(actor: Actor, obs, generator: torch.Generator) -> int:
    """a ~ pi(.|s; theta) for one observation (6, 84, 84), drawn with ``generator``."""
    probs = torch.softmax(actor(preprocess(obs))[0], 0)
    return int(torch.multinomial(probs, 1, generator=generator))


@torch.no_grad()
def sample_actions(actor: Actor, obs, generator: torch.Generator) -> list[int]:
    """a_i ~ pi(.|s_i; theta) for a batch of observations (B, 6, 84, 84), one forward pass, drawn with
    ``generator`` in row order."""
    probs = torch.softmax(actor(preprocess(obs)), 1)
    return [int(a) for a in torch.multinomial(probs, 1, generator=generator)[:, 0]]


class learn_threads:
    """``n`` torch threads inside the block (the synchronous trainer's gradient step, DAgger's fits: their env
    workers wait meanwhile)."""

    def __init__(self, n: int):
        self.n = int(n)

    def __enter__(self):
        self.before = torch.get_num_threads()
        torch.set_num_threads(self.n)

    def __exit__(self, *exc):
        torch.set_num_threads(self.before)
