"""Algorithm 1 (paper Appendix): meta training of theta over the batch of modes Z^k = {z_c, z_r}.

Each update the worker rolls an n-step segment in each mode's env with the current theta_k, computes each mode's
policy gradient (``colalib.learn.actor_critic``), and applies their average:

    theta_{k+1} = theta_k + alpha / |Z^k| sum_{z in Z^k} grad J_z(theta_k).
"""

from __future__ import annotations

import torch

from colalib.sim.weather import MODES

BATCH_MODES = ("meta", "maml")
"""Training modes whose update averages over the batch of modes ``MODES``."""


def modes_of(mode: str) -> tuple[str, ...]:
    """The envs one worker drives: every mode of Z for ``meta`` and ``maml``, else the one weather named."""
    return MODES if mode in BATCH_MODES else (mode,)


def mean_gradients(grads: list[list[torch.Tensor | None]]) -> list[torch.Tensor | None]:
    """Algorithm 1's average over the mode batch: per parameter, (1/|Z|) sum_z g_z."""
    if len(grads) == 1:  # one mode: the average is the gradient itself (no copy)
        return list(grads[0])
    out = []
    for per_param in zip(*grads):
        present = [g for g in per_param if g is not None]
        if not present:
            out.append(None)
            continue
        total = present[0] + present[1] if len(present) > 1 else present[0].clone()
        for g in present[2:]:
            total += g
        out.append(total.div_(len(per_param)))
    return out
