"""The Ray backend (``colalib.pipeline.parallel``, used when ``RAY_ADDRESS`` is set): a local 2-CPU Ray instance
gives what the local processes give, for evaluation and for training.

Both tests are in this one file so that ``make test``'s pytest-xdist workers run them on one worker (a file is one
unit of work unless a test is marked ``spread``: ``tests/conftest.py``), and they share one Ray instance (the fixture
starts it, the backend reuses it, the fixture stops it after the last test), so that its ~10 s start is paid once.
They run after ``make test``'s smoke stages, not beside them (``after_smoke``): Ray gives a starting node 30 s to
register, which a busy machine can miss (below).
"""

import dataclasses
import os

import pandas as pd
import pytest

from colalib.learn import models
from colalib.pipeline.config import get_preset
from colalib.pipeline.seeding import cola_seeds
from colalib.sim.agent import RandomAgent
from colalib.sim.rollout import evaluate

pytestmark = pytest.mark.after_smoke

SMOKE = get_preset("smoke")
TINY = dataclasses.replace(SMOKE, name="unit-tiny", dagger_episodes=1, dagger_steps=12, dagger_rounds=0)


@pytest.fixture(autouse=True)
def fixed_experts(monkeypatch):
    """The mode experts as the first setting of each role's family, instead of their choice on validation seeds
    (``tests/test_headroom.py`` tests the choice and its cache): these tests are about the model files."""
    from colalib.learn import models
    from colalib.sim.experts import ROLES, family

    monkeypatch.setattr(models, "experts", lambda preset: {r: family(r, preset.world)[0] for r in ROLES})


#: Ray gives a local node a fixed 30 s to register (``ray/_private/node.py``); beside a running pipeline on a 2-core
#: machine that ran out once in CI ("The current node timed out during startup"). The fixture starts the instance
#: the way ``parallel.ray_init`` does (which then reuses it) and tries again on that one error. The retry lives
#: here, not in ``colalib``: every stage and model key hashes the code of the modules it imports.
START_ATTEMPTS = 3


def _start_local(ray) -> None:
    for attempt in range(1, START_ATTEMPTS + 1):
        try:
            ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
            return
        except Exception as err:  # Ray raises a bare Exception for this
            ray.shutdown()
            if "timed out during startup" not in str(err) or attempt == START_ATTEMPTS:
                raise


@pytest.fixture(scope="module")
def ray():
    ray = pytest.importorskip("ray")
    if not os.environ.get("RAY_ADDRESS"):  # a cluster is the backend's to connect to
        _start_local(ray)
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
