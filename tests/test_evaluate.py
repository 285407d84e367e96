"""Evaluation: paired seeds, workers and tasks change nothing, and bad input stops with a message naming the fix."""

import json

import numpy as np
import pandas as pd
import pytest

from colalib.adapt.belief import FixedBelief
from colalib.pipeline import results
from colalib.pipeline.config import get_preset
from colalib.pipeline.parallel import split_tasks
from colalib.pipeline.seeding import cola_seeds
from colalib.sim.agent import BaseAgent, RandomAgent
from colalib.sim.rollout import evaluate

SMOKE = get_preset("smoke")


def test_cola_seeds_are_a_fixed_prefix_of_one_stream():
    """Stages 03-06 and the all-parameter variant (first n seeds) see the same episodes."""
    full = cola_seeds(SMOKE, 5)
    assert cola_seeds(SMOKE, 2) == full[:2]
    assert cola_seeds(SMOKE) == full[:SMOKE.cola_episodes]
    assert len(set(full)) == 5


def test_fixed_belief_ignores_the_classifier():
    b = FixedBelief([0.0, 1.0])
    b.reset()
    assert np.array_equal(b.update([0.9, 0.1]), [0.0, 1.0])
    with pytest.raises(ValueError, match="probs"):
        FixedBelief([1.0])


class _Recorder(BaseAgent):
    """A stateful agent object (pickled to the workers): acts from its own per-episode generator."""

    def reset(self, seed, env=None):
        super().reset(seed, env)
        self.rng = np.random.default_rng(seed)

    def act(self, obs, info=None):
        return int(self.rng.integers(18))


def test_results_do_not_depend_on_workers_tasks_or_episode_order():
    """One process running the seeds in reverse in one task, vs two workers with one task per episode (env and
    agent reused across tasks in each worker): identical per-step records."""
    seeds = cola_seeds(SMOKE, 4)
    kw = dict(horizon=20, keep_steps=True, progress=False)
    ep_a, st_a = evaluate(SMOKE, "dynamic", _Recorder(), seeds[::-1], n_jobs=1, tasks_per_worker=1, **kw)
    ep_b, st_b = evaluate(SMOKE, "dynamic", _Recorder(), seeds, n_jobs=2, tasks_per_worker=2, **kw)
    ep_a = ep_a.set_index("seed").loc[seeds].reset_index()
    st_a = st_a.set_index("seed").loc[seeds].reset_index()
    pd.testing.assert_frame_equal(ep_a, ep_b)
    pd.testing.assert_frame_equal(st_a, st_b)


def test_split_tasks_covers_every_seed_in_order():
    seeds = list(range(20))
    for n_jobs, per_worker, n_tasks in ((2, 4, 7), (2, 1, 2), (1, 1, 1), (2, 20, 20), (4, 2, 7)):
        chunks = split_tasks(seeds, n_jobs, per_worker)
        assert sum(chunks, []) == seeds and len(chunks) == n_tasks and all(chunks)


def test_timed_episodes_carry_their_seconds_and_untimed_do_not():
    seeds = cola_seeds(SMOKE, 2)
    timed, _ = evaluate(SMOKE, "dynamic", RandomAgent(18), seeds, n_jobs=2, horizon=5, timed=True, progress=False)
    plain, _ = evaluate(SMOKE, "dynamic", RandomAgent(18), seeds, n_jobs=1, horizon=5, progress=False)
    assert (timed["seconds"] > 0).all() and "seconds" not in plain
    pd.testing.assert_frame_equal(timed.drop(columns="seconds"), plain)


def test_bad_evaluation_input_names_the_value():
    with pytest.raises(ValueError, match="empty seed list"):
        evaluate(SMOKE, "dynamic", RandomAgent(18), [])
    with pytest.raises(ValueError, match="unknown backend 'dask'"):
        evaluate(SMOKE, "dynamic", RandomAgent(18), [1], backend="dask")
    with pytest.raises(ValueError, match="n_jobs must be >= 1"):
        evaluate(SMOKE, "dynamic", RandomAgent(18), [1], n_jobs=0)
    with pytest.raises(ValueError, match="tasks_per_worker must be >= 1"):
        evaluate(SMOKE, "dynamic", RandomAgent(18), [1], tasks_per_worker=0)
    with pytest.raises(ValueError, match="unknown preset 'tiny'.*make figures PRESET=smoke"):
        evaluate("tiny", "dynamic", RandomAgent(18), [1])


def test_missing_upstream_result_names_the_make_target(tmp_path, monkeypatch):
    monkeypatch.setattr(results, "ROOT", tmp_path)
    with pytest.raises(FileNotFoundError, match=r"make figures PRESET=smoke.*stage 03_cola_vs_baselines"):
        results.require("smoke", "03_cola_vs_baselines", "episodes.csv")


def test_upstream_result_with_a_wrong_hash_is_not_trusted(tmp_path, monkeypatch):
    monkeypatch.setattr(results, "ROOT", tmp_path)
    stage = tmp_path / "results" / "smoke" / "03_cola_vs_baselines"
    stage.mkdir(parents=True)
    path = results.write_csv(stage / "episodes.csv", pd.DataFrame({"reward": [1.0, 2.0]}))
    results.write_json(stage / "manifest.json", {"outputs": {results._rel(path): results.sha256(path)}})
    assert results.require("smoke", "03_cola_vs_baselines", "episodes.csv") == path
    path.write_text(path.read_text()[:-3])  # truncated
    with pytest.raises(ValueError, match="does not match the sha256"):
        results.require("smoke", "03_cola_vs_baselines", "episodes.csv")
    assert json.loads((stage / "manifest.json").read_text())["outputs"]


def _seeded_actor(seed: int):
    import torch

    from colalib.learn.nets import Actor

    torch.manual_seed(seed)
    return Actor().eval()


def test_lockstep_evaluation_runs_the_episodes_of_the_one_at_a_time_agent():
    """colalib.learn.lockstep (batched forwards, envs that take the next seed when their episode ends) against
    rollout.evaluate with PolicyAgent / GreedyAgent (one forward per step): the same episodes table, whether the
    seeds fill one batch, several per worker, or one process."""
    from colalib.learn.agents import GreedyAgent, PolicyAgent
    from colalib.learn.lockstep import evaluate_policy

    seeds, actor = cola_seeds(SMOKE, 5), _seeded_actor(3)
    kw = dict(horizon=30, progress=False)
    ref, _ = evaluate(SMOKE, "dynamic", PolicyAgent(actor), seeds, **kw)
    for n_jobs, batch in ((2, 16), (2, 2), (1, 2)):
        got = evaluate_policy(SMOKE, "dynamic", actor, seeds, n_jobs=n_jobs, batch=batch, **kw)
        pd.testing.assert_frame_equal(got, ref, check_dtype=False)
    greedy, _ = evaluate(SMOKE, "rainy", GreedyAgent(actor), seeds[:3], **kw)
    pd.testing.assert_frame_equal(evaluate_policy(SMOKE, "rainy", actor, seeds[:3], greedy=True, batch=2, **kw),
                                  greedy, check_dtype=False)


def test_lockstep_bad_input_names_the_value():
    from colalib.learn.lockstep import evaluate_policy

    actor = _seeded_actor(0)
    with pytest.raises(ValueError, match="empty seed list"):
        evaluate_policy(SMOKE, "dynamic", actor, [])
    with pytest.raises(ValueError, match="batch=0"):
        evaluate_policy(SMOKE, "dynamic", actor, [1], batch=0)
    with pytest.raises(ValueError, match="unknown backend 'dask'"):
        evaluate_policy(SMOKE, "dynamic", actor, [1], backend="dask")
    with pytest.raises(ValueError, match="n_jobs must be >= 1, got 0"):
        evaluate_policy(SMOKE, "dynamic", actor, [1], n_jobs=0)
    with pytest.raises(ValueError, match="unknown preset 'tiny'.*make figures PRESET=smoke"):
        evaluate_policy("tiny", "dynamic", actor, [1])
