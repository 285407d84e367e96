"""COLA (Algorithm 2): fast path equals exact path, the critic advantages and one step against dense references,
the step rules, end-of-data handling, belief weighting, bad config."""

import numpy as np
import pytest
import torch

from colalib.adapt import trpo
from colalib.adapt.cola import COLAConfig, ExactCOLA, FastCOLA, critic_advantages, reward_to_go
from colalib.learn.nets import Actor, Critic
from colalib.learn.trajectories import DzStore, write_episode, write_index


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    root = tmp_path_factory.mktemp("dz")
    rng = np.random.default_rng(0)
    for mode, lengths in (("cloudy", (14, 9)), ("rainy", (14, 12))):
        for i, T in enumerate(lengths):
            frames = rng.integers(0, 256, (T + 1, 3, 84, 84), dtype=np.uint8)
            write_episode(root, mode, i, frames, rng.integers(0, 18, T), rng.normal(0.3, 0.5, T),
                          rng.uniform(0, 80, (T + 1, 3)), rng.normal(0.01, 0.02, T))
    write_index(root)
    return DzStore(root)


@pytest.fixture(scope="module")
def actor():
    torch.manual_seed(0)
    return Actor()


@pytest.fixture(scope="module")
def critic():
    torch.manual_seed(1)
    return Critic()


def test_reward_to_go():
    np.testing.assert_allclose(reward_to_go([1.0, 2.0, -1.0]), [2.0, 1.0, -1.0])


def test_fast_path_equals_exact_path(store, actor, critic):
    cfg = COLAConfig(K=5, cg_iters=300, max_kl=0.01)
    exact, fast = ExactCOLA(actor, store, cfg, critic), FastCOLA(actor, store, cfg, critic)
    fast.precompute(horizon=14, progress=False)
    for t, b in ((0, [0.5, 0.5]), (3, [0.9, 0.1]), (10, [0.2, 0.8])):
        exact.step(t, np.array(b))
        fast.step(t, np.array(b))
        a = trpo.get_flat(exact.adapt) - exact.theta
        f = trpo.get_flat(fast.adapt) - fast.theta
        assert a.norm() > 0
        assert float((a - f).norm() / a.norm()) < 1e-4


def test_trust_region_step_size(store, actor, critic):
    cfg = COLAConfig(K=5, cg_iters=300, max_kl=0.02, step_rule="trust_region", line_search=False)
    cola = ExactCOLA(actor, store, cfg, critic)
    cola.step(2, np.array([0.3, 0.7]))
    delta = trpo.get_flat(cola.adapt) - cola.theta
    Av = cola.fvp(cola.batch_at(2))
    assert float(0.5 * delta @ Av(delta)) == pytest.approx(0.02, rel=1e-3)  # 1/2 d^T A d = delta (damped A)


def test_end_of_stored_trajectories(store, actor, critic):
    cfg = COLAConfig(K=5, cg_iters=20)
    cola = FastCOLA(actor, store, cfg, critic)
    cola.precompute(horizon=20, progress=False)
    assert cola.valid[:14].all() and not cola.valid[14:].any()  # every stored episode is over by t = 14
    batch = cola.batch_at(10)
    assert batch.counts == {"cloudy": 1, "rainy": 2}  # the 9-step cloudy episode has ended
    assert len(batch.actions["cloudy"]) == 4  # 14 - 10 steps left: a cut segment, not a wrapped one
    info = cola.step(17, np.array([0.5, 0.5]))
    assert info["norm"] == 0.0 and torch.equal(trpo.get_flat(cola.adapt), cola.theta)


def test_belief_selects_the_mode_gradient(store, actor, critic):
    cfg = COLAConfig(K=5, cg_iters=50, step_size=1.0)
    cola = FastCOLA(actor, store, cfg, critic)
    cola.precompute(horizon=3, progress=False)
    cola.step(1, np.array([1.0, 0.0]))
    np.testing.assert_allclose((trpo.get_flat(cola.adapt) - cola.theta).numpy(), cola.d[1, 0], rtol=1e-5, atol=1e-7)
    assert cola.nbytes() == cola.d.nbytes + cola.G.nbytes


def test_bad_config():
    with pytest.raises(ValueError, match="K must be an integer >= 1"):
        COLAConfig(K=0)
    with pytest.raises(ValueError, match="params"):
        COLAConfig(params="trunk")
    with pytest.raises(ValueError, match="estimator must be one of"):
        COLAConfig(estimator="q")
    with pytest.raises(ValueError, match="step_rule must be one of"):
        COLAConfig(step_rule="adaptive")
    with pytest.raises(ValueError, match="step_size"):
        COLAConfig(step_size=-1.0)
    with pytest.raises(ValueError, match="needs theta_meta's critic"):
        ExactCOLA(Actor(), None, COLAConfig())


def test_precompute_cache_is_reused_and_keyed(store, actor, critic, tmp_path):
    """A cached precompute gives the same arrays; the step rule is applied online so it shares the cache, K and the
    estimator do not; an unreadable cache file is recomputed, not trusted."""
    cfg = COLAConfig(K=3, cg_iters=20, max_kl=0.05)
    first = FastCOLA(actor, store, cfg, critic)
    first.precompute(12, progress=False, cache_dir=tmp_path)
    assert not first.from_cache and len(list(tmp_path.glob("fast_*.npz"))) == 1
    again = FastCOLA(actor, store, COLAConfig(K=3, cg_iters=20, max_kl=0.2, step_rule="trust_region"), critic)
    again.precompute(12, progress=False, cache_dir=tmp_path)
    assert again.from_cache
    assert np.array_equal(first.d, again.d) and np.array_equal(first.G, again.G)
    other_K = FastCOLA(actor, store, COLAConfig(K=4, cg_iters=20), critic)
    assert other_K.cache_key(12) != first.cache_key(12)
    assert FastCOLA(actor, store, COLAConfig(K=3, cg_iters=20, estimator="reinforce")).cache_key(12) \
        != first.cache_key(12)
    path = next(tmp_path.glob("fast_*.npz"))
    path.write_bytes(b"not an npz")
    broken = FastCOLA(actor, store, cfg, critic)
    broken.precompute(12, progress=False, cache_dir=tmp_path)
    assert not broken.from_cache and np.array_equal(broken.d, first.d)


@pytest.mark.parametrize("params", ["head", "all"])
def test_warm_up_reads_d_z_ahead_and_changes_no_step(store, actor, critic, params):
    cfg = COLAConfig(K=4, cg_iters=20, params=params)
    cold, warm = ExactCOLA(actor, DzStore(store.root, cache_episodes=8), cfg, critic), \
        ExactCOLA(actor, DzStore(store.root, cache_episodes=8), cfg, critic)
    warm.warm_up()
    if params == "head":  # the trunk features of every stored episode are there before the first step
        assert len(warm._feature_cache) == 4 and not cold._feature_cache
    else:  # every episode's frames are in the store's cache
        assert len(warm.store._cache) == 4 and not cold.store._cache
    for t in (0, 5, 11):
        assert cold.step(t, np.array([0.3, 0.7])) == warm.step(t, np.array([0.3, 0.7]))
    torch.testing.assert_close(trpo.get_flat(cold.adapt), trpo.get_flat(warm.adapt), rtol=0, atol=0)
    fast = FastCOLA(actor, DzStore(store.root), cfg if params == "head" else COLAConfig(K=4), critic)
    fast.warm_up()  # nothing to read: the online steps use the precomputed arrays
    assert not fast._feature_cache


def test_critic_advantages_by_hand():
    # k = 3, gamma = 0.5, V(s_3) = 8: returns 1 + .5 (2 + .5 (3 + .5 * 8)) = 3.75, 2 + .5 * 7 = 5.5, 3 + 4 = 7
    got = critic_advantages([1.0, 2.0, 3.0], [0.5, 1.0, 2.0], 8.0, 0.5)
    np.testing.assert_allclose(got, [3.75 - 0.5, 5.5 - 1.0, 7.0 - 2.0])
    np.testing.assert_allclose(critic_advantages([1.0], [0.25], 0.0, 0.9), [0.75])  # the episode ended at s_1
    with pytest.raises(ValueError, match="one entry per step"):
        critic_advantages([1.0, 2.0], [0.0], 0.0, 0.9)


def test_segment_weights_are_the_critic_advantages_of_the_stored_window(store, actor, critic):
    """W_h at t from the store's training rewards and the critic's values of the stored observations, bootstrapped
    with V(s_{t+k}) inside an episode and 0 where it ended (the 9-step cloudy episode at t = 6, K = 5)."""
    cola = ExactCOLA(actor, store, COLAConfig(K=5, gamma=0.9), critic)
    batch = cola.batch_at(6)
    got = batch.weights["cloudy"].numpy()
    want = []
    for episode in range(len(store.lengths("cloudy"))):
        seg = store.segment("cloudy", episode, 6, 5)
        with torch.no_grad():
            v = critic(torch.as_tensor(seg["obs"])).double().numpy()
            boot = 0.0 if seg["ended"] else float(critic(torch.as_tensor(seg["next_obs"][None]))[0])
        r = seg["train_rewards"].astype(np.float64)
        for h in range(len(r)):
            ret = sum(0.9 ** (j - h) * r[j] for j in range(h, len(r))) + 0.9 ** (len(r) - h) * boot
            want.append(ret - v[h])
    assert [len(store.segment("cloudy", e, 6, 5)["actions"]) for e in range(2)] == [5, 3]
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6)
    reinforce = ExactCOLA(actor, store, COLAConfig(K=5, estimator="reinforce"))
    seg = store.segment("cloudy", 0, 6, 5)
    np.testing.assert_allclose(reinforce.batch_at(6).weights["cloudy"][:5].numpy(),
                               reward_to_go(np.clip(seg["rewards"], -1, 1)), rtol=1e-6)


class _TinyActor(torch.nn.Module):
    """An actor with the production interface (trunk -> head logits) small enough for a dense Fisher."""

    def __init__(self):
        super().__init__()
        self.trunk = torch.nn.Sequential(torch.nn.AvgPool2d(21), torch.nn.Flatten(), torch.nn.Linear(96, 6),
                                         torch.nn.Tanh())
        self.head = torch.nn.Linear(6, 18)

    def forward(self, x):
        return self.head(self.trunk(x))


def test_one_step_equals_a_dense_numpy_reference(store, critic):
    """theta_{t+1} - theta at the production CG settings (10 iterations, damping 0.1) against numpy: per-sample
    gradients of log pi for the linear head, the dense damped Fisher (1/N) sum_s J_s^T (diag p - p p^T) J_s + lambda I
    and ``np.linalg.solve``; the belief-weighted mean over modes of sum_h grad log pi(a_h|s_h) W_h / n_segments."""
    torch.manual_seed(3)
    tiny = _TinyActor()
    alpha, t, belief = 0.7, 4, np.array([0.35, 0.65])
    cola = ExactCOLA(tiny, store, COLAConfig(K=5, step_size=alpha), critic)
    cola.step(t, belief)
    got = (trpo.get_flat(cola.adapt) - cola.theta).numpy().astype(np.float64)

    batch = cola.batch_at(t)
    W = tiny.head.weight.detach().double().numpy()
    bias = tiny.head.bias.detach().double().numpy()
    P = W.size + bias.size
    g, fisher, n_states = np.zeros(P), np.zeros((P, P)), 0
    for i, mode in enumerate(("cloudy", "rainy")):
        f = batch.inputs[mode].double().numpy()
        logits = f @ W.T + bias
        p = np.exp(logits - logits.max(1, keepdims=True))
        p /= p.sum(1, keepdims=True)
        for s in range(len(f)):
            J = np.zeros((18, P))  # d logits / d (W row-major, b)
            for a in range(18):
                J[a, a * f.shape[1]:(a + 1) * f.shape[1]] = f[s]
                J[a, W.size + a] = 1.0
            onehot = np.eye(18)[int(batch.actions[mode][s])]
            g += belief[i] * (onehot - p[s]) @ J * float(batch.weights[mode][s]) / batch.counts[mode]
            fisher += J.T @ (np.diag(p[s]) - np.outer(p[s], p[s])) @ J
            n_states += 1
    fisher = fisher / n_states + 0.1 * np.eye(P)
    want = alpha * np.linalg.solve(fisher, g)
    # 10 CG iterations (float32) on the 126-parameter system: measured relative error 1.2e-4 on this machine
    assert np.linalg.norm(got - want) / np.linalg.norm(want) < 1e-3


def test_step_rules(store, actor, critic):
    """alpha = 0 leaves theta; the fixed step is alpha x (linear in alpha); the trust-region line search keeps
    KL <= delta and a positive surrogate gain, or takes no step."""
    steps = {}
    for alpha in (0.0, 0.5, 1.0):
        cola = ExactCOLA(actor, store, COLAConfig(K=5, step_size=alpha), critic)
        cola.step(3, np.array([0.5, 0.5]))
        steps[alpha] = trpo.get_flat(cola.adapt) - cola.theta
    assert float(steps[0.0].abs().max()) == 0.0
    torch.testing.assert_close(steps[0.5] * 2, steps[1.0], rtol=1e-5, atol=1e-8)
    cfg = COLAConfig(K=5, step_rule="trust_region", max_kl=0.05, cg_iters=50)
    cola = ExactCOLA(actor, store, cfg, critic)
    diag = cola.step(3, np.array([0.5, 0.5]))
    step = trpo.get_flat(cola.adapt) - cola.theta
    kl_at, gain_at = cola._kl_and_improvement(cola.batch_at(3), np.array([0.5, 0.5]))
    if diag["backtracks"] < 10:
        assert kl_at(step) <= 0.05 and gain_at(step) > 0 and float(step.norm()) > 0
    else:
        assert float(step.norm()) == 0.0
    assert kl_at(torch.zeros_like(step)) == pytest.approx(0.0, abs=1e-9)
