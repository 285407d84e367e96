"""Networks, the n-step return, Algorithm 1's gradient average, A3C learning, determinism and resume."""

import dataclasses

import numpy as np
import pytest
import torch

from colalib.learn import a3c, actor_critic, meta
from colalib.learn.nets import Actor, Critic, QNetwork, n_params, preprocess


def test_shapes_and_parameter_counts():
    obs = torch.randint(0, 256, (3, 6, 84, 84), dtype=torch.uint8)
    assert Actor()(obs).shape == (3, 18)
    assert Critic()(obs).shape == (3,)
    assert QNetwork()(obs).shape == (3, 18)
    assert n_params(Actor()) == 1_683_122  # conv 12,320 + 18,496 + 36,928, fc 1,606,144, head 9,234
    assert n_params(QNetwork()) == n_params(Actor())
    assert n_params(Critic()) == 1_683_122 - 17 * 513


def test_preprocess_scales_to_unit_interval():
    x = preprocess(np.array([[[[0, 255]] * 84] * 6], dtype=np.uint8).repeat(42, axis=3)[:, :, :, :84])
    assert x.min() == -1.0 and x.max() == 1.0
    with pytest.raises(ValueError, match=r"\(B, 6, 84, 84\)"):
        preprocess(np.zeros((1, 3, 84, 84), np.uint8))


def test_n_step_returns_hand_computed():
    # r = [1, 0, 2], gamma = 0.5, bootstrap 4: R2 = 2 + 0.5*4 = 4, R1 = 0 + 0.5*4 = 2, R0 = 1 + 0.5*2 = 2
    np.testing.assert_allclose(actor_critic.n_step_returns([1.0, 0.0, 2.0], 4.0, 0.5), [2.0, 2.0, 4.0])
    np.testing.assert_allclose(actor_critic.n_step_returns([1.0, 1.0], 0.0, 0.9), [1.9, 1.0])  # episode ended


def test_segment_advantage_hand_computed():
    torch.manual_seed(0)
    actor, critic = Actor(), Critic()
    obs = preprocess(torch.randint(0, 256, (2, 6, 84, 84), dtype=torch.uint8))
    actions, returns = torch.tensor([3, 5]), torch.tensor([1.0, -0.5])
    actor_loss, critic_loss, _ = actor_critic.segment_losses(actor, critic, obs, actions, returns, entropy_beta=0.0)
    v = critic(obs).detach()
    logp = torch.log_softmax(actor(obs), 1).detach()[[0, 1], [3, 5]]
    torch.testing.assert_close(actor_loss, -(logp * (returns - v)).mean())
    torch.testing.assert_close(critic_loss, torch.nn.functional.smooth_l1_loss(v, returns))


def test_algorithm1_update_is_the_mean_of_per_mode_gradients():
    # Toy: theta in R^2, J_z(theta) = -|theta - c_z|^2; the meta step is alpha/|Z| sum_z grad J_z.
    theta = torch.tensor([0.5, -1.0], requires_grad=True)
    centres = [torch.tensor([1.0, 0.0]), torch.tensor([-1.0, 2.0])]
    grads = []
    for c in centres:
        loss = ((theta - c) ** 2).sum()  # -J_z
        grads.append([torch.autograd.grad(loss, theta)[0]])
    g = meta.mean_gradients(grads)[0]
    expected = (2 * (theta - centres[0]) + 2 * (theta - centres[1])).detach() / 2
    torch.testing.assert_close(g, expected)
    assert meta.mean_gradients([[None], [None]]) == [None]
    assert meta.mean_gradients(grads[:1])[0] is grads[0][0]  # one mode: the gradient itself
    three = meta.mean_gradients([*grads, [torch.tensor([3.0, 3.0])]])[0]
    torch.testing.assert_close(three, (grads[0][0] + grads[1][0] + torch.tensor([3.0, 3.0])) / 3)
    before = grads[0][0].clone()
    mixed = meta.mean_gradients([[grads[0][0]], [None]])[0]  # a mode without a gradient counts as zero
    torch.testing.assert_close(mixed, before / 2)
    torch.testing.assert_close(grads[0][0], before, rtol=0, atol=0)  # the input is not modified in place


def test_lr_plateau():
    p = actor_critic.LrPlateau((1e-4, 1e-5, 1e-6), window=2, patience=3)
    for r in (1, 2, 3, 4):
        assert p.observe(r) == 1e-4
    for _ in range(3):
        lr = p.observe(0.0)
    assert lr == 1e-5
    for _ in range(20):
        lr = p.observe(-1.0)
    assert lr == 1e-6


def test_bad_config():
    with pytest.raises(ValueError, match="workers"):
        a3c.train(a3c.A3CConfig(workers=0))
    with pytest.raises(ValueError, match="unknown training mode 'sunny'"):
        a3c.train(a3c.A3CConfig(mode="sunny"))


TINY = a3c.A3CConfig(mode="cloudy", max_steps=60, workers=1, horizon=30, n_npc=2, seed=3, checkpoint_every_s=0.0)


def test_one_worker_training_is_deterministic():
    w = [a3c.train(TINY, progress=False)[0].state_dict() for _ in range(2)]
    for k in w[0]:
        torch.testing.assert_close(w[0][k], w[1][k], rtol=0, atol=0)


def test_resume_after_kill_gives_the_same_weights(tmp_path):
    full, _, curve_full = a3c.train(TINY, progress=False)
    ckpt = tmp_path / "a3c.ckpt"
    a3c.train(TINY, checkpoint=ckpt, progress=False, stop_after_updates=2)  # killed after 2 updates
    state = torch.load(ckpt, weights_only=True)  # tensors and plain data: no pickled env
    assert any(s["started"] and s["actions"] for s in state["worker"]["streams"])  # mid-episode: replayed
    resumed, _, curve = a3c.train(TINY, checkpoint=ckpt, progress=False)
    for k, v in full.state_dict().items():
        torch.testing.assert_close(v, resumed.state_dict()[k], rtol=0, atol=0)
    assert [c["reward"] for c in curve] == [c["reward"] for c in curve_full]


def test_meta_training_runs_both_modes():
    cfg = dataclasses.replace(TINY, mode="meta", max_steps=60, horizon=10)
    _, _, curve = a3c.train(cfg, progress=False)
    assert {c["mode"] for c in curve} <= {"cloudy", "rainy"}
    assert len({c["mode"] for c in curve}) == 2


class ImageBandit:
    """A tiny visual task: the bright half of the image says which action pays (+1), 8 steps an episode."""

    def __init__(self, mode):
        self.rng = None

    def reset(self, seed=None):
        self.rng = np.random.default_rng(seed)
        self.t = 0
        return self._obs(), {}

    def _obs(self):
        self.side = int(self.rng.integers(2))
        obs = np.zeros((6, 84, 84), np.uint8)
        obs[:, :, 42 * self.side:42 * (self.side + 1)] = 255
        return obs

    def step(self, a):
        r = 1.0 if a == (3 if self.side == 0 else 17) else 0.0
        self.t += 1
        return self._obs(), r, self.t >= 8, False, {}


def test_a3c_learns_a_tiny_visual_task():
    cfg = a3c.A3CConfig(mode="cloudy", max_steps=960, workers=1, n_step=8, lr_schedule=(3e-4,), seed=0,
                        entropy_beta=0.01, checkpoint_every_s=1e9)
    _, _, curve = a3c.train(cfg, progress=False, env_factory=ImageBandit)
    first = np.mean([c["reward"] for c in curve[:10]])
    last = np.mean([c["reward"] for c in curve[-20:]])
    assert first < 5.0 and last > 7.5  # the initial policy is near chance on one side; learned: 8 of 8
