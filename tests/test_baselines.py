"""Baselines: Q-mix takes the mixture's argmax, MAML adapts on past data only, the oracle leaves the live env
alone, and COLA acts then adapts."""

import numpy as np
import pytest
import torch
from fakes import FixedClassifier

from colalib.adapt.baselines import COLAAgent, MAMLAgent, OracleAgent, QMixAgent
from colalib.adapt.belief import BayesFilter, VanillaBelief
from colalib.adapt.cola import COLAConfig, ExactCOLA
from colalib.learn.nets import Actor, Critic, QNetwork
from colalib.sim.env import DynamicWeatherDriving


def _obs(seed, n=1):
    return np.random.default_rng(seed).integers(0, 256, (n, 6, 84, 84), dtype=np.uint8)


def test_qmix_takes_the_argmax_of_the_mixture():
    torch.manual_seed(0)
    q_c, q_r = QNetwork(), QNetwork()
    agent = QMixAgent(q_c, q_r, FixedClassifier(0.3), VanillaBelief())
    agent.reset(0)
    obs = _obs(1)[0]
    with torch.no_grad():
        x = torch.as_tensor(obs[None]).float() / 127.5 - 1
        mix = 0.7 * q_c(x)[0] + 0.3 * q_r(x)[0]
    assert agent.act(obs) == int(mix.argmax())
    assert agent.trace[-1]["belief"] == 0.3 and agent.trace[-1]["supported"] == 18


def test_qmix_argmax_runs_over_the_supported_actions_only():
    """With BCQ's threshold the argmax skips actions the belief-weighted specialists give little probability:
    checked against a dense computation, with the unconstrained best action made unsupported."""
    torch.manual_seed(0)
    q_c, q_r, pi_c, pi_r = QNetwork(), QNetwork(), Actor(), Actor()
    obs = _obs(1)[0]
    with torch.no_grad():
        x = torch.as_tensor(obs[None]).float() / 127.5 - 1
        mix = 0.7 * q_c(x)[0] + 0.3 * q_r(x)[0]
        top = int(mix.argmax())
        for pi in (pi_c, pi_r):  # uniform except the best action, made unlikely
            pi.head.weight.zero_()
            pi.head.bias.zero_()
            pi.head.bias[top] = -5.0
        probs = 0.7 * torch.softmax(pi_c(x)[0], 0) + 0.3 * torch.softmax(pi_r(x)[0], 0)
    allowed = (probs / probs.max() > 0.3).numpy()
    assert not allowed[top] and allowed.sum() == 17
    want = int(np.where(allowed, mix.numpy(), -np.inf).argmax())
    agent = QMixAgent(q_c, q_r, FixedClassifier(0.3), VanillaBelief(), behaviours=(pi_c, pi_r), threshold=0.3)
    agent.reset(0)
    assert agent.act(obs) == want != top
    assert agent.trace[-1]["supported"] == 17
    with pytest.raises(ValueError, match="threshold=1.0"):
        QMixAgent(q_c, q_r, FixedClassifier(0.3), VanillaBelief(), behaviours=(pi_c, pi_r), threshold=1.0)
    with pytest.raises(ValueError, match="pass behaviours"):
        QMixAgent(q_c, q_r, FixedClassifier(0.3), VanillaBelief(), threshold=0.3)


def test_maml_uses_only_past_transitions():
    torch.manual_seed(0)
    actor, critic = Actor(), Critic()
    seq = list(_obs(2, 6))
    params_at = []
    for variant in range(2):
        agent = MAMLAgent(actor, critic, K=3, alpha=0.5)
        agent.reset(0)
        run = []
        for t in range(5):
            obs = seq[t] if (variant == 0 or t < 3) else _obs(9 + t)[0]  # variant 1 changes the future (t >= 3)
            agent.act(obs)
            run.append(agent.actor.trunk[0].weight.detach().clone())  # all parameters adapt, as in training
            agent.observe(1.0 if t % 2 else -1.0)
        params_at.append(run)
    torch.testing.assert_close(params_at[0][0], actor.trunk[0].weight)  # no past at t = 0: theta_MAML itself
    # the parameters used at t depend on the past steps and the current state s_t (the critic's bootstrap) only:
    # the runs differ from s_3 on
    for t in range(3):
        torch.testing.assert_close(params_at[0][t], params_at[1][t])
    assert not torch.equal(params_at[0][3], params_at[1][3])
    assert len(agent.past) <= 3


def test_maml_online_step_is_its_training_inner_step():
    """On the same window, MAMLAgent's adapted actor equals ``maml.adapt`` (the meta-training inner step) with the
    trainer's advantages: n-step returns of the training rewards bootstrapped from the critic, minus V."""
    from colalib.learn import maml
    from colalib.learn.actor_critic import n_step_returns
    from colalib.learn.nets import preprocess
    from colalib.learn.objective import training_reward

    torch.manual_seed(0)
    actor, critic = Actor(), Critic()
    agent = MAMLAgent(actor, critic, K=4, alpha=0.3, entropy_coef=0.02, normalize=True, gamma=0.9)
    agent.reset(5)
    seq, rewards = list(_obs(7, 6)), [0.2, 0.3, 0.1, 0.4, 0.25]
    infos = [{"f_smr": r, "out_of_lane": t == 2} for t, r in enumerate(rewards)]
    acts = []
    for t in range(6):
        acts.append(agent.act(seq[t], infos[t - 1] if t else None))
        if t < 5:
            agent.observe(rewards[t])
    # at t = 5 the window is steps 1..4 and the bootstrap state s_5
    x = preprocess(np.stack(seq[1:5]))
    train_r = [training_reward("aligned", rewards[t], infos[t]) for t in range(1, 5)]
    with torch.no_grad():
        v, boot = critic(x).numpy(), float(critic(preprocess(seq[5]))[0])
    adv = torch.as_tensor(n_step_returns(train_r, boot, 0.9) - v, dtype=torch.float32)
    want = maml.adapt(actor, x, torch.as_tensor(acts[1:5]), adv, 0.3, 0.02, True)
    for p, q in zip(agent.actor.parameters(), want.parameters()):
        torch.testing.assert_close(p, q, rtol=1e-5, atol=1e-7)
    info = {"config": {"maml_alpha": 0.3, "entropy_coef": 0.02, "normalize_advantages": True, "gamma": 0.9}}
    again = MAMLAgent.from_info(actor, critic, info, K=4)
    assert (again.alpha, again.entropy_coef, again.normalize, again.gamma) == (0.3, 0.02, True, 0.9)


def test_oracle_rollouts_leave_the_live_env_unchanged():
    torch.manual_seed(0)
    env = DynamicWeatherDriving(horizon=50)
    twin = DynamicWeatherDriving(horizon=50)
    obs, _ = env.reset(seed=4)
    twin.reset(seed=4)
    oracle = OracleAgent(ExactCOLA(Actor(), None, COLAConfig(K=3, cg_iters=5), Critic()), rollouts=2, replan=2)
    oracle.reset(4, env)
    for _ in range(3):
        a = oracle.act(obs)
        obs, *_ = env.step(a)
        obs_t, *_ = twin.step(a)
        np.testing.assert_array_equal(obs, obs_t)  # the rollouts never stepped the live env
    assert len(oracle.trace) == 2 and oracle.trace[0]["norm"] > 0


def test_oracle_futures_run_in_lockstep_and_stop_where_a_clone_ends():
    torch.manual_seed(0)
    env = DynamicWeatherDriving(horizon=6)
    obs, _ = env.reset(seed=2)
    oracle = OracleAgent(ExactCOLA(Actor(), None, COLAConfig(K=4, cg_iters=5), Critic()), rollouts=3, replan=1)
    oracle.reset(2, env)
    for _ in range(3):
        obs, *_ = env.step(oracle.act(obs))
    # 3 steps left before the horizon: every clone's episode ends after 3 of the K = 4 steps
    xs, acts, ws = oracle.futures(obs)
    assert [len(x) for x in xs] == [len(a) for a in acts] == [len(w) for w in ws] == [3, 3, 3]
    assert all(x.shape[1:] == (6, 84, 84) for x in xs)
    np.testing.assert_array_equal(xs[0][0], obs)  # every rollout starts at the live observation


def test_cola_agent_acts_then_adapts(tmp_path):
    from colalib.learn.trajectories import DzStore, write_episode, write_index

    rng = np.random.default_rng(0)
    for mode in ("cloudy", "rainy"):
        write_episode(tmp_path, mode, 0, rng.integers(0, 256, (9, 3, 84, 84), dtype=np.uint8), rng.integers(0, 18, 8),
                      rng.normal(size=8), rng.uniform(0, 80, (9, 3)))
    write_index(tmp_path)
    torch.manual_seed(0)
    actor = Actor()
    agent = COLAAgent(ExactCOLA(actor, DzStore(tmp_path), COLAConfig(K=4, cg_iters=10, estimator="reinforce")),
                      FixedClassifier(0.9), BayesFilter())
    agent.reset(0)
    agent.act(_obs(3)[0])
    assert agent.trace[0]["belief"] > 0.8 and agent.trace[0]["norm"] > 0
    assert not torch.equal(agent.cola.actor.head.weight, actor.head.weight)  # theta_2 differs from theta
