"""N driving envs stepped in lockstep, in worker processes (the synchronous trainer's environment).

``VecEnv(specs, workers)`` owns ``len(specs)`` envs (``EnvSpec``: weather mode and sizes); env ``i`` lives in
worker ``i * workers // n`` (contiguous blocks), so each of the ``workers`` processes steps its block one env after
the other while the others do the same. ``workers=0`` keeps every env in this process (same numbers: an env's
trajectory depends only on its seed and its actions, never on where it runs; tested).

The caller decides every episode seed (``reset``), so a run is reproducible whatever the process timing, and an
env's state can be rebuilt by replaying its episode's actions from its seed (``replay``): that is how a training
checkpoint resumes without pickling an env.
"""

from __future__ import annotations

import multiprocessing as mp
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from colalib.pipeline.config import DEFAULT_WORLD

if TYPE_CHECKING:
    from colalib.sim.drivers import LaneFollower


@dataclass(frozen=True)
class EnvSpec:
    mode: str
    horizon: int
    delta_t: float = 1.0
    n_npc: int = 6
    teacher: LaneFollower | None = None
    """The privileged scripted teacher the env's worker also holds (a fresh copy per env), whose label of the current
    state ``VecEnv.labels`` returns (``colalib.learn.dagger.default_teacher``). Its dithered throttle's draw in each
    state is seeded by (episode seed, step), so a label does not depend on which labels were asked for before it (a
    replayed env gives the same ones)."""
    world: str = DEFAULT_WORLD
    """The world's setting (``colalib.pipeline.config.WORLDS``)."""


def _make(spec: EnvSpec):
    from colalib.sim.env import DynamicWeatherDriving

    return DynamicWeatherDriving(mode=spec.mode, horizon=spec.horizon, delta_t=spec.delta_t, n_npc=spec.n_npc,
                                world=spec.world)


def _slim(info: dict) -> dict:
    """What the trainers read of a step's info (the frames and arrays stay in the worker)."""
    keys = ("f_smr", "f_cp", "f_dts", "out_of_lane", "collided", "speed", "t", "label")
    return {k: info[k] for k in keys if k in info}


class _Block:
    """The envs of one worker, and the three operations on them."""

    def __init__(self, specs: list[EnvSpec]):
        self.envs = [_make(s) for s in specs]
        self.teachers = [None if s.teacher is None else replace(s.teacher) for s in specs]
        self.seeds = [0] * len(specs)

    def labels(self, _=None) -> list[tuple[int, bool]]:
        """The teacher's action in each env's current state and whether the car ahead limits its speed."""
        if any(t is None for t in self.teachers):
            raise ValueError("VecEnv.labels needs every EnvSpec to have a teacher")
        out = []
        for t, env, seed in zip(self.teachers, self.envs, self.seeds):
            t.seed_dither((seed, env.t))
            out.append(t.label(env))
        return out

    def states(self, _=None) -> list[np.ndarray]:
        """Each env's privileged simulator state (``colalib.sim.drivers.privileged_state``)."""
        from colalib.sim.drivers import privileged_state

        return [privileged_state(env) for env in self.envs]

    def reset(self, items: list[tuple[int, int]]) -> list[np.ndarray]:
        for i, seed in items:
            self.seeds[i] = int(seed)
        return [self.envs[i].reset(seed=int(seed))[0] for i, seed in items]

    def step(self, actions: list[int]):
        out = []
        for env, a in zip(self.envs, actions):
            obs, r, done, _, info = env.step(int(a))
            out.append((obs, float(r), bool(done), _slim(info)))
        return out

    def replay(self, items: list[tuple[int, int, list[int]]]) -> list[np.ndarray]:
        obs_out = []
        for i, seed, actions in items:
            self.seeds[i] = int(seed)
            obs, _ = self.envs[i].reset(seed=int(seed))
            for a in actions:
                obs, *_ = self.envs[i].step(int(a))
            obs_out.append(obs)
        return obs_out

    def close(self):
        for env in self.envs:
            env.close()


def _worker(conn, specs):
    import torch

    torch.set_num_threads(1)
    block = _Block(specs)
    try:
        while True:
            cmd, arg = conn.recv()
            if cmd == "close":
                break
            conn.send(getattr(block, cmd)(arg))
    except (EOFError, KeyboardInterrupt):
        pass
    finally:
        block.close()
        conn.close()


class VecEnv:
    """``len(specs)`` envs in ``workers`` processes (0: in this process)."""

    def __init__(self, specs: list[EnvSpec], workers: int = 2):
        if len(specs) < 1:
            raise ValueError("VecEnv needs at least one EnvSpec")
        if int(workers) < 0:
            raise ValueError(f"workers must be >= 0, got {workers!r}")
        self.specs, self.n = list(specs), len(specs)
        n_blocks = max(1, min(int(workers), self.n))
        self.owner = [i * n_blocks // self.n for i in range(self.n)]
        self.local = [[i for i in range(self.n) if self.owner[i] == b] for b in range(n_blocks)]
        self.inline = int(workers) == 0
        if self.inline:
            self.blocks = [_Block(self.specs)]
            self.owner, self.local = [0] * self.n, [list(range(self.n))]
            self.conns, self.procs = [], []
        else:
            ctx = mp.get_context("spawn")
            self.conns, self.procs = [], []
            for idx in self.local:
                parent, child = ctx.Pipe()
                proc = ctx.Process(target=_worker, args=(child, [self.specs[i] for i in idx]), daemon=True)
                proc.start()
                child.close()
                self.conns.append(parent)
                self.procs.append(proc)

    def _call(self, cmd: str, per_block: list) -> list:
        if self.inline:
            return [getattr(self.blocks[0], cmd)(per_block[0])]
        try:
            for conn, arg in zip(self.conns, per_block):
                conn.send((cmd, arg))
            return [conn.recv() for conn in self.conns]
        except (EOFError, ConnectionError) as exc:
            codes = [p.exitcode for p in self.procs]
            raise RuntimeError(f"an env worker process died during {cmd!r} (exit codes {codes}); its error is "
                               "printed above") from exc

    def _split(self, items: dict[int, object]) -> list[list]:
        """Per block: ``(local index, value)`` for the envs named in ``items``."""
        out = [[] for _ in self.local]
        for i in sorted(items):
            b = self.owner[i]
            out[b].append((self.local[b].index(i), items[i]))
        return out

    def reset(self, seeds: dict[int, int]) -> dict[int, np.ndarray]:
        """Reset env i with seed ``seeds[i]`` for each i given; returns i -> first observation."""
        parts = self._split(seeds)
        replies = self._call("reset", [[(j, s) for j, s in p] for p in parts])
        return self._join(parts, replies)

    def replay(self, episodes: dict[int, tuple[int, list[int]]]) -> dict[int, np.ndarray]:
        """Rebuild env i's state: reset with its seed and replay its actions; returns i -> current observation."""
        parts = self._split(episodes)
        replies = self._call("replay", [[(j, s, list(a)) for j, (s, a) in p] for p in parts])
        return self._join(parts, replies)

    def _join(self, parts, replies) -> dict[int, np.ndarray]:
        out = {}
        for b, (p, r) in enumerate(zip(parts, replies)):
            for (j, _), obs in zip(p, r):
                out[self.local[b][j]] = obs
        return out

    def _gather(self, cmd: str, per_block: list) -> list:
        """``cmd`` on every block; the replies in env order (one per env, blocks' replies in their local order)."""
        flat = [None] * self.n
        for idx, rep in zip(self.local, self._call(cmd, per_block)):
            for i, r in zip(idx, rep):
                flat[i] = r
        return flat

    def labels(self) -> tuple[np.ndarray, np.ndarray]:
        """The privileged teacher's label of every env's current state: actions (N,) int and following (N,) bool."""
        flat = self._gather("labels", [None] * len(self.local))
        return np.array([f[0] for f in flat], np.int64), np.array([f[1] for f in flat], bool)

    def states(self) -> np.ndarray:
        """Every env's privileged simulator state in its current state: (N, len(PRIVILEGED_FEATURES)) float32, the
        asymmetric critic's input (``colalib.sim.drivers.privileged_state``)."""
        return np.stack(self._gather("states", [None] * len(self.local)))

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
        """Step every env with its action. Returns obs (N, 6, 84, 84) uint8, rewards (N,), dones (N,), infos."""
        actions = [int(a) for a in actions]
        if len(actions) != self.n:
            raise ValueError(f"need {self.n} actions, got {len(actions)}")
        flat = self._gather("step", [[actions[i] for i in idx] for idx in self.local])
        return (np.stack([f[0] for f in flat]), np.array([f[1] for f in flat]), np.array([f[2] for f in flat]),
                [f[3] for f in flat])

    def close(self) -> None:
        if self.inline:
            self.blocks[0].close()
            return
        for conn in self.conns:
            try:
                conn.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for proc in self.procs:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.terminate()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
