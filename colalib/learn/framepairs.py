"""Camera observations stored with each frame once (DAgger's data set, ``colalib.learn.dagger``)."""

from __future__ import annotations

import numpy as np


class FramePairs:
    """Observations stored with each camera frame once: ``frames`` (N, 3, 84, 84) uint8 and ``pairs`` (M, 2) the
    indices of each observation's previous and current frame. ``self[idx]`` gives the observations themselves,
    (len(idx), 6, 84, 84) uint8. Consecutive observations of an episode share a frame, so this holds about half the
    bytes of the stacked observations: the aggregate data of a default DAgger run (~207k states) is ~4.4 GB instead
    of ~8.8 GB, which lets two seed runs' stage 01 fit in memory at once."""

    def __init__(self, frames: np.ndarray, pairs: np.ndarray):
        self.frames, self.pairs = frames, np.asarray(pairs, dtype=np.int64).reshape(-1, 2)

    @classmethod
    def from_obs(cls, obs: list[np.ndarray]) -> FramePairs:
        """From an episode's observations (each (6, 84, 84)): a frame equal to the last one stored is not stored
        again."""
        frames, pairs = [], []
        for o in obs:
            ids = []
            for f in (o[:3], o[3:]):
                if not frames or not np.array_equal(frames[-1], f):
                    frames.append(f)
                ids.append(len(frames) - 1)
            pairs.append(ids)
        return cls(np.stack(frames) if frames else np.zeros((0, 3, 84, 84), np.uint8), np.array(pairs, np.int64))

    @classmethod
    def concatenate(cls, parts: list[FramePairs]) -> FramePairs:
        offsets = np.cumsum([0] + [len(p.frames) for p in parts[:-1]])
        return cls(np.concatenate([p.frames for p in parts]),
                   np.concatenate([p.pairs + off for p, off in zip(parts, offsets)]))

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, idx) -> np.ndarray:
        p = self.pairs[idx]
        return np.concatenate([self.frames[p[..., 0]], self.frames[p[..., 1]]], axis=-3)

    @property
    def nbytes(self) -> int:
        return int(self.frames.nbytes + self.pairs.nbytes)
