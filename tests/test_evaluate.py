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
    ref, _ = evaluate(SMOKE, "dynamic", PolicyAgent(actor), seeds, lockstep=0, **kw)
    for n_jobs, batch in ((2, 16), (2, 2), (1, 2)):
        got = evaluate_policy(SMOKE, "dynamic", actor, seeds, n_jobs=n_jobs, batch=batch, **kw)
        pd.testing.assert_frame_equal(got, ref, check_dtype=False)
    greedy, _ = evaluate(SMOKE, "rainy", GreedyAgent(actor), seeds[:3], lockstep=0, **kw)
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


@pytest.fixture(scope="module")
def lockstep_agents(tmp_path_factory):
    """Every arm of stage 03 that runs in lockstep, on small random networks: theta (its COLA with a synthetic D_z
    and its precomputed fast path), Q-mix with its behaviours, both switch arms, a policy and its greedy form."""
    import torch

    from colalib.adapt.baselines import COLAAgent, QMixAgent, SwitchAgent
    from colalib.adapt.belief import BayesFilter
    from colalib.adapt.cola import COLAConfig, FastCOLA
    from colalib.learn.agents import GreedyAgent, PolicyAgent
    from colalib.learn.classifier import WeatherClassifier
    from colalib.learn.nets import Critic, QNetwork
    from colalib.learn.trajectories import DzStore, write_episode, write_index

    root = tmp_path_factory.mktemp("dz")
    rng = np.random.default_rng(0)
    for mode in ("cloudy", "rainy"):
        for i, T in enumerate((40, 33)):
            write_episode(root, mode, i, rng.integers(0, 256, (T + 1, 3, 84, 84), dtype=np.uint8),
                          rng.integers(0, 18, T), rng.normal(0.3, 0.5, T), rng.uniform(0, 80, (T + 1, 3)),
                          rng.normal(0.01, 0.02, T))
    write_index(root)
    torch.manual_seed(0)
    meta, critic, pi_c, pi_r = _seeded_actor(1), Critic().eval(), _seeded_actor(2), _seeded_actor(3)
    classifier = WeatherClassifier().eval()
    agents = {}
    for rule, size in (("fixed", 30.0), ("trust_region", 0.05)):  # a step that moves the policy, and the line search
        cfg = COLAConfig(K=5, cg_iters=10, step_rule=rule, **({"step_size": size} if rule == "fixed" else
                                                                {"max_kl": size}))
        fast = FastCOLA(meta, DzStore(root), cfg, critic)
        fast.precompute(30, progress=False)
        agents[f"COLA {rule}"] = COLAAgent(fast, classifier, BayesFilter())
    agents.update({
        "Q-mix": QMixAgent(QNetwork(), QNetwork(), classifier, BayesFilter(), behaviours=(pi_c, pi_r),
                           threshold=0.3),
        "switch": SwitchAgent(pi_c, pi_r),
        "switch (belief)": SwitchAgent(pi_c, pi_r, by="belief", classifier=classifier, belief=BayesFilter()),
        "policy": PolicyAgent(meta), "greedy": GreedyAgent(meta)})
    return agents


@pytest.mark.parametrize("name", ["COLA fixed", "COLA trust_region", "Q-mix", "switch", "switch (belief)", "policy",
                                  "greedy"])
def test_lockstep_agents_run_the_episodes_of_one_at_a_time(lockstep_agents, name):
    """Each lockstep arm (batched forwards, each episode its own generator, belief and adapted head) against the
    same agent one episode at a time: the same episodes table and per-step actions; the per-step belief and KL
    within float32 rounding of the batched forwards. One batch per worker, several per worker, one process."""
    from colalib.sim.agent import can_lockstep

    agent = lockstep_agents[name]
    assert can_lockstep(agent)
    seeds = cola_seeds(SMOKE, 5)
    kw = dict(horizon=30, keep_steps=True, progress=False)
    ref_ep, ref_st = evaluate(SMOKE, "dynamic", agent, seeds, lockstep=0, **kw)
    for n_jobs, lockstep in ((2, 16), (2, 2), (1, 3)):
        ep, st = evaluate(SMOKE, "dynamic", agent, seeds, n_jobs=n_jobs, lockstep=lockstep, **kw)
        pd.testing.assert_frame_equal(ep, ref_ep)
        exact = [c for c in ref_st.columns if c not in ("belief", "kl", "step_scale")]
        pd.testing.assert_frame_equal(st[exact], ref_st[exact])
        for col in ("belief", "kl", "step_scale"):
            np.testing.assert_allclose(st[col], ref_st[col], rtol=1e-5, atol=1e-9, equal_nan=True)
    if name.startswith("COLA"):
        assert ref_st["kl"].max() > 1e-4  # the step moved the policy: the heads differ between episodes


def test_agents_that_adapt_every_parameter_or_clone_the_env_run_one_at_a_time():
    from colalib.adapt.baselines import COLAAgent, MAMLAgent, OracleAgent
    from colalib.adapt.belief import BayesFilter
    from colalib.adapt.cola import COLAConfig, ExactCOLA
    from colalib.learn.nets import Critic
    from colalib.sim.agent import can_lockstep

    actor, critic = _seeded_actor(0), Critic()
    assert not can_lockstep(MAMLAgent(actor, critic))
    assert not can_lockstep(OracleAgent(ExactCOLA(actor, None, COLAConfig(K=3), critic)))
    assert not can_lockstep(COLAAgent(ExactCOLA(actor, None, COLAConfig(K=3, params="all"), critic), None,
                                      BayesFilter()))
    with pytest.raises(ValueError, match="needs an agent with episode and act_batch"):
        evaluate(SMOKE, "dynamic", MAMLAgent(actor, critic), cola_seeds(SMOKE, 1), lockstep=2, progress=False)
