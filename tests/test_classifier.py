"""Weather classifier: shapes, eval-mode inference, dataset splits, learning, resume."""

import dataclasses

import numpy as np
import pytest
import torch

from colalib.learn import classifier
from colalib.pipeline.config import get_preset
from colalib.sim import weather

TINY = dataclasses.replace(get_preset("smoke"), cls_episodes_stationary=5, cls_episodes_dynamic=3, cls_steps=60,
                           cls_frame_every=2)


@pytest.fixture(scope="module")
def tiny_data():
    return classifier.build_dataset(TINY, n_jobs=1)


def test_output_shapes_and_probabilities():
    torch.manual_seed(0)
    model = classifier.WeatherClassifier()
    x = torch.randint(0, 256, (5, 3, 84, 84), dtype=torch.uint8)
    assert model(x).shape == (5, 2)
    p = model.predict_proba(x.numpy())
    assert p.shape == (5, 2)
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    assert model.predict_proba(x[0].numpy()).shape == (2,)


def test_inference_uses_batchnorm_running_stats():
    torch.manual_seed(0)
    model = classifier.WeatherClassifier()
    model.train()
    x = torch.randint(0, 256, (6, 3, 84, 84), dtype=torch.uint8).numpy()
    alone = model.predict_proba(x[:1])
    in_batch = model.predict_proba(x)[:1]
    np.testing.assert_allclose(alone, in_batch, atol=1e-6)  # train-mode BN would mix the batch
    assert model.training  # predict_proba restores the mode


def test_splits_are_disjoint_by_episode_seed(tiny_data):
    plan = classifier.episode_plan(get_preset("default"))
    by_split = {s: {(e["mode"], e["seed"]) for e in plan if e["split"] == s} for s in classifier.SPLITS}
    assert not (by_split["train"] & by_split["val"]) and not (by_split["train"] & by_split["test"])
    assert not (by_split["val"] & by_split["test"])
    seeds = {s: set(tiny_data["seed"][tiny_data["split"] == s]) for s in classifier.SPLITS}
    assert all(seeds[s] for s in classifier.SPLITS)
    assert not (seeds["train"] & seeds["test"]) and not (seeds["train"] & seeds["val"])


def test_dataset_labels_follow_the_rule(tiny_data):
    np.testing.assert_array_equal(tiny_data["label"], weather.label(tiny_data["z"]))
    assert tiny_data["frames"].dtype == np.uint8 and tiny_data["frames"].shape[1:] == (3, 84, 84)
    cloudy = tiny_data["mode"] == "cloudy"
    assert (tiny_data["label"][cloudy] == 0).all() and (tiny_data["label"][tiny_data["mode"] == "rainy"] == 1).all()


def test_learns_cloudy_vs_rainy(tiny_data):
    stationary = np.isin(tiny_data["mode"], ["cloudy", "rainy"])
    data = {k: v[stationary] for k, v in tiny_data.items()}
    model, curve = classifier.train(data, classifier.TrainConfig(epochs=6, batch_size=16, seed=0), progress=False)
    assert curve[-1]["train_loss"] < curve[0]["train_loss"]
    te = data["split"] == "test"
    assert classifier.evaluate(model, data["frames"][te], data["label"][te])["accuracy"] >= 0.9


def test_resume_gives_the_same_weights(tiny_data, tmp_path):
    cfg = classifier.TrainConfig(epochs=2, batch_size=32, seed=1)
    full, _ = classifier.train(tiny_data, cfg, progress=False)
    ckpt = tmp_path / "ckpt.pt"
    classifier.train(tiny_data, cfg, checkpoint=ckpt, progress=False, epochs_this_run=1)  # "killed" after 1
    resumed, curve = classifier.train(tiny_data, cfg, checkpoint=ckpt, progress=False)
    assert [c["epoch"] for c in curve] == [1, 2]
    for a, b in zip(full.state_dict().values(), resumed.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_save_load_roundtrip(tmp_path):
    model = classifier.WeatherClassifier(width=8)
    path = classifier.save_model(model, tmp_path / "m.pt")
    loaded = classifier.load_model(path)
    x = np.zeros((2, 3, 84, 84), np.uint8)
    np.testing.assert_allclose(model.predict_proba(x), loaded.predict_proba(x))
    with pytest.raises(FileNotFoundError, match="make figures"):
        classifier.load_model(tmp_path / "missing.pt")


def test_boundary_margin():
    assert classifier.boundary_margin(weather.Z_RAINY[None])[0] > 0
    assert classifier.boundary_margin(weather.Z_CLOUDY[None])[0] < 0
    mid = (weather.Z_RAINY + weather.Z_CLOUDY)[None] / 2
    assert classifier.boundary_margin(mid)[0] == pytest.approx(0.0)


def test_weak_subsets_keep_whole_training_episodes(tiny_data):
    tr = tiny_data["split"] == "train"
    for subset, seed in (("stationary", 3), ("episodes=1", 3), ("episodes=1", 4)):
        sub = classifier.subset_train(tiny_data, subset, seed=seed)
        kept = sub["split"] == "train"
        assert kept.any() and not (kept & ~tr).any()  # only training frames are dropped ...
        assert ((sub["split"] == "unused") == (tr & ~kept)).all()
        for s in ("val", "test"):  # ... validation and test stay as they were
            assert ((sub["split"] == s) == (tiny_data["split"] == s)).all()
        for seed_ in np.unique(tiny_data["seed"][tr]):  # whole episodes
            ep = tiny_data["seed"] == seed_
            assert kept[ep].all() or not kept[ep].any()
        if subset == "stationary":
            assert (kept == (tr & (tiny_data["mode"] != "dynamic"))).all()
        else:
            per_mode = {m: len(np.unique(tiny_data["seed"][kept & (tiny_data["mode"] == m)]))
                        for m in np.unique(tiny_data["mode"][tr])}
            assert set(per_mode.values()) == {1}, per_mode
        assert (classifier.subset_train(tiny_data, subset, seed=seed)["split"] == sub["split"]).all()
    with pytest.raises(ValueError, match="unknown training subset 'episodes=0'"):
        classifier.subset_train(tiny_data, "episodes=0", seed=3)
