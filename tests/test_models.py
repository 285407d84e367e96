"""Stage-01 model cache (keys), missing-model errors, and the multi-process A3C path."""

import dataclasses

import pytest

from colalib.learn import a3c, models
from colalib.pipeline import results
from colalib.pipeline.config import get_preset

TINY = dataclasses.replace(get_preset("smoke"), name="unit-tiny", imit_episodes=1, imit_steps=20, imit_epochs=1)


@pytest.fixture
def tmp_results(tmp_path, monkeypatch):
    monkeypatch.setattr(results, "ROOT", tmp_path)
    return tmp_path


def test_model_cache_reuses_and_invalidates(tmp_results):
    _, _, info1 = models.train_warmstart(TINY, progress=False)
    path = tmp_results / "results" / "unit-tiny" / "models" / "warmstart.pt"
    mtime = path.stat().st_mtime_ns
    _, _, info2 = models.train_warmstart(TINY, progress=False)
    assert info2["key"] == info1["key"] and path.stat().st_mtime_ns == mtime  # loaded, not retrained
    _, _, info3 = models.train_warmstart(dataclasses.replace(TINY, imit_steps=25), progress=False)
    assert info3["key"] != info1["key"] and path.stat().st_mtime_ns != mtime


def test_missing_model_names_the_make_target(tmp_results):
    with pytest.raises(FileNotFoundError, match="make figures PRESET=unit-tiny"):
        models.load_actor_critic(TINY, "theta_meta")
    with pytest.raises(ValueError, match="unknown RL model"):
        models.train_rl(TINY, "theta_x", None)


def test_two_worker_a3c_runs_and_leaves_the_warm_start_alone():
    import torch

    from colalib.learn.nets import Actor, Critic

    torch.manual_seed(0)
    init = (Actor(), Critic())
    before = {k: v.clone() for k, v in init[0].state_dict().items()}
    cfg = a3c.A3CConfig(mode="cloudy", max_steps=60, workers=2, horizon=20, n_npc=2, seed=0)
    actor, critic, curve = a3c.train(cfg, init=init, progress=False)
    assert len(curve) >= 2 and {c["worker"] for c in curve} <= {0, 1}
    assert curve[-1]["steps"] >= 40
    assert actor is not init[0]
    for k, v in init[0].state_dict().items():  # the caller's nets are not trained in place
        torch.testing.assert_close(v, before[k], rtol=0, atol=0)
    assert any(not torch.equal(v, before[k]) for k, v in actor.state_dict().items())


def test_q_fits_in_two_processes_equal_one_after_the_other(tmp_results):
    import numpy as np
    import torch

    from colalib.learn.nets import Critic

    rng = np.random.default_rng(0)
    critic = Critic()
    jobs = {}
    for name in ("Q_c", "Q_r"):
        trajs = [{"frames": rng.integers(0, 256, (T + 1, 3, 84, 84), dtype=np.uint8), "actions": rng.integers(0, 18, T),
                  "rewards": rng.normal(0.0, 0.5, T).astype(np.float32)} for T in (30, 20)]
        jobs[name] = (trajs, critic, f"parent-{name}")
    serial = models.fit_q_models(TINY, jobs, n_jobs=1, progress=False)
    for name in jobs:
        (tmp_results / "results" / "unit-tiny" / "models" / f"{name}.pt").unlink()
    parallel = models.fit_q_models(TINY, jobs, n_jobs=2)
    for name in jobs:
        for (k, a), b in zip(serial[name][0].state_dict().items(), parallel[name][0].state_dict().values()):
            torch.testing.assert_close(a, b, rtol=0, atol=0, msg=k)
        assert serial[name][1]["key"] == parallel[name][1]["key"] and parallel[name][1]["samples"] == 50
    path = tmp_results / "results" / "unit-tiny" / "models" / "Q_c.pt"
    mtime = path.stat().st_mtime_ns
    models.fit_q_models(TINY, jobs, n_jobs=2)  # both cached: loaded, not refitted
    assert path.stat().st_mtime_ns == mtime
    with pytest.raises(ValueError, match="n_jobs must be >= 1"):
        models.fit_q_models(TINY, jobs, n_jobs=0)
