"""The synchronous actor-critic, its vector env and the training objective, against hand-computed references."""

import copy

import numpy as np
import pytest
import torch

from colalib.learn.a2c import A2CConfig, fit_camera_critic, losses, train
from colalib.learn.actor_critic import n_step_returns
from colalib.learn.nets import Actor, Critic, StateCritic
from colalib.learn.objective import SCALE, training_reward
from colalib.learn.vecenv import EnvSpec, VecEnv
from colalib.sim.actions import ACTION_NAMES
from colalib.sim.env import DynamicWeatherDriving


def _flat(net):
    return torch.cat([p.detach().reshape(-1) for p in net.parameters()])


def test_nstep_returns_stop_at_episode_ends():
    rewards = np.array([[1.0, 0.5], [2.0, 0.5], [3.0, 0.5]])
    dones = np.array([[0, 0], [1, 0], [0, 0]], float)
    got = n_step_returns(rewards, np.array([10.0, 4.0]), 0.5, dones=dones)
    # env 0: R2 = 3 + .5*10 = 8; R1 = 2 (episode ended: nothing after it); R0 = 1 + .5*2 = 2
    # env 1: R2 = .5 + .5*4 = 2.5; R1 = .5 + .5*2.5 = 1.75; R0 = .5 + .5*1.75 = 1.375
    np.testing.assert_allclose(got, [[2.0, 1.375], [2.0, 1.75], [8.0, 2.5]])


@pytest.mark.parametrize("mode, action, expect_crash", [("rainy", None, False), ("cloudy", "Sharp Right", True)])
def test_aligned_objective_sums_to_the_evaluation_return_plus_h(mode, action, expect_crash):
    """sum_t r_t / SCALE == evaluation return + H, for a full episode and for one that ends in a crash."""
    from colalib.sim.drivers import LaneFollower

    horizon = 200
    env = DynamicWeatherDriving(mode=mode, horizon=horizon)
    obs, info = env.reset(seed=4)
    driver = LaneFollower(12.0)
    driver.reset(4, env)
    total = aligned = 0.0
    clipped, signs = [], []
    done = False
    while not done:
        a = driver.act(obs, info) if action is None else ACTION_NAMES.index(action)
        obs, r, done, _, info = env.step(a)
        total += r
        aligned += training_reward("aligned", r, info)
        clipped.append(training_reward("clip", r, info))
        signs.append(training_reward("sign", r, info))
    assert info["collided"] == expect_crash
    assert aligned / SCALE == pytest.approx(total + horizon, rel=1e-12, abs=1e-9)
    assert min(clipped) >= -1 and max(clipped) <= 1 and set(signs) <= {-1.0, 0.0, 1.0}
    with pytest.raises(ValueError, match="unknown training objective 'raw'"):
        training_reward("raw", 0.0, info)


@pytest.mark.parametrize("objective", ["aligned", "clip", "sign"])
def test_training_rewards_of_a_recorded_episode_equal_the_live_ones(objective):
    """``training_rewards`` of a trajectory (what D_z stores) equals ``training_reward`` on each step's live info,
    for an episode that ends in a crash after leaving the lane."""
    from colalib.learn.objective import training_rewards
    from colalib.sim.agent import ConstantAgent
    from colalib.sim.rollout import run_episode

    env = DynamicWeatherDriving(mode="cloudy", horizon=200)
    summary, traj, _ = run_episode(env, ConstantAgent(ACTION_NAMES.index("Sharp Right")), 4, keep_trajectory=True)
    obs, info = env.reset(seed=4)
    live, done = [], False
    while not done:
        obs, r, done, _, info = env.step(ACTION_NAMES.index("Sharp Right"))
        live.append(training_reward(objective, r, info))
    assert summary["collided"] and traj["out_of_lane"].any()
    got = training_rewards(objective, traj["rewards"], traj["out_of_lane"], traj["terminal"])
    np.testing.assert_allclose(got, live, rtol=1e-6, atol=1e-7)


def test_vecenv_in_workers_equals_single_envs_and_replay_rebuilds_the_state():
    from colalib.sim.drivers import LaneFollower, privileged_state

    teacher = LaneFollower(10.0, cruise_gain=0.0)
    specs = [EnvSpec("dynamic", 30, teacher=teacher), EnvSpec("rainy", 30, teacher=teacher),
             EnvSpec("cloudy", 30, teacher=teacher)]
    rng = np.random.default_rng(0)
    actions = rng.integers(18, size=(12, 3))
    singles = [DynamicWeatherDriving(mode=s.mode, horizon=30) for s in specs]
    ref = [env.reset(seed=s)[0] for env, s in zip(singles, (5, 6, 7))]
    with VecEnv(specs, workers=2) as venv:
        first = venv.reset({0: 5, 1: 6, 2: 7})
        for i in range(3):
            np.testing.assert_array_equal(first[i], ref[i])
        for a in actions:
            labels, following = venv.labels()  # the privileged teacher's label of each current state
            assert labels.tolist() == [teacher.action(env) for env in singles]
            assert following.tolist() == [teacher.following(env) for env in singles]
            np.testing.assert_array_equal(venv.states(), np.stack([privileged_state(env) for env in singles]))
            obs, rew, done, infos = venv.step(a)
            for i, env in enumerate(singles):
                o, r, d, _, info = env.step(int(a[i]))
                np.testing.assert_array_equal(obs[i], o)
                assert rew[i] == r and done[i] == d and infos[i]["speed"] == info["speed"]
        rebuilt = venv.replay({1: (6, [int(a) for a in actions[:, 1]])})
        np.testing.assert_array_equal(rebuilt[1], obs[1])
    with pytest.raises(ValueError, match="need 3 actions"):
        VecEnv(specs, workers=0).step([0])
    with pytest.raises(ValueError, match="a teacher"):
        VecEnv([EnvSpec("rainy", 30)], workers=0).labels()


def test_vecenv_teacher_carries_the_one_sided_feedback():
    from colalib.sim.drivers import LaneFollower

    teacher, plain = LaneFollower(13.0, cruise_gain=0.0, up_gain=0.5), LaneFollower(13.0, cruise_gain=0.0)
    env = DynamicWeatherDriving(mode="cloudy", horizon=40)
    env.reset(seed=3)
    differs = False
    with VecEnv([EnvSpec("cloudy", 40, teacher=teacher)], workers=0) as venv:
        venv.reset({0: 3})
        for _ in range(20):
            labels, _ = venv.labels()
            assert labels.tolist() == [teacher.action(env)]
            a = teacher.action(env)
            differs |= a != plain.action(env)
            venv.step([a])
            env.step(a)
    assert differs  # the feedback changed some label: the spec's up_gain reached the worker's teacher


def test_vecenv_teacher_carries_the_curve_limit():
    from colalib.sim.drivers import LaneFollower

    teacher, plain = LaneFollower(13.0, cruise_gain=0.0, curve_accel=3.0), LaneFollower(13.0, cruise_gain=0.0)
    env = DynamicWeatherDriving(mode="rainy", horizon=200, n_npc=0)
    env.reset(seed=3)
    differs = False
    with VecEnv([EnvSpec("rainy", 200, n_npc=0, teacher=teacher)], workers=0) as venv:
        venv.reset({0: 3})
        for _ in range(200):
            labels, _ = venv.labels()
            a = teacher.action(env)
            assert labels.tolist() == [a]
            differs |= a != plain.action(env)
            venv.step([a])
            env.step(a)
    assert differs  # the limit changed some label: the spec's curve_accel reached the worker's teacher


def test_vecenv_dithered_labels_are_keyed_by_seed_and_step_and_survive_a_replay():
    """With a dithering teacher a label is the dithering teacher's draw seeded by (episode seed, step): the same as a
    single env's teacher seeded that way, and the same after ``replay`` rebuilds the env (a resumed run's labels)."""
    from colalib.sim.drivers import LaneFollower

    teacher = LaneFollower(11.0, cruise_gain=0.0, dither=True)
    # one instance in both specs: each env's worker holds its own copy (its own dither generator)
    specs = [EnvSpec("cloudy", 40, n_npc=0, teacher=teacher), EnvSpec("rainy", 40, n_npc=0, teacher=teacher)]
    singles = [DynamicWeatherDriving(mode=s.mode, horizon=40, n_npc=0) for s in specs]
    for env, seed in zip(singles, (5, 6)):
        env.reset(seed=seed)
    recorded = []
    with VecEnv(specs, workers=0) as venv:
        venv.reset({0: 5, 1: 6})
        for _ in range(30):
            labels, _ = venv.labels()
            want = []
            for env, seed in zip(singles, (5, 6)):
                teacher.seed_dither((seed, env.t))
                want.append(teacher.label(env)[0])
            assert labels.tolist() == want
            recorded.append(labels.tolist())
            actions = [int(a) for a in labels]
            venv.step(actions)
            for env, a in zip(singles, actions):
                env.step(a)
        assert len({tuple(r) for r in recorded}) > 1  # the draws vary: Bear Forward and Accelerate Forward
        history = [r[1] for r in recorded]
        venv.replay({1: (6, history[:12])})
        assert venv.labels()[0].tolist()[1] == recorded[12][1]


def test_teacher_term_is_the_cross_entropy_on_the_selected_states_by_hand():
    from colalib.learn.kickstart import teacher_term

    logp = torch.log_softmax(torch.tensor([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 3.0]]), 1)
    labels, following = torch.tensor([0, 0, 2]), torch.tensor([True, False, True])
    lp = logp.numpy()
    cfg = A2CConfig(teacher_coef=1.0)
    assert float(teacher_term(cfg, logp, labels, following)) == pytest.approx(-(lp[0, 0] + lp[2, 2]) / 2)
    cfg_all = A2CConfig(teacher_coef=1.0, teacher_states="all")
    assert float(teacher_term(cfg_all, logp, labels, following)) == pytest.approx(-(lp[0, 0] + lp[1, 0] + lp[2, 2]) / 3)
    assert float(teacher_term(cfg, logp, labels, torch.zeros(3, dtype=torch.bool))) == 0.0
    assert float(teacher_term(A2CConfig(), logp, labels, following)) == 0.0


def test_braking_teacher_term_counts_the_following_states_whose_label_brakes_by_hand():
    from colalib.learn.kickstart import teacher_term
    from colalib.sim.actions import ACTION_NAMES

    brake, emergency, forward = ACTION_NAMES.index("Brake"), ACTION_NAMES.index("Emergency Brake"), 3
    assert ACTION_NAMES[forward] == "Forward"
    logp = torch.log_softmax(torch.randn(4, 18, generator=torch.Generator().manual_seed(0)), 1)
    labels = torch.tensor([brake, forward, emergency, brake])
    following = torch.tensor([True, True, True, False])  # the last brakes off car following: not counted
    lp = logp.numpy()
    cfg = A2CConfig(teacher_coef=1.0, teacher_states="braking")
    assert float(teacher_term(cfg, logp, labels, following)) == pytest.approx(-(lp[0, brake] + lp[2, emergency]) / 2)
    assert float(teacher_term(cfg, logp, torch.full((4,), forward), following)) == 0.0
    with pytest.raises(ValueError, match="teacher_states must be one of"):
        A2CConfig(teacher_states="closing")


def test_meta_loss_gradient_is_the_mean_of_the_per_mode_gradients():
    """Algorithm 1: the gradient of the grouped loss equals (1/|Z|) sum_z of each mode's gradient alone."""
    torch.manual_seed(0)
    actor, critic = Actor(), Critic()
    cfg = A2CConfig(mode="meta", n_envs=4)
    x = torch.rand(8, 6, 84, 84) * 2 - 1
    acts, rets = torch.randint(0, 18, (8,)), torch.randn(8)
    g_c, g_r = torch.arange(0, 4), torch.arange(4, 8)

    def grad(groups):
        actor.zero_grad()
        loss, _, _ = losses(cfg, actor, critic, None, x, acts, rets, groups, 0.0)
        loss.backward()
        return _flat_grad(actor)

    both = grad([g_c, g_r])
    np.testing.assert_allclose(both.numpy(), ((grad([g_c]) + grad([g_r])) / 2).numpy(), rtol=1e-5, atol=1e-7)


def _flat_grad(net):
    return torch.cat([p.grad.reshape(-1) for p in net.parameters()]).clone()


def test_kickstarting_term_is_zero_at_the_teacher_and_positive_away_from_it():
    torch.manual_seed(1)
    actor, critic = Actor(), Critic()
    cfg = A2CConfig(mode="dynamic", n_envs=2, kl_coef=1.0)
    x, acts, rets, groups = torch.rand(4, 6, 84, 84), torch.zeros(4, dtype=torch.long), torch.zeros(4), [
        torch.arange(4)]
    _, _, same = losses(cfg, actor, critic, actor, x, acts, rets, groups, 1.0)
    other = Actor()
    _, _, away = losses(cfg, actor, critic, other, x, acts, rets, groups, 1.0)
    assert same["kl"] == pytest.approx(0.0, abs=1e-7) and away["kl"] > 1e-4


@pytest.mark.spread  # six cases of 10-50 s: one unit each for the pytest-xdist workers (tests/conftest.py)
@pytest.mark.parametrize("mode, teacher, critic_input, update, in_workers", [
    ("rainy", 0.0, "privileged", "a2c", False), ("meta", 0.0, "camera", "a2c", True),
    ("maml", 0.5, "camera", "a2c", True), ("cloudy", 0.5, "camera", "a2c", False),
    ("maml", 0.0, "privileged", "a2c", False), ("meta", 0.5, "privileged", "ppo", True)])
def test_a2c_is_deterministic_across_worker_counts_and_resumes_to_the_same_bits(mode, teacher, critic_input, update,
                                                                               in_workers, tmp_path):
    """SB3-style determinism test for every trainer mode and both critics: a run killed after 2 updates and resumed
    from its checkpoint ends identical to the uninterrupted one, and (``in_workers``) the same config gives identical
    weights and curves with the envs in this process or in two workers. The worker check runs in the three cases
    that between them send every per-env input of the trainer through the workers (both weathers at once, MAML's
    inner and outer rollouts, the teacher's labels, the privileged critic's state, PPO's reuse of a rollout); the
    worker layer itself is tested against single envs in ``test_vecenv_in_workers_equals_single_envs...``."""
    cfg = A2CConfig(mode=mode, n_envs=4, workers=0, n_step=5, max_steps=4 * 5 * 5, horizon=12, kl_coef=0.1,
                    kl_anneal_steps=60, critic_warmup_steps=20, checkpoint_every=1, seed=3, snapshots=2,
                    teacher_coef=teacher, teacher_states="all",  # a weather's code path is the same for all three
                    critic_input=critic_input, update=update, ppo_epochs=2, ppo_minibatches=3)
    a0, c0, curve0, snaps0, _ = train(cfg, progress=False)
    if in_workers:
        a1, c1, curve1, *_ = train(A2CConfig(**{**cfg.__dict__, "workers": 2}), progress=False)
        assert torch.equal(_flat(a0), _flat(a1)) and torch.equal(_flat(c0), _flat(c1)) and curve0 == curve1
    assert curve0 and {ep["mode"] for ep in curve0} == ({"cloudy", "rainy"} if mode in ("meta", "maml") else {mode})
    ckpt = tmp_path / "a2c.pt"
    train(cfg, checkpoint=ckpt, progress=False, stop_after_updates=2)
    state = torch.load(ckpt, weights_only=True)  # tensors and plain numbers only
    assert state["updates"] == 2 and state["seconds"] > 0
    a2, c2, curve2, snaps2, seconds = train(cfg, checkpoint=ckpt, progress=False)
    assert seconds > state["seconds"]  # the killed call's time is kept
    assert torch.equal(_flat(a0), _flat(a2)) and torch.equal(_flat(c0), _flat(c2)) and curve0 == curve2
    # snapshots at half the steps (kept across the resume) and at the end (= the final weights)
    assert [s["steps"] for s in snaps0] == [s["steps"] for s in snaps2] == [60, 100]
    assert all(torch.equal(a0.state_dict()[k], v) for k, v in snaps0[-1]["actor"].items())
    assert all(torch.equal(snaps0[0]["actor"][k], v) for k, v in snaps2[0]["actor"].items())
    assert not torch.equal(_flat(a0), _flat(Actor()))
    assert isinstance(c0, StateCritic if critic_input == "privileged" else Critic)


def test_critic_warmup_leaves_the_actor_unchanged():
    init = (Actor(), Critic())
    cfg = A2CConfig(mode="cloudy", n_envs=2, workers=0, n_step=4, max_steps=16, horizon=10, critic_warmup_steps=16)
    actor, critic, *_ = train(cfg, init=init, progress=False)
    assert torch.equal(_flat(actor), _flat(init[0])) and not torch.equal(_flat(critic), _flat(init[1]))


@pytest.mark.parametrize("kwargs, match", [({"mode": "meta", "n_envs": 3}, "multiple of 2"),
                                           ({"mode": "foggy"}, "unknown A2C mode 'foggy'"),
                                           ({"objective": "raw"}, "unknown objective 'raw'"),
                                           ({"n_step": 0}, "n_step must be >= 1"),
                                           ({"mode": "maml", "n_step": 1}, "n_step must be >= 1 .>= 2 for maml"),
                                           ({"critic_input": "lidar"}, "critic_input must be one of"),
                                           ({"update": "sgd"}, "update must be one of"),
                                           ({"mode": "maml", "update": "ppo"}, "ppo not with mode maml"),
                                           ({"update": "ppo", "ppo_minibatches": 0}, "ppo_minibatches must be")])
def test_bad_config_names_the_fix(kwargs, match):
    with pytest.raises(ValueError, match=match):
        A2CConfig(**kwargs)


def test_a_critic_of_the_wrong_kind_names_the_fix():
    cfg = A2CConfig(mode="cloudy", n_envs=2, workers=0, n_step=4, max_steps=8, horizon=10, critic_input="privileged")
    with pytest.raises(ValueError, match="needs a StateCritic critic, init gave a Critic; pass a2c.make_critic"):
        train(cfg, init=(Actor(), Critic()), progress=False)


def test_maml_inner_loss_by_hand_and_adapt_is_one_sgd_step_on_it():
    """inner_loss against numpy on fixed logits; adapt's displacement along a random direction d equals -alpha x
    the loss's directional derivative by central finite differences (an independent path to the gradient)."""
    from colalib.learn import maml

    torch.manual_seed(0)
    actor = Actor().double()
    x = torch.rand(5, 6, 84, 84, dtype=torch.float64) * 2 - 1
    acts, adv = torch.tensor([0, 3, 3, 17, 9]), torch.tensor([1.0, -0.5, 2.0, 0.0, 0.3], dtype=torch.float64)
    with torch.no_grad():
        logits = actor(x).numpy()
    logp = logits - np.log(np.exp(logits - logits.max(1, keepdims=True)).sum(1, keepdims=True)) - logits.max(1,
                                                                                                              keepdims=True)
    a = (adv.numpy() - adv.numpy().mean()) / (adv.numpy().std(ddof=1) + 1e-8)
    ent = -(np.exp(logp) * logp).sum(1)
    ref = -(logp[np.arange(5), acts.numpy()] * a).mean() - 0.01 * ent.mean()
    assert maml.inner_loss(actor, x, acts, adv, 0.01).item() == pytest.approx(ref, rel=1e-9)

    adapted = maml.adapt(actor, x, acts, adv, alpha=0.1, entropy_coef=0.01)
    theta = torch.nn.utils.parameters_to_vector(actor.parameters()).detach()
    step = torch.nn.utils.parameters_to_vector(adapted.parameters()).detach() - theta
    d = torch.randn_like(theta, dtype=torch.float64)
    d /= d.norm()
    probe = copy.deepcopy(actor)

    def loss_at(v):
        torch.nn.utils.vector_to_parameters(v, probe.parameters())
        with torch.no_grad():
            return float(maml.inner_loss(probe, x, acts, adv, 0.01))

    eps = 1e-5
    directional = (loss_at(theta + eps * d) - loss_at(theta - eps * d)) / (2 * eps)
    assert float(step @ d) == pytest.approx(-0.1 * directional, rel=1e-4, abs=1e-10)
    assert torch.equal(torch.nn.utils.parameters_to_vector(actor.parameters()).detach(), theta)  # unchanged


def test_fit_camera_critic_trains_a_camera_critic_and_leaves_the_actor_alone():
    """After a privileged-critic run, ``fit_camera_critic`` gives a camera ``Critic`` fitted on the actor's returns
    (its weights move) while the actor stays bit for bit what it was."""
    cfg = A2CConfig(mode="rainy", n_envs=2, workers=0, n_step=4, max_steps=16, horizon=10, critic_input="privileged",
                    kl_coef=0.1, teacher_coef=0.5)
    actor, state_critic, *_ = train(cfg, progress=False)
    before = copy.deepcopy(actor)
    start = Critic()
    camera = fit_camera_critic(cfg, actor, start, 16, progress=False)
    assert isinstance(state_critic, StateCritic) and isinstance(camera, Critic)
    assert torch.equal(_flat(actor), _flat(before)) and not torch.equal(_flat(camera), _flat(start))


def test_gae_by_hand_and_its_two_limits():
    """GAE on a 3-step segment of 2 envs (env 1's episode ends at step 1) against a hand computation; lam = 1 is
    the n-step return minus V and lam = 0 the one-step TD error."""
    from colalib.learn.actor_critic import gae_advantages

    r = np.array([[1.0, 2.0], [0.5, 1.0], [2.0, 0.0]])
    v = np.array([[0.3, 0.1], [0.2, 0.4], [0.6, 0.5]])
    d = np.array([[0, 0], [0, 1], [0, 0]], float)
    boot, g, lam = np.array([0.7, 0.9]), 0.9, 0.5
    got = gae_advantages(r, v, boot, g, lam, d)
    # env 0: no end. deltas, then A_t = delta_t + g lam A_{t+1}
    d0 = [1.0 + g * 0.2 - 0.3, 0.5 + g * 0.6 - 0.2, 2.0 + g * 0.7 - 0.6]
    a0_2 = d0[2]
    a0_1 = d0[1] + g * lam * a0_2
    a0_0 = d0[0] + g * lam * a0_1
    # env 1: ends at step 1 (no bootstrap past it), a new episode at step 2
    d1 = [2.0 + g * 0.4 - 0.1, 1.0 - 0.4, 0.0 + g * 0.9 - 0.5]
    a1_2, a1_1 = d1[2], d1[1]
    a1_0 = d1[0] + g * lam * a1_1
    np.testing.assert_allclose(got, [[a0_0, a1_0], [a0_1, a1_1], [a0_2, a1_2]], rtol=1e-12)
    np.testing.assert_allclose(gae_advantages(r, v, boot, g, 1.0, d), n_step_returns(r, boot, g, dones=d) - v,
                               rtol=1e-12)
    np.testing.assert_allclose(gae_advantages(r, v, boot, g, 0.0, d)[0], [d0[0], d1[0]], rtol=1e-12)


def test_clipped_surrogate_and_mode_mean_by_hand():
    from colalib.learn.a2c_ppo import clipped_surrogate, mode_mean

    old = torch.log(torch.tensor([0.5, 0.5, 0.5, 0.5]))
    new = torch.log(torch.tensor([0.6, 0.8, 0.2, 0.45]))  # rho 1.2, 1.6, 0.4, 0.9
    adv = torch.tensor([1.0, 1.0, -2.0, -1.0])
    got = clipped_surrogate(new, old, adv, 0.2)
    # A > 0: min(rho, clip) A -> 1.2 and 1.2 (clipped); A < 0: min(rho A, clip(rho) A) -> 0.8 * -2 (clip binds), 0.9
    expect = -torch.tensor([1.2 * 1.0, 1.2 * 1.0, 0.8 * -2.0, 0.9 * -1.0])
    torch.testing.assert_close(got, expect, rtol=1e-6, atol=1e-6)
    vals, mode = torch.tensor([1.0, 3.0, 10.0, 0.0]), torch.tensor([0, 0, 1, 1])
    assert float(mode_mean(vals, mode, 2)) == pytest.approx((2.0 + 5.0) / 2)
    assert float(mode_mean(vals[:2], mode[:2], 2)) == pytest.approx(2.0)  # a mode absent from the minibatch
