"""One seeding function, and derived seeds from ``numpy.random.SeedSequence.spawn``.

Same preset and seed, same numbers: every episode and worker seed is a child of the preset's root seed.
"""

from __future__ import annotations

import os
import random

import numpy as np


def seed_everything(seed: int, threads: int = 1) -> np.random.Generator:
    """Seed python, numpy and torch (if installed); pin torch to ``threads`` threads. Returns a Generator."""
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    random.seed(int(seed))
    np.random.seed(int(seed) % 2**32)
    os.environ.setdefault("OMP_NUM_THREADS", str(threads))
    try:
        import torch
    except ImportError:  # torch is optional for the env-only stages
        pass
    else:
        torch.manual_seed(int(seed))
        torch.set_num_threads(threads)
    return np.random.default_rng(int(seed))


def spawn_seeds(seed: int, n: int, *path: int) -> list[int]:
    """``n`` independent 31-bit seeds derived from ``seed`` (and an optional spawn-key ``path``).

    ``path`` names a sub-stream, e.g. ``spawn_seeds(root, 10, STAGE_ID)``, so stages never share seeds.
    """
    if n < 1:
        raise ValueError(f"need at least one seed, got n={n!r}")
    ss = np.random.SeedSequence(int(seed), spawn_key=tuple(int(p) for p in path))
    return [int(child.generate_state(1)[0] % 2**31) for child in ss.spawn(int(n))]


def keyed_seed(seed: int, *key: int) -> int:
    """One 31-bit seed derived from ``seed`` for the spawn-key ``key`` (e.g. (env, episode)): the SeedSequence child
    that ``spawn_seeds`` would reach by that path, for streams indexed on the fly rather than spawned up front."""
    return int(np.random.SeedSequence(int(seed), spawn_key=tuple(int(k) for k in key)).generate_state(1)[0] % 2**31)


COLA_SEED_STREAM = 8
"""Spawn-key of the dynamic-weather evaluation seeds shared by stages 03 to 06 (paired across stages)."""


def cola_seeds(preset, n: int | None = None) -> list[int]:
    """The paired evaluation seeds of stages 03-06: ``n`` (default ``preset.cola_episodes``) of them."""
    return spawn_seeds(preset.seed, preset.cola_episodes if n is None else n, COLA_SEED_STREAM)


COLA_VALIDATION_STREAM = 13
"""Spawn-key of the dynamic-weather validation seeds on which stage 03 chooses COLA's step rule (disjoint from
``COLA_SEED_STREAM``)."""


def cola_validation_seeds(preset, n: int | None = None) -> list[int]:
    """The validation seeds of COLA's step choice: ``n`` (default ``preset.cola_val_episodes``) of them."""
    return spawn_seeds(preset.seed, preset.cola_val_episodes if n is None else n, COLA_VALIDATION_STREAM)
