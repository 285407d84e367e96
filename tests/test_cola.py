"""COLA (Algorithm 2): fast path equals exact path, end-of-data handling, belief weighting, bad config."""

import numpy as np
import pytest
import torch

from colalib.adapt import trpo
from colalib.adapt.cola import COLAConfig, ExactCOLA, FastCOLA, reward_to_go
from colalib.learn.nets import Actor
from colalib.learn.trajectories import DzStore, write_episode, write_index


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    root = tmp_path_factory.mktemp("dz")
    rng = np.random.default_rng(0)
    for mode, lengths in (("cloudy", (14, 9)), ("rainy", (14, 12))):
        for i, T in enumerate(lengths):
            frames = rng.integers(0, 256, (T + 1, 3, 84, 84), dtype=np.uint8)
            write_episode(root, mode, i, frames, rng.integers(0, 18, T), rng.normal(0.3, 0.5, T),
                          rng.uniform(0, 80, (T + 1, 3)))
    write_index(root)
    return DzStore(root)


@pytest.fixture(scope="module")
def actor():
    torch.manual_seed(0)
    return Actor()


def test_reward_to_go():
    np.testing.assert_allclose(reward_to_go([1.0, 2.0, -1.0]), [2.0, 1.0, -1.0])


def test_fast_path_equals_exact_path(store, actor):
    cfg = COLAConfig(K=5, cg_iters=300, max_kl=0.01)
    exact, fast = ExactCOLA(actor, store, cfg), FastCOLA(actor, store, cfg)
    fast.precompute(horizon=14, progress=False)
    for t, b in ((0, [0.5, 0.5]), (3, [0.9, 0.1]), (10, [0.2, 0.8])):
        exact.step(t, np.array(b))
        fast.step(t, np.array(b))
        a = trpo.get_flat(exact.adapt) - exact.theta
        f = trpo.get_flat(fast.adapt) - fast.theta
        assert a.norm() > 0
        assert float((a - f).norm() / a.norm()) < 1e-4


def test_trust_region_step_size(store, actor):
    cfg = COLAConfig(K=5, cg_iters=300, max_kl=0.02)
    cola = ExactCOLA(actor, store, cfg)
    cola.step(2, np.array([0.3, 0.7]))
    delta = trpo.get_flat(cola.adapt) - cola.theta
    Av = cola.fvp(cola.batch_at(2))
    assert float(0.5 * delta @ Av(delta)) == pytest.approx(0.02, rel=1e-3)  # 1/2 d^T A d = delta (damped A)


def test_end_of_stored_trajectories(store, actor):
    cfg = COLAConfig(K=5, cg_iters=20)
    cola = FastCOLA(actor, store, cfg)
    cola.precompute(horizon=20, progress=False)
    assert cola.valid[:14].all() and not cola.valid[14:].any()  # every stored episode is over by t = 14
    batch = cola.batch_at(10)
    assert batch.counts == {"cloudy": 1, "rainy": 2}  # the 9-step cloudy episode has ended
    assert len(batch.actions["cloudy"]) == 4  # 14 - 10 steps left: a cut segment, not a wrapped one
    info = cola.step(17, np.array([0.5, 0.5]))
    assert info["norm"] == 0.0 and torch.equal(trpo.get_flat(cola.adapt), cola.theta)


def test_belief_selects_the_mode_gradient(store, actor):
    cfg = COLAConfig(K=5, cg_iters=50, fixed_step=1.0)
    cola = FastCOLA(actor, store, cfg)
    cola.precompute(horizon=3, progress=False)
    cola.step(1, np.array([1.0, 0.0]))
    np.testing.assert_allclose((trpo.get_flat(cola.adapt) - cola.theta).numpy(), cola.d[1, 0], rtol=1e-5, atol=1e-7)
    assert cola.nbytes() == cola.d.nbytes + cola.G.nbytes


def test_bad_config():
    with pytest.raises(ValueError, match="K must be an integer >= 1"):
        COLAConfig(K=0)
    with pytest.raises(ValueError, match="params"):
        COLAConfig(params="trunk")


def test_precompute_cache_is_reused_and_keyed(store, actor, tmp_path):
    """A cached precompute gives the same arrays; delta is applied online so it shares the cache, K does not;
    an unreadable cache file is recomputed, not trusted."""
    cfg = COLAConfig(K=3, cg_iters=20, max_kl=0.05)
    first = FastCOLA(actor, store, cfg)
    first.precompute(12, progress=False, cache_dir=tmp_path)
    assert not first.from_cache and len(list(tmp_path.glob("fast_*.npz"))) == 1
    again = FastCOLA(actor, store, COLAConfig(K=3, cg_iters=20, max_kl=0.2))
    again.precompute(12, progress=False, cache_dir=tmp_path)
    assert again.from_cache
    assert np.array_equal(first.d, again.d) and np.array_equal(first.G, again.G)
    other_K = FastCOLA(actor, store, COLAConfig(K=4, cg_iters=20))
    assert other_K.cache_key(12) != first.cache_key(12)
    path = next(tmp_path.glob("fast_*.npz"))
    path.write_bytes(b"not an npz")
    broken = FastCOLA(actor, store, cfg)
    broken.precompute(12, progress=False, cache_dir=tmp_path)
    assert not broken.from_cache and np.array_equal(broken.d, first.d)


@pytest.mark.parametrize("params", ["head", "all"])
def test_warm_up_reads_d_z_ahead_and_changes_no_step(store, actor, params):
    cfg = COLAConfig(K=4, cg_iters=20, params=params)
    cold, warm = ExactCOLA(actor, DzStore(store.root, cache_episodes=8), cfg), \
        ExactCOLA(actor, DzStore(store.root, cache_episodes=8), cfg)
    warm.warm_up()
    if params == "head":  # the trunk features of every stored episode are there before the first step
        assert len(warm._feature_cache) == 4 and not cold._feature_cache
    else:  # every episode's frames are in the store's cache
        assert len(warm.store._cache) == 4 and not cold.store._cache
    for t in (0, 5, 11):
        assert cold.step(t, np.array([0.3, 0.7])) == warm.step(t, np.array([0.3, 0.7]))
    torch.testing.assert_close(trpo.get_flat(cold.adapt), trpo.get_flat(warm.adapt), rtol=0, atol=0)
    fast = FastCOLA(actor, DzStore(store.root), cfg if params == "head" else COLAConfig(K=4))
    fast.warm_up()  # nothing to read: the online steps use the precomputed arrays
    assert not fast._feature_cache
