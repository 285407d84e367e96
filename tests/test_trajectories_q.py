"""D_z file format and segments; n-step TD targets of the Q fit; evaluation on paired seeds."""

import pickle

import numpy as np
import pytest
import torch

from colalib.learn.qlearning import (
    QConfig,
    constrained_max,
    fitted_q_iteration,
    n_step_targets_parts,
    supported,
)
from colalib.learn.trajectories import DzStore, write_episode, write_index
from colalib.pipeline.config import get_preset
from colalib.sim.agent import Agent, BaseAgent, ConstantAgent, RandomAgent
from colalib.sim.rollout import evaluate


def _episode(T, rng):
    frames = rng.integers(0, 256, (T + 1, 3, 84, 84), dtype=np.uint8)
    return frames, rng.integers(0, 18, T), rng.normal(size=T).astype(np.float32), rng.uniform(0, 80, (T + 1, 3))


def test_dz_roundtrip_and_time_aligned_segments(tmp_path):
    rng = np.random.default_rng(0)
    eps = {("cloudy", 0): _episode(30, rng), ("cloudy", 1): _episode(12, rng), ("rainy", 0): _episode(25, rng)}
    for (mode, i), ep in eps.items():
        write_episode(tmp_path, mode, i, *ep)
    write_index(tmp_path)
    store = DzStore(tmp_path, cache_episodes=1)
    assert store.modes == ["cloudy", "rainy"] and store.lengths("cloudy") == [30, 12]
    frames, actions, rewards, _ = eps[("cloudy", 0)]
    seg = store.segment("cloudy", 0, 7, 10)
    np.testing.assert_array_equal(seg["t"], np.arange(7, 17))
    np.testing.assert_array_equal(seg["actions"], actions[7:17])
    np.testing.assert_allclose(seg["rewards"], rewards[7:17])
    np.testing.assert_array_equal(seg["obs"][0], np.concatenate([frames[6], frames[7]]))
    np.testing.assert_array_equal(seg["next_obs"], np.concatenate([frames[16], frames[17]]))
    first = store.segment("cloudy", 0, 0, 3)
    np.testing.assert_array_equal(first["obs"][0], np.concatenate([frames[0], frames[0]]))  # as env.reset
    # Near the end and past the end of an episode: cut, then None (never resampled or wrapped).
    tail = store.segment("cloudy", 1, 8, 10)
    assert len(tail["t"]) == 4 and tail["ended"]
    assert store.segment("cloudy", 1, 12, 10) is None
    at = store.segments_at("cloudy", 20, 5)
    assert len(at) == 1 and at[0]["t"][0] == 20  # only the episode still running at t = 20
    with pytest.raises(ValueError, match="K must be >= 1"):
        store.segment("cloudy", 0, 0, 0)
    # A copy for a worker process carries no cached frames and reads the same segments from the files.
    copy = pickle.loads(pickle.dumps(store))
    assert store._cache and not copy._cache
    np.testing.assert_array_equal(copy.segment("cloudy", 0, 7, 10)["obs"], seg["obs"])


def test_dz_missing_names_the_make_target(tmp_path):
    with pytest.raises(FileNotFoundError, match="make figures"):
        DzStore(tmp_path / "nothing")


def test_write_episode_rejects_inconsistent_shapes(tmp_path):
    frames, actions, rewards, z = _episode(5, np.random.default_rng(1))
    with pytest.raises(ValueError, match="inconsistent"):
        write_episode(tmp_path, "cloudy", 0, frames[:-1], actions, rewards, z)


def test_n_step_targets_hand_computed():
    sums, factors, boot = n_step_targets_parts(np.array([1.0, 0.0, 2.0, 1.0]), n=2, gamma=0.5)
    np.testing.assert_allclose(sums, [1.0, 1.0, 2.5, 1.0])
    np.testing.assert_allclose(factors, [0.25, 0.25, 0.0, 0.0])  # no bootstrap past the end
    np.testing.assert_array_equal(boot, [2, 3, -1, -1])


def test_fitted_q_iteration_finds_q_star_of_a_toy_mdp():
    """A 5-state chain (actions left / stay / right, -0.1 per step, +1 for entering the terminal state 4) with every
    (state, action) in the replay: fitted Q iteration with max-over-actions targets converges to Q* from value
    iteration, including actions that lead away from the goal (what on-policy evaluation never corrects)."""
    S, A, gamma = 5, 3, 0.9

    def step(s, a):
        s2 = min(max(s + (a - 1), 0), S - 1)
        return s2, (1.0 if s2 == S - 1 else -0.1), s2 == S - 1

    q_star = np.zeros((S, A))
    for _ in range(200):
        v = q_star.max(1)
        q_star = np.array([[r + (0.0 if done else gamma * v[s2]) for s2, r, done in (step(s, a) for a in range(A))]
                           for s in range(S)])
    rows = [(s, a, *step(s, a)) for s in range(S - 1) for a in range(A) for _ in range(8)]
    data = {"state": np.array([r[0] for r in rows]), "action": np.array([r[1] for r in rows]),
            "ret": np.array([r[3] for r in rows]), "factor": np.array([0.0 if r[4] else gamma for r in rows]),
            "boot": np.array([-1 if r[4] else r[2] for r in rows]), "val": np.arange(len(rows)) % 8 == 0}
    eye = torch.eye(S)
    torch.manual_seed(0)
    q0 = torch.nn.Linear(S, A, bias=False)
    cfg = QConfig(iterations=100, patience=100, batch_size=32, lr=0.05, seed=0)
    q, curve = fitted_q_iteration(q0, lambda idx: eye[torch.as_tensor(idx)], data, cfg, progress=False)
    with torch.no_grad():
        got = q(eye).numpy()
    np.testing.assert_allclose(got[:S - 1], q_star[:S - 1], atol=0.02)
    assert (got[:S - 1].argmax(1) == 2).all()  # right is optimal everywhere
    assert curve[-1]["val_td_error"] < curve[0]["val_td_error"]


def _chain(S=5, gamma=0.9):
    def step(s, a):
        s2 = min(max(s + (a - 1), 0), S - 1)
        return s2, (1.0 if s2 == S - 1 else -0.1), s2 == S - 1

    q_star = np.zeros((S, 3))
    for _ in range(200):
        v = q_star.max(1)
        q_star = np.array([[r + (0.0 if done else gamma * v[s2]) for s2, r, done in (step(s, a) for a in range(3))]
                           for s in range(S)])
    return step, q_star


def test_supported_and_constrained_max_hand_computed():
    probs = torch.tensor([[0.5, 0.1, 0.4], [0.2, 0.2, 0.6]])
    np.testing.assert_array_equal(supported(probs, 0.3).numpy(), [[True, False, True], [True, True, True]])
    np.testing.assert_array_equal(supported(probs, 0.0).numpy(), np.ones((2, 3), bool))
    np.testing.assert_array_equal(supported(probs, 0.5).numpy(), [[True, False, True], [False, False, True]])
    values = torch.tensor([[1.0, 9.0, 2.0], [3.0, 1.0, 0.0]])
    np.testing.assert_allclose(constrained_max(values, supported(probs, 0.3)).numpy(), [2.0, 3.0])
    np.testing.assert_allclose(constrained_max(values, None).numpy(), [9.0, 3.0])
    with pytest.raises(ValueError, match="support_threshold=1.2"):
        QConfig(support_threshold=1.2)


def test_batch_constrained_targets_ignore_unsupported_actions():
    """The chain of the Q* test with action 'left' never in the replay and its values initialised at 5 (an
    extrapolation no data corrects): with the support mask, fitted Q iteration finds Q* on the supported actions;
    with the max over every action (support_threshold = 0) the unsupported values leak into every target."""
    S, gamma = 5, 0.9
    step, q_star = _chain(S, gamma)
    rows = [(s, a, *step(s, a)) for s in range(S - 1) for a in (1, 2) for _ in range(8)]
    data = {"state": np.array([r[0] for r in rows]), "action": np.array([r[1] for r in rows]),
            "ret": np.array([r[3] for r in rows]), "factor": np.array([0.0 if r[4] else gamma for r in rows]),
            "boot": np.array([-1 if r[4] else r[2] for r in rows]), "val": np.arange(len(rows)) % 8 == 0}
    eye = torch.eye(S)
    got = {}
    for constrained in (True, False):
        torch.manual_seed(0)
        q0 = torch.nn.Linear(S, 3, bias=False)
        with torch.no_grad():
            q0.weight.zero_()
            q0.weight[0] = 5.0  # left: never in the replay
        d = dict(data, support=np.tile([False, True, True], (S, 1))) if constrained else data
        cfg = QConfig(iterations=100, patience=100, batch_size=32, lr=0.05, seed=0)
        q, _ = fitted_q_iteration(q0, lambda idx: eye[torch.as_tensor(idx)], d, cfg, progress=False)
        with torch.no_grad():
            got[constrained] = q(eye).numpy()
    np.testing.assert_allclose(got[True][:S - 1, 1:], q_star[:S - 1, 1:], atol=0.02)
    assert (got[False][:S - 2, 2] > q_star[:S - 2, 2] + 2.0).all()  # the extrapolated 5 leaks through the max


def test_paired_seeds_are_identical_across_methods():
    preset = get_preset("smoke")
    seeds = [11, 12]
    a, _ = evaluate(preset, "dynamic", RandomAgent(18), seeds, n_jobs=1, horizon=20)
    b, trajs = evaluate(preset, "dynamic", ConstantAgent(4), seeds, n_jobs=2, horizon=20, keep_trajectories=True)
    c, trajs2 = evaluate(preset, "dynamic", ConstantAgent(4), seeds, n_jobs=1, horizon=20, keep_trajectories=True)
    assert list(a["seed"]) == list(b["seed"]) == seeds
    pd_equal = b.drop(columns=[]).equals(c)
    assert pd_equal  # process count does not change results
    for t1, t2 in zip(trajs, trajs2):
        np.testing.assert_array_equal(t1["frames"], t2["frames"])
    # Same seed -> same first frame for any method (same start, traffic and W(0)).
    from colalib.sim.env import make_env

    env = make_env(preset, "dynamic", horizon=20)
    obs, _ = env.reset(seed=11)
    np.testing.assert_array_equal(trajs[0]["frames"][0], obs[3:])


def test_agents_follow_the_protocol_and_evaluate_names_the_fix_for_other_objects():
    ag = ConstantAgent(5)
    ag.reset(0)
    assert ag.act(None) == 5 and ag.diagnostics(0) == {} and isinstance(ag, Agent)
    with pytest.raises(TypeError, match="derive it from colalib.sim.agent.BaseAgent"):
        evaluate(get_preset("smoke"), "dynamic", ("constant", 5), [1])

    class Tracing(BaseAgent):  # records at steps 0 and 2 only: diagnostics reports step 0's record only
        def act(self, obs, info=None):
            if len(self.trace) < 2 and info["t"] in (0, 2):
                self.trace.append({"belief": float(info["t"])})
            return 0

    _, steps = evaluate(get_preset("smoke"), "dynamic", Tracing(), [3], n_jobs=1, horizon=4, keep_steps=True)
    assert steps["belief"].iloc[0] == 0.0 and steps["belief"].iloc[1:].isna().all()
