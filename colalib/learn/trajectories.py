"""D_z: trajectories of the meta policy under each training mode (Algorithm 1's return value).

COLA (Algorithm 2) draws, at online step t, the time-aligned K-step segments tau_hat_t^K = (s_t, a_t, ...,
s_{t+K}) of these trajectories. One episode is one compressed ``.npz`` file under ``<root>/<mode>/``:

- ``frames``  uint8 (T + 1, 3, 84, 84): the current camera frame of every observation (s_0 .. s_T);
  observation s_t is ``concat(frames[t - 1], frames[t])`` with ``frames[-1] := frames[0]`` (as the env does
  at reset), so storing frames halves the size of storing observations;
- ``actions`` int64 (T,), ``rewards`` float32 (T,), ``z`` float64 (T + 1, 3), ``t`` int64 (T + 1,);
- ``train_rewards`` float32 (T,): the rewards under the policy's training objective (``colalib.learn.objective``),
  what the critic of theta_meta estimates and COLA's critic advantages use (absent in a store written without).

T < H when the episode ended early (a collision). ``index.json`` lists each file's mode and length, so the
loader knows every episode's extent without opening it, and opens an episode only when a segment of it is
asked for (a small LRU cache keeps the last few), never the whole store.
"""

from __future__ import annotations

import json
from collections import OrderedDict
from pathlib import Path

import numpy as np

from colalib.pipeline import results


def write_episode(root: Path, mode: str, index: int, frames, actions, rewards, z, train_rewards=None) -> Path:
    """Write one episode atomically. frames (T+1, 3, 84, 84) uint8, actions (T,), rewards (T,), z (T+1, 3),
    optional train_rewards (T,)."""
    frames = np.asarray(frames, dtype=np.uint8)
    T = len(actions)
    if (frames.shape != (T + 1, 3, 84, 84) or np.shape(z) != (T + 1, 3) or len(rewards) != T
            or (train_rewards is not None and len(train_rewards) != T)):
        raise ValueError(f"inconsistent episode: frames {frames.shape}, actions {T}, rewards {len(rewards)}, "
                         f"z {np.shape(z)}, train_rewards {None if train_rewards is None else len(train_rewards)}")
    extra = {} if train_rewards is None else {"train_rewards": np.asarray(train_rewards, np.float32)}
    path = Path(root) / mode / f"episode_{index:04d}.npz"
    with results.atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, frames=frames, actions=np.asarray(actions, np.int64),
                                rewards=np.asarray(rewards, np.float32), z=np.asarray(z, np.float64),
                                t=np.arange(T + 1), **extra)
    return path


def write_index(root: Path) -> Path:
    """(Re)build ``index.json`` from the episode files present."""
    root = Path(root)
    entries = []
    for path in sorted(root.glob("*/episode_*.npz")):
        with np.load(path) as f:
            length = int(len(f["actions"]))
        entries.append({"mode": path.parent.name, "file": str(path.relative_to(root)), "length": length})
    return results.write_json(root / "index.json", {"episodes": entries})


class DzStore:
    """Read access to a D_z folder: ``segment(mode, episode, t, K)`` and ``segments_at(mode, t, K)``."""

    def __init__(self, root: Path, cache_episodes: int = 4):
        self.root = Path(root)
        index = self.root / "index.json"
        if not index.exists():
            raise FileNotFoundError(f"no D_z at {self.root}; run `make figures` (stage 01_meta_training) first")
        self.episodes = json.loads(index.read_text())["episodes"]
        self.by_mode: dict[str, list[dict]] = {}
        for e in self.episodes:
            self.by_mode.setdefault(e["mode"], []).append(e)
        self._cache: OrderedDict = OrderedDict()
        self._cache_size = cache_episodes

    def __getstate__(self) -> dict:
        # A copy sent to a worker process re-reads episodes from the files: the cache (hundreds of MB of raw
        # frames on the all-parameter path) is not pickled.
        return {**self.__dict__, "_cache": OrderedDict()}

    @property
    def modes(self) -> list[str]:
        return sorted(self.by_mode)

    def lengths(self, mode: str) -> list[int]:
        return [e["length"] for e in self.by_mode[mode]]

    def _load(self, mode: str, episode: int) -> dict:
        key = (mode, episode)
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        with np.load(self.root / self.by_mode[mode][episode]["file"]) as f:
            ep = {k: f[k] for k in f.files}
        self._cache[key] = ep
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return ep

    def segment(self, mode: str, episode: int, t: int, K: int) -> dict | None:
        """tau_hat_t^K of one episode: obs (k, 6, 84, 84) uint8 for s_t..s_{t+k-1}, actions, rewards (k,),
        next_obs (6, 84, 84) = s_{t+k}, t (k,), and ``ended`` (the episode ended within the segment); also
        train_rewards (k,) when the store has them.

        k = min(K, T - t): a segment is cut where its episode ended. Returns None when t >= T (the episode
        was over by step t); callers skip it; there is no resampling.
        """
        if K < 1:
            raise ValueError(f"K must be >= 1, got {K}")
        T = self.by_mode[mode][episode]["length"]
        if t < 0:
            raise ValueError(f"t must be >= 0, got {t}")
        if t >= T:
            return None
        ep = self._load(mode, episode)
        k = min(K, T - t)
        idx = np.arange(t, t + k + 1)
        frames = ep["frames"]
        obs_all = np.concatenate([frames[np.maximum(idx - 1, 0)], frames[idx]], axis=1)
        out = {"obs": obs_all[:-1], "next_obs": obs_all[-1], "actions": ep["actions"][t:t + k],
               "rewards": ep["rewards"][t:t + k], "t": ep["t"][t:t + k], "ended": t + k >= T}
        if "train_rewards" in ep:
            out["train_rewards"] = ep["train_rewards"][t:t + k]
        return out

    def segments_at(self, mode: str, t: int, K: int) -> list[dict]:
        """The time-aligned segments of every stored episode of ``mode`` that was still running at t."""
        out = []
        for i in range(len(self.by_mode[mode])):
            seg = self.segment(mode, i, t, K)
            if seg is not None:
                out.append(seg)
        return out
