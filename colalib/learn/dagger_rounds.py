"""A DAgger run's finished rounds on disk, so that a killed run goes on from its last fit, on this machine or another.

A checkpoint folder holds, per finished round r, its own data (``round_<r>.npz``: ~0.9 GB of frames at default) and
the student after its fit (``student_<r>.pt``, ~7 MB), and ``state.pt`` (the last round, the record as JSON, torch's
generator). The frames are what git cannot carry (``tools/cold_figures.py --park`` commits the rest), so a round whose
data is missing is recorded again: round r's episodes are a function of the student after round r - 1 and the
round's seeds (``dagger.record_round``), minutes against the hour its fits took. On the machine that recorded them the
episodes come back bit for bit (tested); on another machine's floats they may differ, and ``load`` says which rounds
it recorded again and whether their episodes matched the record (``record["rerecorded"]``).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from colalib.learn.framepairs import FramePairs
from colalib.learn.nets import Actor

ARRAYS = ("label", "following", "val")
"""A round's per-state arrays beside its observations (``obs``, stored as a ``FramePairs``' two arrays)."""


def save_data(ckpt: Path, r: int, new: dict) -> None:
    """Round ``r``'s own data as ``round_<r>.npz``."""
    from colalib.pipeline import results

    ckpt.mkdir(parents=True, exist_ok=True)
    with results.atomic_path(ckpt / f"round_{r}.npz") as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, frames=new["obs"].frames, pairs=new["obs"].pairs, **{k: new[k] for k in ARRAYS})


def load_data(ckpt: Path, r: int) -> dict | None:
    """Round ``r``'s data saved by ``save_data`` (None when it is not on disk)."""
    path = ckpt / f"round_{r}.npz"
    if not path.exists():
        return None
    with np.load(path) as f:
        return {"obs": FramePairs(f["frames"], f["pairs"]), **{k: f[k] for k in ARRAYS}}


def save(ckpt: Path, r: int, new: dict, student: Actor, record: dict) -> None:
    """Round ``r``'s data, the student after its fit, then ``state.pt`` (written last: it names the last round whose
    student and data are on disk)."""
    from colalib.pipeline import results

    save_data(ckpt, r, new)
    with results.atomic_path(ckpt / f"student_{r}.pt") as tmp:
        torch.save(student.state_dict(), tmp)
    with results.atomic_path(ckpt / "state.pt") as tmp:
        torch.save({"round": r, "record": json.dumps(record, default=results._jsonable),
                    "torch_rng": torch.get_rng_state()}, tmp)


def _student(ckpt: Path, r: int) -> Actor:
    student = Actor()
    student.load_state_dict(torch.load(ckpt / f"student_{r}.pt", weights_only=True))
    return student.eval()


def _episodes(episodes: list[dict]) -> list[dict]:
    """Episodes as JSON data (as the record holds them)."""
    from colalib.pipeline import results

    return json.loads(json.dumps(episodes, default=results._jsonable))


def load(ckpt: Path, record_round: Callable[[int, Actor | None], dict]
         ) -> tuple[int, Actor, dict, list[dict], torch.Tensor] | None:
    """The last finished round, its student, the record, the data of each round 0 to it and torch's generator state
    at the save (None: no round saved). A round whose data is missing is recorded again by ``record_round(r,
    student after round r - 1, or None for round 0)`` and saved; ``record["rerecorded"]`` lists each such round and
    whether its episodes equal those the record holds."""
    if not (ckpt / "state.pt").exists():
        return None
    state = torch.load(ckpt / "state.pt", weights_only=True)
    record, parts = json.loads(state["record"]), []
    for r in range(state["round"] + 1):
        data = load_data(ckpt, r)
        if data is None:
            data = record_round(r, None if r == 0 else _student(ckpt, r - 1))
            same = _episodes(data.pop("episodes")) == record["rounds"][r]["episodes"]
            record.setdefault("rerecorded", []).append({"round": r, "same_episodes": same})
            save_data(ckpt, r, data)
        parts.append(data)
    return state["round"], _student(ckpt, state["round"]), record, parts, state["torch_rng"]
