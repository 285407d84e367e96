"""D_z is recorded again from the shipped theta_meta when it is not there, with the same data as stage 01's."""

import dataclasses

import numpy as np
import pytest
import torch

from colalib.learn import dz, models
from colalib.learn.nets import Actor, Critic
from colalib.pipeline import results
from colalib.pipeline.config import get_preset

TINY = dataclasses.replace(get_preset("smoke"), name="unit-dz", horizon=12, dz_episodes=2)


@pytest.fixture
def tmp_results(tmp_path, monkeypatch):
    monkeypatch.setattr(results, "ROOT", tmp_path)
    return tmp_path


def _arrays(root):
    return {str(p.relative_to(root)): dict(np.load(p)) for p in sorted(root.glob("*/episode_*.npz"))}


def test_store_records_d_z_once_and_again_when_missing(tmp_results):
    torch.manual_seed(0)
    models.save(models.model_dir(TINY) / "theta_meta.pt", "meta-key", {"key": "meta-key"}, actor=Actor(),
                critic=Critic())
    first = dz.store(TINY)
    root = first.root
    assert len(first.episodes) == 2 * TINY.dz_episodes
    recorded = _arrays(root)
    marker = (root / "key.json").stat().st_mtime_ns
    dz.store(TINY)  # present and current: opened, not recorded again
    assert (root / "key.json").stat().st_mtime_ns == marker
    for f in root.rglob("*"):  # a fresh clone without D_z
        if f.is_file():
            f.unlink()
    again = _arrays(dz.store(TINY).root)
    assert again.keys() == recorded.keys()
    for name, arrays in recorded.items():
        assert arrays.keys() == again[name].keys()
        for k, v in arrays.items():
            np.testing.assert_array_equal(again[name][k], v, err_msg=f"{name}:{k}")


def test_store_without_theta_meta_names_the_stage(tmp_results):
    with pytest.raises(FileNotFoundError, match="make figures PRESET=unit-dz"):
        dz.store(TINY)
