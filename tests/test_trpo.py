"""TRPO kernels against dense numpy / explicit-Jacobian references (pytorch-maml-rl style)."""

import numpy as np
import pytest
import torch
from torch import nn

from colalib.adapt import trpo


class Tiny(nn.Module):
    def __init__(self):
        super().__init__()
        self.body = nn.Linear(5, 7)
        self.head = nn.Linear(7, 4)

    def forward(self, x):
        return self.head(torch.tanh(self.body(x)))


@pytest.fixture
def tiny():
    torch.manual_seed(0)
    return Tiny().double(), torch.randn(9, 5, dtype=torch.float64)


@pytest.mark.parametrize("which", ["all", "head"])
def test_analytic_fvp_equals_dense_fisher(tiny, which):
    net, obs = tiny
    params = trpo.select(net, which)
    F = trpo.dense_fisher(net, params, obs)
    v = torch.randn(F.shape[0], dtype=torch.float64)
    torch.testing.assert_close(trpo.fisher_vector_product(net, params, obs, v), F @ v)
    torch.testing.assert_close(trpo.kl_fisher_vector_product(net, params, obs, v), F @ v)
    torch.testing.assert_close(trpo.fisher_vector_product(net, params, obs, v, damping=0.1), F @ v + 0.1 * v)
    assert torch.allclose(F, F.T) and torch.linalg.eigvalsh(F).min() > -1e-10  # symmetric PSD


def test_conjugate_gradient_matches_numpy_solve():
    rng = np.random.default_rng(0)
    for n in (3, 10, 40):
        M = rng.normal(size=(n, n))
        A = M @ M.T + n * np.eye(n)
        b = rng.normal(size=n)
        At = torch.from_numpy(A)
        x = trpo.conjugate_gradient(lambda v, At=At: At @ v, torch.from_numpy(b), iters=2 * n, tol=1e-28)
        np.testing.assert_allclose(x.numpy(), np.linalg.solve(A, b), rtol=1e-6, atol=1e-8)
    with pytest.raises(ValueError, match="iters"):
        trpo.conjugate_gradient(lambda v: v, torch.ones(2), iters=0)


def test_trust_region_step_meets_the_kl_bound():
    rng = np.random.default_rng(1)
    M = rng.normal(size=(6, 6))
    A = torch.from_numpy(M @ M.T + np.eye(6))
    g = torch.from_numpy(rng.normal(size=6))
    x = torch.linalg.solve(A, g)
    step, scale = trpo.trust_region_step(g, x, max_kl=0.01)
    assert float(0.5 * step @ A @ step) == pytest.approx(0.01)
    assert scale > 0
    zero, s0 = trpo.trust_region_step(g, -x, max_kl=0.01)  # not an ascent direction
    assert s0 == 0.0 and torch.all(zero == 0)
    with pytest.raises(ValueError, match="max_kl"):
        trpo.trust_region_step(g, x, 0.0)


def test_line_search_backtracks():
    step = torch.tensor([4.0])
    s, k = trpo.line_search(step, kl_at=lambda s: float(s[0] ** 2), improvement_at=lambda s: 1.0, max_kl=1.0)
    assert k == 2 and float(s[0]) == 1.0
    s, k = trpo.line_search(step, kl_at=lambda s: 0.0, improvement_at=lambda s: -1.0, max_kl=1.0, max_backtracks=3)
    assert k == 3 and float(s[0]) == 0.0


def test_flat_views(tiny):
    net, _ = tiny
    params = trpo.select(net, "head")
    assert set(params) == {"head.weight", "head.bias"}
    flat = trpo.get_flat(params)
    trpo.add_flat(params, torch.ones_like(flat), alpha=2.0)
    torch.testing.assert_close(trpo.get_flat(params), flat + 2.0)
    trpo.set_flat(params, flat)
    torch.testing.assert_close(trpo.get_flat(params), flat)
    with pytest.raises(ValueError, match="entries"):
        trpo.set_flat(params, torch.ones(3, dtype=torch.float64))
    with pytest.raises(ValueError, match="unknown parameter names"):
        trpo.select(net, ["nope"])


def test_fvp_on_the_paper_cnn_head_matches_reference():
    from colalib.learn.nets import Actor

    torch.manual_seed(0)
    actor = Actor()
    obs = torch.rand(6, 6, 84, 84) * 2 - 1
    params = trpo.select(actor, "head")
    v = torch.randn(sum(p.numel() for p in params.values()))
    torch.testing.assert_close(trpo.fisher_vector_product(actor, params, obs, v),
                               trpo.kl_fisher_vector_product(actor, params, obs, v), rtol=1e-4, atol=1e-6)
