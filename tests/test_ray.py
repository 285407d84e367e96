"""The Ray backend (``colalib.pipeline.parallel``, used when ``RAY_ADDRESS`` is set): a local 2-CPU Ray instance
gives what the local processes give, for evaluation and for training.

Both tests are in this one file so that ``pytest -n 2 --dist loadfile`` (``make test``) runs them on one worker,
and they share one Ray instance (the backend starts it at its first use and reuses it; the fixture stops it after
the last test), so that its ~10 s start is paid once.
"""

import dataclasses

import pandas as pd
import pytest

from colalib.learn import models
from colalib.pipeline.config import get_preset
from colalib.pipeline.seeding import cola_seeds
from colalib.sim.agent import RandomAgent
from colalib.sim.rollout import evaluate

SMOKE = get_preset("smoke")
TINY = dataclasses.replace(SMOKE, name="unit-tiny", dagger_episodes=1, dagger_steps=12, dagger_rounds=0)


@pytest.fixture(scope="module")
def ray():
    ray = pytest.importorskip("ray")
    yield ray
    ray.shutdown()


def test_ray_backend_equals_joblib(ray):
    """The same small evaluation on a local 2-CPU Ray instance and in joblib processes: identical records."""
    seeds = cola_seeds(SMOKE, 3)
    agent = RandomAgent(18)
    ep_j, st_j = evaluate(SMOKE, "dynamic", agent, seeds, n_jobs=2, horizon=25, keep_steps=True, backend="joblib")
    ep_r, st_r = evaluate(SMOKE, "dynamic", agent, seeds, n_jobs=2, horizon=25, keep_steps=True, backend="ray")
    assert ray.is_initialized()
    pd.testing.assert_frame_equal(ep_j, ep_r)
    pd.testing.assert_frame_equal(st_j, st_r)


def test_training_runs_as_ray_tasks_give_the_weights_of_running_them_here(ray, tmp_results):
    """Two smoke trainings (theta_c and theta_r from one warm start) as tasks on a local Ray instance and one after
    the other in this process: the same model files' weights, bit for bit."""
    import torch

    from colalib.learn.nets import Actor, Critic

    tiny = dataclasses.replace(TINY, rl_steps=64, a2c_envs=2, critic_warmup_steps=16, snapshots=1, val_episodes=1,
                               horizon=40)
    torch.manual_seed(0)
    init = (Actor(), Critic(), {"key": "warm"})
    runs = [("theta_c", "aligned"), ("theta_r", "aligned")]
    here = models.train_models(tiny, runs, init, progress=False, backend="joblib")
    for stem in here:
        (models.model_dir(tiny) / f"{stem}.pt").unlink()
    remote = models.train_models(tiny, runs, init, progress=False, backend="ray")
    assert list(here) == list(remote) == ["theta_c", "theta_r"]
    for stem in here:
        for a, b in ((here[stem][0], remote[stem][0]), (here[stem][1], remote[stem][1])):
            for (k, v), w in zip(a.state_dict().items(), b.state_dict().values()):
                assert torch.equal(v, w), (stem, k)
        assert here[stem][2]["curve"] == remote[stem][2]["curve"]
